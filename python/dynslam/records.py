"""What one cycle of the closed loop produced, for visualisers and reports.

The pipeline fills these plain records; visualisers (rerun, the summary picture) only read them,
so a visualiser can be switched off without touching the pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["CycleRecord", "GridSnapshot", "ObjectRecord", "RunRecord"]


@dataclass
class GridSnapshot:
    """The occupancy grid as the robot knows it, in the world frame."""

    #: ROS occupancy per cell: -1 unknown, 0 free, 100 occupied; shape (height, width), row 0 at
    #: the bottom (y up).
    cells: np.ndarray
    #: World (x, y) of the lower-left corner of cell (0, 0).
    origin: tuple[float, float]
    #: Metres a cell.
    resolution: float


@dataclass
class ObjectRecord:
    """A dynamic object detected in one cycle."""

    #: Centre (x, y), world frame.
    center: tuple[float, float]
    #: (x_min, y_min, x_max, y_max).
    bbox: tuple[float, float, float, float]
    #: Track id, or None before the tracker took it.
    track: int | None
    #: Track velocity (vx, vy) in m/s once known, else None.
    velocity: tuple[float, float] | None


@dataclass
class CycleRecord:
    """One cycle: scan -> poses -> detection and tracking -> navigation map -> plan -> command."""

    #: Cycle number from 0.
    index: int
    #: Simulated (or wall-clock) time in seconds.
    stamp: float
    #: Estimated robot (laser) pose [x, y, theta] in the world frame.
    pose: tuple[float, float, float]
    #: True pose when a simulator knows it, else None.
    true_pose: tuple[float, float, float] | None
    #: Scan returns in the world frame, shape (n, 2), and which of them are dynamic (n,).
    points: np.ndarray
    dynamic: np.ndarray
    #: Objects detected in this cycle.
    objects: list[ObjectRecord]
    #: Predicted centres of confirmed tracks: (track id, array (k, 2) of future positions).
    predictions: list[tuple[int, np.ndarray]]
    #: The path being followed (m, 2), world frame, or None.
    path: np.ndarray | None
    #: Why the planner planned anew in this cycle ("start", "object", "goal", "map", "blocked"),
    #: or None when it did not.
    replan: str | None
    #: Whether the robot was stopped by the 0.5 m rule in this cycle.
    stopped: bool
    #: Whether the velocity check overrode the path follower to keep clear of a mover.
    evasive: bool
    #: The goal being driven to, or None.
    goal: tuple[float, float] | None
    #: Commanded velocity (vx, vy) in the world frame, and turn rate.
    command: tuple[float, float, float]
    #: The occupancy grid when it was rebuilt in this cycle (not every cycle), else None.
    grid: GridSnapshot | None
    #: Time the cycle took in milliseconds (everything but visualisation).
    cycle_ms: float
    #: True positions of people and vehicles (id, x, y, radius) when a simulator knows them.
    movers: list[tuple[int, float, float, float]] = field(default_factory=list)
    #: Robot footprint radius in metres.
    robot_radius: float = 0.3
    #: The robot's world-frame velocity (vx, vy) the cycle planned from: measured by the driver
    #: (the simulator), or estimated from the last poses (the live robot).
    velocity: tuple[float, float] = (0.0, 0.0)


@dataclass
class RunRecord:
    """What a whole run leaves for the summary picture and table."""

    #: The final occupancy grid.
    grid: GridSnapshot
    #: Estimated and true robot trajectories, arrays (n, 3).
    trajectory: np.ndarray
    true_trajectory: np.ndarray | None
    #: Per mover id: its true positions over the run, array (k, 2).
    mover_tracks: dict[int, np.ndarray]
    #: Every detected object centre over the run, array (k, 2), and its track id (-1 for none).
    object_centers: np.ndarray
    object_tracks: np.ndarray
    #: Goals driven to, in order.
    goals: list[tuple[float, float]]
    #: Where the robot stopped for an object (x, y).
    stops: list[tuple[float, float]]
    #: The metrics of the run (see dynslam.sim.closed_loop.RunMetrics.to_dict()).
    metrics: dict[str, Any]
    #: A title for pictures.
    title: str = ""
