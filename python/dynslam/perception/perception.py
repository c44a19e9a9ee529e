"""The perception half of a cycle, shared by the simulator's closed loop and the live robot:
scan -> pose (SLAM, or given) -> detection and tracking -> occupancy grid without the dynamic
returns. What is done with it (the navigation map, the plan) is the
:class:`~dynslam.autonomy.cycle.Cycle`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.geometry import compose
from dynslam.io.datasets import Scan
from dynslam.perception.detection import Detector, DetectorConfig, DynamicObject
from dynslam.perception.occupancy import dynamic_mask
from dynslam.perception.slam import Slam

__all__ = ["Perception", "Perceived"]


@dataclass
class Perceived:
    """What :meth:`Perception.step` made of one scan."""

    #: Laser pose [x, y, theta] in the world frame.
    pose: np.ndarray
    #: Dynamic objects detected in the scan.
    objects: list[DynamicObject]
    #: Per beam: whether its return was left out of the occupied cells (dynamic).
    dynamic: np.ndarray
    #: The tracker's live tracks, by id.
    tracks: dict[int, dict[str, Any]]


class Perception:
    """SLAM (optional), the detector and the occupancy grid of one robot.

    ``start`` is the laser's pose in the world frame at the first scan; SLAM's poses (the first
    scan at [0 0 0]) are composed onto it. A beam carves free cells up to ``max_free_range``
    (m) at most.
    """

    def __init__(
        self,
        start: np.ndarray,
        *,
        slam: Slam | None,
        detector: DetectorConfig,
        resolution: float,
        max_free_range: float,
    ) -> None:
        self.start = np.asarray(start, dtype=np.float64)
        self.slam = slam
        # The robot acts on what it sees now: no lag waiting for later scans to decide objects.
        # No track continuation either: the planner already coasts confirmed tracks on their
        # predictions, and continued objects held passages shut (explore seed 3002: coverage
        # 0.992 without, 0.952 with). No pose breaks: a break drops the tracks, and the planner
        # must keep steering round the people it tracked while the detector warms up again.
        self.detector = Detector(replace(detector, lag=0.0, continue_gate=0.0, max_see_through=1.0))
        self.grid = _core.OccupancyGrid(resolution, max_free_range=max_free_range)

    def step(self, scan: Scan, *, odometry: np.ndarray | None = None, pose: np.ndarray | None = None) -> Perceived:
        """One scan: its world pose from SLAM (or ``pose`` when there is no SLAM), its dynamic
        objects, and the grid updated without them."""
        if self.slam is not None:
            pose = compose(self.start, self.slam.update(scan, odometry=odometry))
        elif pose is None:
            raise DynslamError(f"{scan.origin or 'scan'}: no SLAM and no pose given")
        pose = np.asarray(pose, dtype=np.float64)
        objects = self.detector.update(scan, pose)
        dynamic = dynamic_mask(scan, objects)
        dynamic[self.detector.moving_beams()] = True
        # No-return beams carve no free space: a dropped return in front of a wall would clear
        # the cells behind it, and the frontiers there could never be reached.
        ranges = np.where(scan.valid, scan.ranges, np.nan)
        self.grid.integrate(
            ranges, scan.angles, [float(v) for v in pose], scan.range_min, scan.range_max, exclude=dynamic
        )
        tracks = {t["id"]: t for t in self.detector.tracks()}
        return Perceived(pose, objects, dynamic, tracks)
