"""The parameters of navigation (:class:`NavigationConfig`), apart from the decisions that use
them (:mod:`dynslam.navigation.navigator`), so that the drivers' configs can hold them without
the navigator. The velocity check's defaults are the core's (``_core.AvoidConfig``), written
once there."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.io.config import check_config

__all__ = ["NavigationConfig"]

_AVOID = _core.AvoidConfig()
_MAP = _core.NavConfig()


@dataclass
class NavigationConfig:
    """Parameters of navigation. The defaults suit a 0.6 m holonomic platform among walkers."""

    #: Radius of the robot's footprint (m).
    robot_radius: float = _AVOID.robot_radius
    #: Distance from obstacles out to which cells cost more (m).
    inflation_radius: float = _MAP.inflation_radius
    #: Blobs in the map at most this big across (m) are kept ``small_obstacle_berth`` (m)
    #: further off: a person standing still is mapped as two legs 0.33 m across, while their
    #: body reaches 0.25 m from their centre; a pillar of 0.6 m is not small.
    small_obstacle_size: float = 0.45
    small_obstacle_berth: float = 0.2
    #: Cruising speed (m/s) on a path, and acceleration (m/s²) of the platform.
    max_speed: float = 0.6
    max_accel: float = _AVOID.max_accel
    #: Top speed (m/s) the velocity check may use to step out of a walker's way: walkers go
    #: 0.8-1.5 m/s, and one that catches up from behind cannot be escaped at cruising speed.
    evade_speed: float = _AVOID.max_speed
    #: Pure-pursuit lookahead (m).
    lookahead: float = 0.6
    #: Distance (m) at which a goal counts as reached.
    goal_tolerance: float = 0.3
    #: The paper's rule: an object this close (m) to the path ahead stops the robot.
    stop_clearance: float = 0.5
    #: How far ahead in time (s) objects' predicted motion enters the map, and its step.
    prediction_horizon: float = 2.0
    prediction_step: float = 0.25
    #: Footprint radius (m) given to a detected object: half its box diagonal, within these.
    min_object_radius: float = 0.3
    max_object_radius: float = 0.8
    #: Seconds between plans as the map grows, and between rebuilds of the navigation map.
    replan_period: float = 2.0
    map_period: float = 0.5
    #: How far (m) from a blocked goal a free one may be chosen.
    blocked_goal_radius: float = 1.5
    #: Cost of unknown cells in [0, 1] ("free" and "lethal" also allowed): paths may cross
    #: unknown space, which is where an exploring robot must go.
    unknown_cost: float | str = _MAP.unknown
    #: Frontier groups smaller than this many cells are ignored.
    frontier_min_size: int = 8
    #: Weight of travel cost (m) against expected new area (m²) when choosing a frontier.
    frontier_travel_weight: float = 1.0
    #: Range (m) within which the lidar is expected to map a frontier's surroundings.
    sensor_range: float = 4.0
    #: Seconds between checks that the current frontier goal is still a frontier.
    goal_check_period: float = 1.0
    #: Checks in a row that find no frontier the static map reaches before exploration ends
    #: (people and vehicles do not count: while they alone hide the frontiers the robot waits;
    #: this guards against a frontier lost for a moment as the map is rebuilt).
    finish_checks: int = 3
    #: A frontier goal the planner finds no path to is left out for this long (s), with the
    #: frontier targets within this distance (m) of it.
    excluded_goal_time: float = 30.0
    excluded_goal_radius: float = 0.75
    #: Unknown space (m) added around the map so that its edge is a frontier and goals beyond
    #: it can be planned to.
    map_padding: float = 1.0
    #: Gap (m) the velocity check keeps from movers over its horizon (s).
    avoid_margin: float = _AVOID.margin
    avoid_horizon: float = _AVOID.horizon
    #: Seconds of a step aside checked against walls: long enough not to back into a corner.
    avoid_evade_static_horizon: float = _AVOID.evade_static_horizon
    #: Whether the velocity check also judges each step aside held briefly and then braked.
    avoid_braking: bool = _AVOID.braking
    #: The flow map: where and which way tracked objects have been seen moving, in cells of
    #: ``flow_resolution`` m, each steering predictions once it has seen ``flow_min_seconds``
    #: of motion. The velocity check foresees each mover along the ways others took as well
    #: as straight on, with weight ``avoid_flow_weight`` (0 switches it off).
    flow_resolution: float = 0.2
    flow_min_seconds: float = 1.0
    avoid_flow_weight: float = _AVOID.flow_weight
    #: Weight of changing the step aside from one cycle to the next (see ``choose_velocity``):
    #: the platform needs |Δv| / ``max_accel`` to carry a step out, so a check that swings
    #: between near-equal steps every cycle has the robot execute none of them. 0 switches it
    #: off.
    avoid_commit_weight: float = _AVOID.commit_weight
    #: Whether the velocity check foresees a mover heading for a wall stopping there rather
    #: than walking through it.
    avoid_stop_at_walls: bool = _AVOID.stop_at_walls
    #: Extra berth (m per m/s of a mover's speed) the velocity check adds to its footprint.
    speed_berth: float = 0.1
    #: Extra berth (m per m/s of a mover's speed) its footprint gets in the navigation map: a
    #: cart at 1.8 m/s is kept 0.54 m further off than a standing person.
    plan_speed_berth: float = 0.3
    #: Speed (m/s) assumed, towards the robot, for an object whose track is not confirmed yet.
    unknown_speed: float = 1.0

    def validate(self, source: str = "navigation config", prefix: str = "") -> None:
        """Raise :class:`DynslamError` naming the first bad parameter (``prefix`` qualifies it:
        ``"navigation."``): every number finite, the counts whole and >= 0, ``unknown_cost`` a
        cost in [0, 1], "free" or "lethal"."""
        check_config(dataclasses.asdict(self), NavigationConfig, source, prefix)
        cost = self.unknown_cost
        if isinstance(cost, str) and cost not in ("free", "lethal") or not isinstance(cost, str) and not 0.0 <= cost <= 1.0:
            raise DynslamError(f"{source}: {prefix}unknown_cost = {cost!r}: expected a cost in [0, 1], 'free' or 'lethal'")
