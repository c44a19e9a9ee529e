"""The robot's own footprint: returns from parts of the robot, masked in the laser frame.

A lidar mounted on a robot sees pieces of it (a mast, a bumper, a wheel). Those returns move with
the sensor, so detection reports them as moving and SLAM and maps take them for structure. ROS's
``laser_filters`` masks them with a polygon in the laser frame; so does :class:`Footprint`.
Masked beams read as NaN (no return) before anything else sees the scan, and count among the
scan's invalid returns, so beam indices stay those of the recording.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dynslam.errors import DynslamError
from dynslam.io.config import read_text
from dynslam.io.datasets.scan import Scan

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["Footprint"]


class Footprint:
    """A simple polygon in the laser frame (x forward, y left, metres) whose returns are dropped."""

    def __init__(self, vertices: Sequence[Sequence[float]] | np.ndarray, source: str = "footprint") -> None:
        """``vertices``: at least 3 finite (x, y) corners in order; ``source`` names them in errors."""
        try:
            poly = np.asarray(vertices, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise DynslamError(f"{source}: footprint corners must be numbers: {e}") from e
        if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
            raise DynslamError(f"{source}: a footprint needs at least 3 corners of (x, y), got shape {poly.shape}")
        bad = np.flatnonzero(~np.isfinite(poly).all(axis=1))
        if bad.size:
            raise DynslamError(f"{source}: footprint corner {int(bad[0])} is not finite: {poly[bad[0]].tolist()}")
        area = 0.5 * float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
        if abs(area) < 1e-9:
            raise DynslamError(f"{source}: the footprint polygon has no area")
        self.vertices = poly
        self.source = source

    @classmethod
    def parse(cls, text: str) -> Footprint:
        """From ``"x,y;x,y;x,y..."`` or the path of a TOML file with ``polygon = [[x, y], ...]``."""
        path = Path(text)
        if text.endswith(".toml") or path.is_file():
            try:
                data = tomllib.loads(read_text(path, "footprint"))
            except tomllib.TOMLDecodeError as e:
                raise DynslamError(f"{path}: {e}") from e
            table = data.get("footprint", data)
            if "polygon" not in table:
                raise DynslamError(f"{path}: missing required field 'polygon' ([[x, y], ...] in the laser frame)")
            return cls(table["polygon"], f"{path}: polygon")
        corners = []
        for i, pair in enumerate(filter(None, (p.strip() for p in text.split(";")))):
            parts = pair.split(",")
            try:
                if len(parts) != 2:
                    raise ValueError
                corners.append((float(parts[0]), float(parts[1])))
            except ValueError:
                raise DynslamError(f"--footprint: corner {i} {pair!r} is not 'x,y'") from None
        return cls(corners, "--footprint")

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each of the (n, 2) laser-frame ``points`` lies inside (even-odd rule)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        x, y = pts[:, 0:1], pts[:, 1:2]
        ax, ay = self.vertices[:, 0], self.vertices[:, 1]
        bx, by = np.roll(ax, -1), np.roll(ay, -1)
        crosses = (ay > y) != (by > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = ax + (y - ay) * (bx - ax) / (by - ay)
        inside = np.logical_and(crosses, x < at)
        return (np.count_nonzero(inside, axis=1) % 2) == 1

    def apply(self, scan: Scan) -> int:
        """Masks ``scan``'s returns inside the footprint (ranges set to NaN); returns how many."""
        valid = np.flatnonzero(scan.valid)
        if valid.size == 0:
            return 0
        r = scan.ranges[valid]
        a = scan.angles[valid]
        hit = self.contains(np.c_[r * np.cos(a), r * np.sin(a)])
        if not hit.any():
            return 0
        ranges = np.array(scan.ranges, dtype=np.float64, copy=True)
        ranges[valid[hit]] = np.nan
        scan.ranges = ranges
        scan._valid = None  # recomputed from the masked ranges
        return int(hit.sum())
