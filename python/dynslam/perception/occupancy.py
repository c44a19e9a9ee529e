"""Occupancy maps from scans and their poses, optionally without the returns of moving objects.

:func:`build_map` integrates every scan into a :class:`dynslam._core.OccupancyGrid` at its pose.
With ``remove_dynamic`` (the default) a :class:`~dynslam.perception.detection.Detector` runs over the same
scans at the same poses, and the beams whose returns fall on a detected dynamic object are
passed to the grid as ``exclude``: their end cells get no "occupied" evidence, but the cells they
cross are still cleared, so a person walking through a corridor leaves free space behind instead
of a trail of ghost obstacles.

The detector reports each object's beams (those whose returns lie in its box, and the rest of
its body: the scan's short segments reaching into the box), so the mask needs no geometry here.
"""

from __future__ import annotations

import dataclasses
import math

from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.io.datasets import Scan
from dynslam.perception.detection import Detector, DetectorConfig, DynamicObject

__all__ = ["DEFAULT_MAX_MAP_CELLS", "MapStats", "build_map", "check_map_size", "dynamic_mask", "map_extent"]

#: Most cells :func:`build_map` builds unless told otherwise (``dynslam slam --max-map-cells``):
#: 40 million, a 316 m square at 5 cm. The grid holds 5 bytes a cell and writing it (PGM, PNG,
#: XML) a few tens more, so this is about 1-2 GB at worst; the real logs need under 2 million.
#: A map far larger almost always comes from a trajectory that ran away.
DEFAULT_MAX_MAP_CELLS = 40_000_000

#: Length to which a beam with no return clears space in the grid (its ``max_free_range``).
_FREE_RANGE = 5.0


@dataclass
class MapStats:
    """What :func:`build_map` did."""

    #: Scans integrated.
    scans: int = 0
    #: Beams with a valid return, over all scans.
    valid_beams: int = 0
    #: Beams left out of the occupied evidence as returns of dynamic objects.
    excluded_beams: int = 0
    #: Dynamic objects detected (0 without ``remove_dynamic``).
    objects: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The statistics as plain JSON-ready values."""
        return asdict(self)


def dynamic_mask(scan: Scan, objects: Sequence[DynamicObject]) -> np.ndarray:
    """Boolean mask over ``scan``'s beams: True for the beams of ``objects`` (detected in it)."""
    mask = np.zeros(len(scan), dtype=bool)
    for obj in objects:
        if obj.beams.size and (obj.beams.min() < 0 or obj.beams.max() >= len(scan)):
            raise DynslamError(
                f"{scan.origin or 'scan'}: an object of scan {obj.scan_index} has beams beyond the "
                f"{len(scan)} of scan {scan.index}"
            )
        mask[obj.beams] = True
    return mask & scan.valid


def _paired(scans: list[Scan], poses: Iterable[np.ndarray] | np.ndarray) -> list[tuple[object, Scan]]:
    pose_list = list(poses)
    if len(pose_list) != len(scans):
        raise DynslamError(f"build_map: {len(scans)} scans but {len(pose_list)} poses")
    return list(zip(pose_list, scans))


def _checked_pose(raw: object, scan: Scan) -> np.ndarray:
    pose = np.asarray(raw, dtype=np.float64).reshape(-1)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise DynslamError(f"build_map: pose of scan {scan.index} is not 3 finite numbers: {raw!r}")
    return pose


def _dynamic_masks(
    scans: list[Scan],
    poses: list[np.ndarray],
    config: DetectorConfig | None,
    stats: MapStats | None,
    reverse: bool,
) -> list[np.ndarray]:
    """Per scan, the beams of detected objects and of returns with evidence of motion."""
    detector = Detector(config)
    masks = [np.zeros(len(scan), dtype=bool) for scan in scans]
    # With the detector's lag, objects come after their scan: they are placed by scan index.
    where = {scan.index: k for k, scan in enumerate(scans)}

    def mark(objects: list[DynamicObject]) -> None:
        if stats is not None:
            stats.objects += len(objects)
        for index in {o.scan_index for o in objects}:
            k = where[index]
            masks[k] |= dynamic_mask(scans[k], [o for o in objects if o.scan_index == index])

    order = range(len(scans) - 1, -1, -1) if reverse else range(len(scans))
    last = scans[-1].stamp if scans else 0.0
    for k in order:
        scan, pose = scans[k], poses[k]
        # Backwards, time runs from the last scan: the detector needs stamps that never fall.
        timed = dataclasses.replace(scan, stamp=last - scan.stamp) if reverse else scan
        mark(detector.update(timed, pose))
        masks[k][detector.moving_beams()] = True
    mark(detector.finish())
    return masks


def map_extent(
    scans: Sequence[Scan], poses: Sequence[np.ndarray], free_range: float = _FREE_RANGE
) -> tuple[float, float, float, float] | None:
    """The box ``(x_min, y_min, x_max, y_max)`` holding every laser position, return and the end of
    every no-return beam's cleared path (``free_range`` m, at most the sensor's range) of
    ``scans`` at ``poses``; None when there are no scans."""
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for scan, pose in zip(scans, poses):
        r = np.asarray(scan.ranges, dtype=np.float64)
        angles = np.asarray(scan.angles, dtype=np.float64)
        ok = np.isfinite(angles) & ~np.isnan(r) & (r > max(float(scan.range_min), 0.0))
        length = np.where(r >= scan.range_max, min(float(scan.range_max), free_range), r)[ok]
        a = angles[ok] + pose[2]
        ends = np.column_stack([pose[0] + length * np.cos(a), pose[1] + length * np.sin(a)])
        points = np.vstack([ends, pose[None, :2]])
        lo = np.minimum(lo, points.min(axis=0))
        hi = np.maximum(hi, points.max(axis=0))
    if not np.all(np.isfinite(lo)):
        return None
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def check_map_size(
    scans: Sequence[Scan], poses: Sequence[np.ndarray], resolution: float, max_cells: int
) -> tuple[float, float, float, float] | None:
    """Raises :class:`DynslamError` when the map of ``scans`` at ``poses`` would need more than
    ``max_cells`` cells of ``resolution`` m, before anything is allocated; returns its extent."""
    extent = map_extent(scans, poses)
    if extent is None:
        return None
    width, height = extent[2] - extent[0], extent[3] - extent[1]
    cells = (math.floor(width / resolution) + 1) * (math.floor(height / resolution) + 1)
    if cells > max_cells:
        raise DynslamError(
            f"the map would be {width:,.0f} m x {height:,.0f} m, {cells:,} cells of {resolution} m, "
            f"more than the limit of {max_cells:,} (--max-map-cells); a map this large usually "
            f"means the trajectory ran away (see the summary's match_warnings)"
        )
    return extent


def build_map(
    scans: Iterable[Scan],
    poses: Iterable[np.ndarray] | np.ndarray,
    *,
    resolution: float = 0.05,
    remove_dynamic: bool = True,
    detector_config: DetectorConfig | None = None,
    bounds: Sequence[float] | None = None,
    on_scan: Callable[[_core.OccupancyGrid, Scan], None] | None = None,
    max_cells: int | None = DEFAULT_MAX_MAP_CELLS,
) -> tuple[_core.OccupancyGrid, MapStats]:
    """An occupancy grid of ``scans``, each integrated at the matching laser pose of ``poses``.

    ``poses`` gives one ``[x, y, theta]`` per scan, in the same order (for example SLAM's
    optimised trajectory). With ``remove_dynamic`` the detector (``detector_config``, default
    :class:`DetectorConfig`) runs over the scans in order at those poses, and the beams of the
    objects it reports, and every return it found in space earlier scans saw free (see
    :meth:`Detector.moving_beams`), are excluded from the occupied evidence (they still clear
    free space).
    The grid grows to fit the scans, cells of ``resolution`` metres, unless ``bounds``
    ``(x_min, y_min, x_max, y_max)`` fixes it (beams are then clipped to it).
    ``on_scan(grid, scan)``, if given, is called after each scan is integrated (to watch the
    map as it is built, e.g. for ghosts that later scans clear again).

    A growing grid is first checked to need at most ``max_cells`` cells
    (:data:`DEFAULT_MAX_MAP_CELLS`; None for no limit but the core's 2^28), before any
    detection or allocation (:func:`check_map_size`).

    Returns ``(grid, stats)``. Raises :class:`DynslamError` when the counts of scans and poses
    differ, a pose is not three finite numbers, or the map would exceed ``max_cells``.
    """
    grid = (
        _core.OccupancyGrid(resolution)
        if bounds is None
        else _core.OccupancyGrid(resolution, bounds=[float(v) for v in bounds])
    )
    scans = list(scans)
    poses = [_checked_pose(raw, scan) for raw, scan in _paired(scans, poses)]
    if bounds is None and max_cells is not None:
        check_map_size(scans, poses, resolution, max_cells)
    stats = MapStats()
    masks: Sequence[np.ndarray | None] = [None] * len(scans)
    if remove_dynamic:
        # Forward, a scan is compared with the scans before it; the first scans have none, so
        # the detector also runs backwards in time (each scan compared with those after it),
        # and a beam is excluded if either pass finds it moving.
        forward = _dynamic_masks(scans, poses, detector_config, stats, reverse=False)
        backward = _dynamic_masks(scans, poses, detector_config, None, reverse=True)
        moving = [f | b for f, b in zip(forward, backward)]
        stats.excluded_beams = int(sum(np.count_nonzero(m) for m in moving))
        masks = moving
    for scan, pose, exclude in zip(scans, poses, masks):
        grid.integrate(
            scan.ranges, scan.angles, [float(v) for v in pose],
            float(scan.range_min), float(scan.range_max), exclude,
        )
        stats.scans += 1
        stats.valid_beams += int(np.count_nonzero(scan.valid))
        if on_scan is not None:
            on_scan(grid, scan)
    return grid, stats
