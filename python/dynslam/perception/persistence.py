"""Label-free scoring of detections on real logs: does the place stay occupied?

A walking person occupies a spot for a fraction of a second; a wall, a shelf or a parked cart
returns from the same spot in most scans. So a detection whose surroundings (``radius``, 0.3 m)
hold returns in at least ``share`` (half) of the scans within ``window`` seconds (5 s) before and
after it is on something that stays put: a false object, whatever the labels say. This needs no
labels, so it scores any recording, moving sensor or not, in whatever frame the poses put it.

The rule errs on the side of the detector: a place out of view in some of those scans counts as
empty there. A person who stands still for most of the window counts as static, which is what a
detector of *moving* objects must not report either.

:func:`structure_cells` and :func:`structure_coverage` measure a map the same way: the cells that
returns hit in many scans are structure, and a map that removes moving objects must keep them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PosedPoints",
    "persistent_places",
    "structure_cells",
    "structure_coverage",
]

#: Radius (m) of a place's surroundings.
RADIUS = 0.3
#: Seconds before and after a detection that are looked at.
WINDOW = 5.0
#: Share of those scans that must hold a return near the place for it to stay put.
SHARE = 0.5


@dataclass
class PosedPoints:
    """The valid returns of a log's scans in one global frame, in time order."""

    #: Stamp of each scan (s), non-decreasing.
    stamps: np.ndarray
    #: Per scan, its valid returns in the global frame, (n_k, 2).
    points: list[np.ndarray]

    @classmethod
    def from_scans(cls, scans: Sequence[object], poses: Sequence[np.ndarray]) -> PosedPoints:
        """From :class:`~dynslam.io.datasets.Scan` objects and the laser pose used for each."""
        if len(scans) != len(poses):
            raise ValueError(f"{len(scans)} scans but {len(poses)} poses")
        stamps = np.array([float(s.stamp) for s in scans], dtype=np.float64)  # type: ignore[attr-defined]
        points = [s.points_global(np.asarray(p, dtype=np.float64)) for s, p in zip(scans, poses)]  # type: ignore[attr-defined]
        return cls(stamps, points)


def persistent_places(
    log: PosedPoints,
    places: np.ndarray,
    stamps: np.ndarray,
    *,
    radius: float = RADIUS,
    window: float = WINDOW,
    share: float = SHARE,
) -> np.ndarray:
    """For each place ``places[i]`` (global, (m, 2)) seen at ``stamps[i]``: whether its
    surroundings hold returns in at least ``share`` of the log's scans within ``window`` s."""
    places = np.asarray(places, dtype=np.float64).reshape(-1, 2)
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if places.shape[0] != stamps.shape[0]:
        raise ValueError(f"{places.shape[0]} places but {stamps.shape[0]} stamps")
    m = places.shape[0]
    hits = np.zeros(m, dtype=np.int64)
    looked = np.zeros(m, dtype=np.int64)
    if m == 0:
        return np.zeros(0, dtype=bool)
    r2 = radius * radius
    order = np.argsort(stamps, kind="stable")
    sorted_stamps = stamps[order]
    for k, t in enumerate(log.stamps):
        # The places whose window holds scan k.
        lo = np.searchsorted(sorted_stamps, t - window, side="left")
        hi = np.searchsorted(sorted_stamps, t + window, side="right")
        if lo >= hi:
            continue
        idx = order[lo:hi]
        looked[idx] += 1
        pts = log.points[k]
        if pts.shape[0] == 0:
            continue
        near = np.zeros(idx.size, dtype=bool)
        # Chunks keep the distance matrix small on long scans with many places.
        for start in range(0, idx.size, 256):
            block = places[idx[start : start + 256]]
            lo_xy = block.min(axis=0) - radius
            hi_xy = block.max(axis=0) + radius
            inside = np.all((pts >= lo_xy) & (pts <= hi_xy), axis=1)
            cand = pts[inside]
            if cand.shape[0] == 0:
                continue
            d2 = ((block[:, None, :] - cand[None, :, :]) ** 2).sum(axis=2)
            near[start : start + 256] = (d2 <= r2).any(axis=1)
        hits[idx] += near
    return hits >= np.ceil(share * np.maximum(looked, 1))


def structure_cells(log: PosedPoints, resolution: float, min_scans: int = 10) -> set[tuple[int, int]]:
    """Cells (``floor(xy / resolution)``) that returns hit in at least ``min_scans`` scans."""
    counts: dict[tuple[int, int], int] = {}
    for pts in log.points:
        if pts.shape[0] == 0:
            continue
        cells = np.unique(np.floor(pts / resolution).astype(np.int64), axis=0)
        for cx, cy in cells:
            key = (int(cx), int(cy))
            counts[key] = counts.get(key, 0) + 1
    return {c for c, n in counts.items() if n >= min_scans}


def structure_coverage(
    cells: set[tuple[int, int]],
    occupied: np.ndarray,
    origin: Sequence[float],
    resolution: float,
    reach: int = 1,
) -> float:
    """Share of ``cells`` with an occupied map cell within ``reach`` cells (a neighbour counts).

    ``occupied`` is the map's boolean grid indexed ``[row, col]`` = ``[y, x]`` with cell (0, 0)
    at ``origin`` (x, y of its lower-left corner), cells of ``resolution`` metres as the
    structure cells.
    """
    if not cells:
        return 1.0
    rows, cols = occupied.shape
    covered = 0
    for cx, cy in cells:
        # The map's cell under the structure cell's centre (the two grids need not be aligned).
        c = int(np.floor(((cx + 0.5) * resolution - origin[0]) / resolution))
        r = int(np.floor(((cy + 0.5) * resolution - origin[1]) / resolution))
        r0, r1 = max(r - reach, 0), min(r + reach + 1, rows)
        c0, c1 = max(c - reach, 0), min(c + reach + 1, cols)
        if r0 < r1 and c0 < c1 and occupied[r0:r1, c0:c1].any():
            covered += 1
    return covered / len(cells)
