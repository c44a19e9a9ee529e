"""2D SLAM: a thin layer over the Rust core's pipeline.

:class:`Slam` takes scans one at a time (``update(scan, odometry=None)`` returns the laser pose
``[x, y, theta]``); :func:`run_slam` runs it over a whole log and returns every scan's final
pose. The first scan is at ``[0, 0, 0]``: the map's frame is the first laser pose.

The method (documented in full on the Rust module ``dynslam_core::slam``):

- front end: each scan is matched against a local map of the last keyframes' surfaces by a
  branch-and-bound correlative search around a prior (the log's odometry when there is some,
  else constant velocity), then refined to sub-cell accuracy by Gauss-Newton on the map's
  squared-distance field (point-to-line ICP);
- keyframes every 0.25 m or 10°; back end: an SE(2) pose graph of the keyframes, loop closures
  found by matching each new keyframe against old keyframes nearby, optimised under a Cauchy
  kernel with a sparse Cholesky factorisation.

Parameters are those of the Rust ``SlamConfig``: :func:`default_config` lists them with their
defaults; pass changes as keyword arguments (``Slam(loop_closure=False)``) or a mapping.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.io.config import check_values
from dynslam.io.datasets import Scan

__all__ = ["Slam", "default_config", "run_slam"]


def default_config() -> dict[str, Any]:
    """The SLAM parameters and their defaults (angles in degrees)."""
    return dict(json.loads(_core.default_slam_config()))


class Slam:
    """The streaming SLAM pipeline.

    ``config`` (a mapping) and ``options`` (keyword arguments, which win) override parameters of
    :func:`default_config`; an unknown or invalid one raises :class:`DynslamError` naming it.

    ``keep_scans=False`` does not keep the scans taken (a robot running for hours): then
    :attr:`taken` is empty and :meth:`occupancy_map` raises; build the map incrementally instead.
    ``source`` names the configuration in those errors.
    """

    def __init__(
        self,
        config: Mapping[str, Any] | None = None,
        *,
        keep_scans: bool = True,
        source: str = "SLAM config",
        **options: Any,
    ) -> None:
        merged = dict(config or {})
        merged.update(options)
        # JSON has no NaN or infinity: name the field rather than let the encoder's message stand.
        check_values(merged, default_config(), source)
        try:
            text = json.dumps(merged, allow_nan=False)
        except (TypeError, ValueError) as e:
            raise DynslamError(f"{source}: {e}") from e
        self._core = _core.Slam(text, source)
        #: What the last :meth:`update` made of its scan: keyframe (index or None), matched,
        #: score (mean likelihood of the matched points), loop_closures, and the match's quality:
        #: points and inliers, constraint (information along laser x, y and rotation, each in
        #: [0, 1] per point), weakest (its smallest eigenvalue), reach (RMS range of the points),
        #: under_constrained, jump, unmatched, and fallback (the pose is, wholly or along some
        #: direction, the motion prior's). See :attr:`warnings`.
        self.last_update: dict[str, Any] = {}
        # The scans taken, so that the occupancy map can be built from the final poses.
        self._scans: list[Scan] = []
        self.keep_scans = bool(keep_scans)

    @property
    def config(self) -> dict[str, Any]:
        """The parameters in force, defaults filled in."""
        return dict(json.loads(self._core.config_json()))

    def update(
        self,
        scan: Scan,
        odometry: np.ndarray | None = None,
        *,
        dynamic: np.ndarray | None = None,
    ) -> np.ndarray:
        """Takes one scan; returns its laser pose ``[x, y, theta]`` as estimated now.

        ``odometry`` is the robot's odometry pose ``[x, y, theta]`` at the scan; when None, the
        scan's own :attr:`Scan.odometry` is used if it has one (a log read with
        ``use_poses=False`` has none, and the pipeline then predicts with constant velocity).
        ``dynamic`` is an optional boolean mask over the beams: beams marked True (returns of
        moving objects, from the detector) are left out of matching and of the map.

        Raises :class:`DynslamError` for a scan with no beams, a non-finite stamp or odometry,
        or a stamp earlier than the previous scan's; the pipeline is unchanged then. A scan with
        too few valid returns keeps its predicted pose (``last_update["matched"]`` is False).
        """
        ranges = scan.ranges
        if dynamic is not None:
            mask = np.asarray(dynamic, dtype=bool)
            if mask.shape != ranges.shape:
                raise DynslamError(
                    f"{scan.origin or 'scan'}: dynamic mask {mask.shape} does not match the "
                    f"{ranges.shape} ranges"
                )
            ranges = np.where(mask, np.nan, ranges)
        odom = odometry if odometry is not None else scan.odometry
        odom_list = None
        if odom is not None:
            odom_arr = np.asarray(odom, dtype=np.float64).reshape(-1)
            odom_list = [float(v) for v in odom_arr]
        out = self._core.update(
            np.ascontiguousarray(ranges, dtype=np.float64),
            np.ascontiguousarray(scan.angles, dtype=np.float64),
            float(scan.stamp),
            float(scan.range_min),
            float(scan.range_max),
            odom_list,
        )
        pose = np.array(out.pop("pose"), dtype=np.float64)
        self.last_update = out
        if self.keep_scans:
            self._scans.append(scan)
        return pose

    def finish(self) -> None:
        """Optimises the pose graph to convergence; call after the last scan."""
        self._core.finish()

    def occupancy_map(
        self, resolution: float = 0.05, remove_dynamic: bool = True
    ) -> _core.OccupancyGrid:
        """The occupancy grid of every scan taken so far, at the poses as estimated now.

        With ``remove_dynamic`` the returns of moving objects do not mark cells occupied (see
        :func:`dynslam.perception.occupancy.build_map`). ``probabilities()`` / ``classify()`` give it as a
        numpy array (row 0 at the bottom), with ``origin`` (x, y of the lower-left corner) and
        ``resolution`` (metres a cell).
        """
        from dynslam.perception.occupancy import build_map

        if not self.keep_scans:
            raise DynslamError("occupancy_map() needs the scans: this Slam was made with keep_scans=False")
        _stamps, poses = self._core.trajectory()
        grid, _stats = build_map(self.taken, poses, resolution=resolution, remove_dynamic=remove_dynamic)
        return grid

    @property
    def taken(self) -> tuple[Scan, ...]:
        """The scans taken, in order (one for each pose of :meth:`trajectory`)."""
        return tuple(self._scans)

    def trajectory(self) -> list[tuple[float, np.ndarray]]:
        """Every scan's ``(stamp, pose)`` as estimated now (loop closures move past poses)."""
        stamps, poses = self._core.trajectory()
        return [(float(t), p.copy()) for t, p in zip(stamps, poses)]

    def trajectory_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The trajectory as arrays: stamps (n,) and poses (n, 3)."""
        return self._core.trajectory()

    def keyframe_poses(self) -> np.ndarray:
        """The keyframes' poses, (k, 3)."""
        return self._core.keyframe_poses()

    def edges(self) -> list[tuple[int, int, bool]]:
        """The pose graph's edges as ``(from, to, is_loop_closure)``."""
        return list(self._core.edges())

    def map_points(self) -> np.ndarray:
        """The keyframes' points in the map frame, (m, 2)."""
        return self._core.map_points()

    @property
    def scans(self) -> int:
        """Scans taken."""
        return int(self._core.scans)

    @property
    def keyframes(self) -> int:
        """Keyframes made."""
        return int(self._core.keyframes)

    @property
    def loop_closures(self) -> int:
        """Loop closures accepted."""
        return int(self._core.loop_closures)

    @property
    def warnings(self) -> dict[str, int]:
        """Scans whose match could not be trusted, by reason, each scan counted once:
        ``unmatched`` (no match at all: too few returns, nothing above the score threshold),
        ``jumps`` (the match moved faster than ``max_speed`` / ``max_turn_rate``),
        ``under_constrained`` (the match left a direction of the pose free: a corridor, an open
        field; see ``min_constraint``), and their ``total``. Those scans' poses follow the
        motion prior (odometry, else a constant velocity that fades)."""
        return {str(k): int(v) for k, v in self._core.warnings().items()}


def in_time_order(scans: Iterable[Scan], skipped: list[str]) -> Iterator[Scan]:
    """The scans whose stamps never fall below the last one kept; where the others came from is
    appended to ``skipped`` (real logs have a few scans stamped out of order)."""
    last = -math.inf
    for scan in scans:
        if scan.stamp < last:
            skipped.append(scan.origin or f"scan {scan.index}")
            continue
        last = scan.stamp
        yield scan


def run_slam(
    dataset: Iterable[Scan],
    config: Mapping[str, Any] | None = None,
    **options: Any,
) -> list[tuple[float, np.ndarray]]:
    """Runs :class:`Slam` over every scan of ``dataset`` (a :class:`~dynslam.io.datasets.Dataset`
    or any iterable of scans), optimises the graph at the end, and returns every scan's
    ``(stamp, pose)``.

    Odometry is used where the scans carry it; open a log with ``use_poses=False`` to keep
    its (possibly corrected) poses out. A scan stamped earlier than the one before it (real logs
    have a few) is skipped, with a :class:`RuntimeWarning` giving the count, and is absent from
    the result; any other input :class:`Slam.update` refuses raises.
    """
    slam = Slam(config, **options)
    skipped: list[str] = []
    for scan in in_time_order(dataset, skipped):
        slam.update(scan)
    slam.finish()
    if skipped:
        warnings.warn(
            f"{len(skipped)} scans skipped for a stamp earlier than the previous one "
            f"(first: {skipped[0]})",
            RuntimeWarning,
            stacklevel=2,
        )
    return slam.trajectory()
