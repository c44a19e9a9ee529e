"""Type stubs of the Rust extension ``dynslam._core``."""

from __future__ import annotations

from typing import Any, final

import numpy as np
import numpy.typing as npt
from typing_extensions import Self

from . import testing as testing

__all__ = [
    "AvoidConfig",
    "DEFAULT_SCENARIO",
    "Detector",
    "DynslamError",
    "FlowMap",
    "NavConfig",
    "NavMap",
    "OccupancyGrid",
    "SimScan",
    "Simulator",
    "Slam",
    "__version__",
    "choose_velocity",
    "default_detector_config",
    "default_slam_config",
    "distance_to_path",
    "distances_to_polyline",
    "first_conflict",
    "flood_fill",
    "path_ahead",
    "scan_to_points",
    "scenario_names",
    "simplify_path",
    "testing",
]

__version__: str
DEFAULT_SCENARIO: str

class DynslamError(ValueError):
    """An input dynslam cannot use; the message names the input and the place."""

def scan_to_points(
    ranges: npt.NDArray[np.float64],
    angles: npt.NDArray[np.float64],
    pose: list[float],
    range_min: float,
    range_max: float,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], int]:
    """Valid beams to global points (Eq. 1): (points (n, 2), beam index of each, invalid count)."""

def scenario_names() -> list[str]:
    """Names of the built-in scenarios, the default first."""

@final
class SimScan:
    """One simulated scan with its ground truth."""

    @property
    def index(self) -> int: ...
    @property
    def stamp(self) -> float: ...
    @property
    def pose(self) -> tuple[float, float, float]:
        """The true laser pose (x, y, theta)."""
    @property
    def logged_pose(self) -> tuple[float, float, float]:
        """The laser pose as logged: drifting like odometry with the "realistic" noise model,
        the true pose with "ideal"; the first scan's is the true pose."""
    @property
    def ranges(self) -> npt.NDArray[np.float64]: ...
    @property
    def labels(self) -> npt.NDArray[np.int32]:
        """Per beam: mover id (>= 0), -1 static, -2 no return, -3 spurious (glass)."""
    @property
    def movers(self) -> list[dict[str, Any]]:
        """Per mover: id, pose, velocity, speed, hits, hit_centroid (or None)."""

@final
class Simulator:
    """A scenario's world, movers and lidar; produces scans with ground truth."""

    @staticmethod
    def scenario(name: str, seed: int = 0, noise: str | None = None) -> Simulator:
        """The built-in scenario; noise ("ideal" or "realistic") overrides its lidar noise model."""
    @staticmethod
    def from_toml(text: str, source: str, seed: int = 0, noise: str | None = None) -> Simulator: ...
    @staticmethod
    def from_json(text: str, source: str, seed: int = 0, noise: str | None = None) -> Simulator: ...
    @property
    def noise(self) -> str:
        """The lidar noise model: "ideal" or "realistic"."""
    @property
    def name(self) -> str: ...
    @property
    def description(self) -> str: ...
    @property
    def scans(self) -> int: ...
    @property
    def interval(self) -> float: ...
    @property
    def angles(self) -> npt.NDArray[np.float64]: ...
    @property
    def range_min(self) -> float: ...
    @property
    def range_max(self) -> float: ...
    @property
    def rate_hz(self) -> float: ...
    @property
    def next_index(self) -> int: ...
    def spec_json(self) -> str: ...
    def next_scan(self) -> SimScan | None: ...
    def step(self) -> SimScan: ...
    def set_pose(self, pose: list[float]) -> None: ...
    def command(self, vx: float, vy: float, omega: float, dt: float) -> tuple[float, float, float]: ...
    def set_give_way(self, robot_radius: float | None) -> None:
        """People and carts give way to the commanded robot of robot_radius (m) after their
        reaction time; None (the default) keeps them oblivious, walking through it."""
    def static_bounds(self) -> tuple[float, float, float, float] | None:
        """(x_min, y_min, x_max, y_max) of the static world, or None for an empty world."""
    def static_clearance(
        self, origin: tuple[float, float], width: int, height: int, resolution: float
    ) -> npt.NDArray[np.float32]:
        """Distance from each cell centre to the nearest static obstacle, shape (height, width)."""
    def movers(self) -> list[dict[str, Any]]:
        """The world's movers by id: id, kind ("person" or "cart"), name, body ("legs" or
        "circle") and size (length, width: a cart's footprint)."""
    @property
    def start_pose(self) -> tuple[float, float, float]:
        """Where a commanded robot starts: the scripted sensor path's first point facing +x,
        or the sensor's pose."""

def default_detector_config() -> str:
    """The Rust core's default detector configuration as JSON."""

@final
class Detector:
    """The streaming detector of dynamic objects, with its tracker."""

    def __new__(cls, config_json: str = "{}", source: str = "detector config") -> Self: ...
    def config_json(self) -> str: ...
    def update(
        self,
        ranges: npt.NDArray[np.float64],
        angles: npt.NDArray[np.float64],
        stamp: float,
        index: int,
        range_min: float,
        range_max: float,
        pose: list[float],
    ) -> list[dict[str, Any]]:
        """Objects: scan, stamp, points (k, 2), beams (int64 indices into ``ranges``), bbox,
        center, track, confirmed, velocity; with a ``lag`` in the config, those of the scans
        ``lag`` seconds back."""
    def finish(self) -> list[dict[str, Any]]:
        """The objects still waiting for later scans (``lag``); call after the last scan."""
    def moving_beams(self) -> npt.NDArray[np.int64]:
        """Beams of the last scan with evidence of motion, before clustering (for maps)."""
    @property
    def pose_breaks(self) -> int:
        """Scans so far that disagreed with the scan before them on the pose (no objects)."""
    @property
    def blind_beams(self) -> int:
        """Beams of the scans so far that have never returned (the free-space test does not ask them)."""
    def tracks(self) -> list[dict[str, Any]]:
        """Live tracks: id, confirmed, velocity_known, position, velocity, speed, speed_kmh, hits."""
    def predictions(self, horizon: float, step: float) -> list[tuple[int, npt.NDArray[np.float64]]]:
        """Predicted positions of confirmed tracks every ``step`` s up to ``horizon`` s."""

@final
class OccupancyGrid:
    """A 2-D occupancy grid of log-odds cells, row 0 at the bottom (y up, ROS convention).

    Without ``bounds`` it grows as scans arrive; with ``bounds = (x_min, y_min, x_max, y_max)``
    it is fixed and beams are clipped to it.
    """

    def __new__(
        cls,
        resolution: float = 0.05,
        *,
        bounds: tuple[float, float, float, float] | list[float] | None = None,
        log_odds_hit: float | None = None,
        log_odds_miss: float | None = None,
        clamp_min: float = ...,
        clamp_max: float = 5.0,
        max_free_range: float = ...,
        occupied_threshold: float = 0.65,
        free_threshold: float = 0.35,
        free_stop: float = 0.1,
    ) -> Self: ...
    def integrate(
        self,
        ranges: npt.NDArray[np.float64],
        angles: npt.NDArray[np.float64],
        pose: list[float] | tuple[float, float, float],
        range_min: float,
        range_max: float,
        exclude: npt.NDArray[np.bool_] | None = None,
    ) -> dict[str, int]:
        """Integrates one scan (GIL released); counts: hits, excluded, no_return, ignored, cells_updated."""
    def probabilities(self) -> npt.NDArray[np.float64]:
        """Occupancy probability per cell, shape (height, width), row 0 at the bottom."""
    def log_odds(self) -> npt.NDArray[np.float32]:
        """Log-odds per cell, shape (height, width), row 0 at the bottom."""
    def classify(self) -> npt.NDArray[np.int8]:
        """ROS occupancy per cell: -1 unknown, 0 free, 100 occupied; shape (height, width)."""
    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) of the lower-left corner of cell (0, 0)."""
    @property
    def resolution(self) -> float: ...
    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) in cells."""
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def fixed(self) -> bool: ...
    @property
    def scans(self) -> int: ...
    def config(self) -> dict[str, float]: ...
    def world_to_cell(self, x: float, y: float) -> tuple[int, int] | None: ...
    def cell_to_world(self, ix: int, iy: int) -> tuple[float, float]: ...
    def clear(self) -> None: ...

@final
class Slam:
    """The streaming 2D SLAM of the Rust core (see dynslam.perception.slam)."""

    def __new__(cls, config_json: str = "{}", source: str = "SLAM config") -> Self: ...
    def config_json(self) -> str: ...
    def update(
        self,
        ranges: npt.NDArray[np.float64],
        angles: npt.NDArray[np.float64],
        stamp: float,
        range_min: float,
        range_max: float,
        odometry: list[float] | None = None,
    ) -> dict[str, Any]:
        """One scan (GIL released): pose (x, y, theta), keyframe, matched, score, loop_closures,
        and the match's quality: points, inliers, constraint (x, y, theta), weakest, reach,
        under_constrained, jump, unmatched, fallback."""
    def finish(self) -> None: ...
    def trajectory(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(stamps (n,), poses (n, 3)) of every scan, as estimated now."""
    def keyframe_poses(self) -> npt.NDArray[np.float64]: ...
    def edges(self) -> list[tuple[int, int, bool]]: ...
    def map_points(self) -> npt.NDArray[np.float64]: ...
    @property
    def scans(self) -> int: ...
    @property
    def keyframes(self) -> int: ...
    @property
    def loop_closures(self) -> int: ...
    def warnings(self) -> dict[str, int]:
        """Scans whose match could not be trusted: unmatched, jumps, under_constrained, total."""

def default_slam_config() -> str:
    """The Rust core's default SLAM configuration as JSON."""

# --------------------------------------------------------------------------------------------
# Navigation (crates/dynslam-py/src/nav.rs)

@final
class NavConfig:
    """The settings of a :class:`NavMap`; an argument left out takes the core's default (the one
    place the defaults are written). ``unknown`` is "free", "lethal" or a cost in [0, 1]. Blobs
    of occupied cells at most ``small_obstacle_size`` m across (a person standing) are kept
    ``small_obstacle_berth`` m further off (default: none)."""

    def __new__(
        cls,
        *,
        robot_radius: float | None = None,
        inflation_radius: float | None = None,
        cost_decay: float | None = None,
        cost_scale: float | None = None,
        unknown: str | float | None = None,
        occupied_threshold: float | None = None,
        free_threshold: float | None = None,
        small_obstacle_size: float | None = None,
        small_obstacle_berth: float | None = None,
    ) -> Self: ...
    @property
    def robot_radius(self) -> float: ...
    @property
    def inflation_radius(self) -> float: ...
    @property
    def cost_decay(self) -> float: ...
    @property
    def cost_scale(self) -> float: ...
    @property
    def unknown(self) -> str | float: ...
    @property
    def occupied_threshold(self) -> float: ...
    @property
    def free_threshold(self) -> float: ...
    @property
    def small_obstacle_size(self) -> float: ...
    @property
    def small_obstacle_berth(self) -> float: ...

@final
class NavMap:
    """The navigation cost map: inflated obstacles, unknown space per policy, dynamic objects;
    plans with A* (8-connected, octile, no corner cutting), built with a :class:`NavConfig`
    (default: the core's)."""

    def __new__(
        cls,
        grid: OccupancyGrid,
        *,
        config: NavConfig | None = None,
    ) -> Self: ...
    @staticmethod
    def from_classes(
        values: npt.NDArray[np.int8],
        resolution: float,
        origin: tuple[float, float] | list[float],
        *,
        config: NavConfig | None = None,
    ) -> NavMap:
        """From ROS values (int8 (height, width), row 0 at the bottom): -1 unknown, 0..100 %."""
    @staticmethod
    def from_grid(
        grid: OccupancyGrid | Any,
        padding: float = 0.0,
        include: list[tuple[float, float]] | tuple[tuple[float, float], ...] = ...,
        *,
        config: NavConfig | None = None,
    ) -> NavMap:
        """The grid (an OccupancyGrid, or anything with classify(), resolution, origin) grown
        with unknown cells to hold the points of ``include`` with ``padding`` m around them and
        around the grid; an error when they lie too far off (over 4 x 10^7 cells)."""
    def costs(self) -> npt.NDArray[np.float32]:
        """(height, width): 0..1 traversable, inf lethal."""
    def lethal(self) -> npt.NDArray[np.bool_]: ...
    def distances(self) -> npt.NDArray[np.float32]:
        """Distance (m) to the nearest static obstacle, inf when there is none."""
    def classes(self) -> npt.NDArray[np.int8]: ...
    def config(self) -> dict[str, Any]: ...
    @property
    def origin(self) -> tuple[float, float]: ...
    @property
    def resolution(self) -> float: ...
    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    def world_to_cell(self, x: float, y: float) -> tuple[int, int] | None: ...
    def cell_to_world(self, ix: int, iy: int) -> tuple[float, float]: ...
    def is_free(self, x: float, y: float) -> bool: ...
    def first_blocked(self, points: npt.NDArray[np.float64]) -> int | None:
        """Index of the first of ``points`` (n, 2) off the map or lethal, or None."""
    def set_dynamic_objects(
        self, objects: list[tuple[float, float, float, float, float]], horizon: float = 2.0, step: float = 0.25
    ) -> int:
        """Objects (x, y, radius, vx, vy) stamped every ``step`` s up to ``horizon`` s; cells stamped."""
    def clear_dynamic_objects(self) -> None: ...
    def plan(self, start: list[float] | tuple[float, float], goal: list[float] | tuple[float, float]) -> dict[str, Any] | None:
        """GIL released: path ((n, 2) float64), cells ((n, 2) int64), cost (m, weighted), expanded."""
    def smooth(
        self, path: npt.NDArray[np.float64], tolerance: float = 0.05, spacing: float | None = None
    ) -> npt.NDArray[np.float64]: ...
    def free_goal_near(
        self, x: float, y: float, max_radius: float = 1.0, from_xy: list[float] | tuple[float, float] | None = None
    ) -> tuple[float, float] | None: ...
    def next_frontier_goal(
        self,
        robot_xy: list[float] | tuple[float, float],
        min_size: int = 5,
        travel_weight: float = 1.0,
        sensor_range: float = 3.0,
        exclude: list[tuple[float, float, float]] = ...,
        static_only: bool = False,
    ) -> dict[str, Any] | None:
        """target, cell, score, gain (m²), travel_cost (m), group, groups, candidates; None when
        done. ``exclude``: discs (x, y, radius) whose frontier targets are left out;
        ``static_only``: search without the dynamic objects (is any frontier left at all)."""
    def frontiers(self) -> list[dict[str, Any]]:
        """Per group: cells ((k, 2) float64), size, centroid (x, y), target (x, y)."""

def first_conflict(
    path: npt.NDArray[np.float64],
    from_index: int,
    centers: npt.NDArray[np.float64],
    clearance: float = 0.5,
) -> tuple[int, int, float] | None:
    """(object_index, path_index, distance) of the first segment ahead within ``clearance``."""

def distance_to_path(path: npt.NDArray[np.float64], from_index: int, x: float, y: float) -> tuple[float, int] | None: ...
def simplify_path(points: npt.NDArray[np.float64], tolerance: float) -> npt.NDArray[np.float64]:
    """Douglas-Peucker: the points (n, 2) needed to keep every point within ``tolerance`` m."""
def path_ahead(path: npt.NDArray[np.float64], here: tuple[float, float], skip: float) -> npt.NDArray[np.float64]:
    """The part of ``path`` after the robot's projection on it, less the points within
    ``skip`` m of it (but the last)."""
def distances_to_polyline(points: npt.NDArray[np.float64], line: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Distance (n,) of each of ``points`` (n, 2) to the polyline ``line`` (m, 2), m >= 1."""
def flood_fill(open: npt.NDArray[np.bool_], seed: tuple[int, int]) -> npt.NDArray[np.bool_]:
    """Cells of ``open`` (height, width) 4-connected to ``seed`` (ix, iy) through open cells."""
# --- velocity check against predicted movers (dynslam_core::avoid) ------------------------------

@final
class FlowMap:
    """Where and which way people and vehicles have been seen moving, per cell and heading."""

    def __new__(cls, resolution: float = 0.2, min_seconds: float = 1.0) -> Self: ...
    def record(self, positions: npt.NDArray[np.float64], velocities: npt.NDArray[np.float64], seconds: float) -> None:
        """Adds ``seconds`` of motion for each row of positions (N, 2) at velocities (N, 2)."""
    def predict(
        self, x: float, y: float, vx: float, vy: float, steps: int = 30, step: float = 0.1, max_turn: float = 3.0
    ) -> npt.NDArray[np.float64]:
        """Predicted positions (steps, 2) of a mover, steered along the headings seen."""
    def __len__(self) -> int: ...

@final
class AvoidConfig:
    """The settings of :func:`choose_velocity`; an argument left out takes the core's default
    (the one place the defaults are written)."""

    def __new__(
        cls,
        *,
        robot_radius: float | None = None,
        margin: float | None = None,
        horizon: float | None = None,
        static_horizon: float | None = None,
        evade_static_horizon: float | None = None,
        step: float | None = None,
        max_speed: float | None = None,
        max_accel: float | None = None,
        directions: int | None = None,
        flow_weight: float | None = None,
        flow_max_turn: float | None = None,
        braking: bool | None = None,
        commit_weight: float | None = None,
        stop_at_walls: bool | None = None,
    ) -> Self: ...
    @property
    def robot_radius(self) -> float: ...
    @property
    def margin(self) -> float: ...
    @property
    def horizon(self) -> float: ...
    @property
    def static_horizon(self) -> float: ...
    @property
    def evade_static_horizon(self) -> float: ...
    @property
    def step(self) -> float: ...
    @property
    def max_speed(self) -> float: ...
    @property
    def max_accel(self) -> float: ...
    @property
    def directions(self) -> int: ...
    @property
    def flow_weight(self) -> float: ...
    @property
    def flow_max_turn(self) -> float: ...
    @property
    def braking(self) -> bool: ...
    @property
    def commit_weight(self) -> float: ...
    @property
    def stop_at_walls(self) -> bool: ...

def choose_velocity(
    nav_map: NavMap | None,
    position: tuple[float, float],
    current: tuple[float, float],
    wanted: tuple[float, float],
    movers: npt.NDArray[np.float64],
    previous: tuple[float, float] | None = None,
    flow: FlowMap | None = None,
    config: AvoidConfig | None = None,
) -> tuple[float, float, float, bool]:
    """A safe velocity near ``wanted`` against movers (M, 6: x, y, vx, vy, radius, half_length)
    and the static lethal cells of ``nav_map``; returns (vx, vy, clearance, evasive)."""
