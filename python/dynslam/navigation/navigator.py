"""Navigation among moving people: the navigation map, plans and re-plans, the paper's rules and
the velocity the robot is given, one cycle at a time.

The searching is in the Rust core (:class:`dynslam._core.NavMap`: inflation by a distance
transform, dynamic objects and their predicted motion, grid A*, path smoothing, frontiers, free
goals; :func:`dynslam._core.choose_velocity`: the check against predicted movers). This module
holds the decisions:

- **Plan** when there is no path, when the goal changes, every ``replan_period`` seconds as the
  map grows, and when the path ahead crosses a lethal cell.
- **The 0.5 m rule** (the paper's): when a dynamic object's centre is within ``stop_clearance``
  of the path still ahead, stop and plan anew from the current pose; the new plan keeps clear of
  the object's footprint and predicted motion. While no clear path exists the robot waits.
- **The blocked-goal rule**: when an object stands on the goal, drive to the nearest free cell
  around it that can be reached, and back to the goal once it is free.
- **Active SLAM**: in exploration the goal is the frontier with the best expected new area
  against travel cost; exploration ends when no frontier is left that the static map (people
  and vehicles left out) reaches.
- **Following**: a holonomic pure-pursuit on the smoothed path, slowing for the goal, then the
  velocity check, which may step aside from a person walking at the robot.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any, Literal, Mapping, Sequence

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.navigation.config import NavigationConfig
from dynslam.perception.detection import DynamicObject

__all__ = ["NavStep", "Navigator"]


@dataclass
class NavStep:
    """What :meth:`Navigator.step` decided."""

    #: Velocity to command (vx, vy) in m/s, world frame.
    velocity: tuple[float, float]
    #: The path followed (n, 2), or None.
    path: np.ndarray | None
    #: Why a plan was made in this cycle, or None.
    replan: str | None
    #: Whether the 0.5 m rule holds the robot.
    stopped: bool
    #: Whether the velocity check overrode the path follower.
    evasive: bool


@dataclass
class _Obstacle:
    x: float
    y: float
    radius: float
    vx: float
    vy: float
    #: Half length (m) of the footprint's axis along the velocity (a capsule; 0: a disc).
    half_length: float = 0.0
    #: Whether the velocity is a confirmed track's (not assumed for an object just seen).
    tracked: bool = False


class Navigator:
    """The navigation decisions of one robot, fed once a cycle."""

    def __init__(
        self,
        config: NavigationConfig | None = None,
        mode: Literal["explore", "goal"] = "goal",
        goal: tuple[float, float] | None = None,
    ) -> None:
        self.config = config or NavigationConfig()
        self.mode = mode
        #: The goal asked for (goal mode) and the goal driven to now.
        self.target_goal = goal
        self.goal: tuple[float, float] | None = goal
        #: Whether exploration is over (no reachable frontier left).
        self.finished = False
        #: Stops by the 0.5 m rule, re-plans by reason, goals in order, stop positions.
        self.stops = 0
        self.replans: Counter[str] = Counter()
        self.goal_history: list[tuple[float, float]] = [] if goal is None else [goal]
        self.stop_points: list[tuple[float, float]] = []
        self._map: Any = None
        self._path: np.ndarray | None = None
        self._index = 0
        self._last_plan = -math.inf
        self._last_goal_check = -math.inf
        self._no_frontier = 0
        self._held = False
        self._planned_once = False
        self._frontier_cells: np.ndarray | None = None
        # Largest half extents (along, across its velocity) each live track has shown.
        self._extent: dict[int, tuple[float, float]] = {}
        # Frontier goals the planner found no path to, left out until the stamp given.
        self._excluded: list[tuple[float, float, float]] = []
        #: Where and which way tracked objects have been seen moving (see ``flow_resolution``).
        self.flow = _core.FlowMap(self.config.flow_resolution, self.config.flow_min_seconds)
        cfg = self.config
        # The velocity check's settings, checked once, at construction (as the config is read).
        self._avoid = _core.AvoidConfig(
            robot_radius=cfg.robot_radius,
            margin=cfg.avoid_margin,
            horizon=cfg.avoid_horizon,
            max_speed=cfg.evade_speed,
            max_accel=cfg.max_accel,
            evade_static_horizon=cfg.avoid_evade_static_horizon,
            braking=cfg.avoid_braking,
            flow_weight=cfg.avoid_flow_weight,
            commit_weight=cfg.avoid_commit_weight,
            stop_at_walls=cfg.avoid_stop_at_walls,
        )
        self._last_stamp: float | None = None

    # --- the map ---------------------------------------------------------------------------

    def set_map(self, grid: Any, extra_points: Sequence[tuple[float, float]] = ()) -> None:
        """Builds the navigation map from an occupancy grid (a ``_core.OccupancyGrid``, or
        anything with ``classify()``, ``origin`` and ``resolution``), padded with unknown space
        by ``map_padding`` and so as to hold ``extra_points`` and the goal. A goal too far off
        the mapped area (a map of more than 4 x 10^7 cells) is an error."""
        cfg = self.config
        points = [*extra_points, *([self.target_goal] if self.target_goal else [])]
        include = [(float(p[0]), float(p[1])) for p in points]
        try:
            config = _core.NavConfig(
                robot_radius=cfg.robot_radius,
                inflation_radius=cfg.inflation_radius,
                unknown=cfg.unknown_cost,
                small_obstacle_size=cfg.small_obstacle_size,
                small_obstacle_berth=cfg.small_obstacle_berth,
            )
            self._map = _core.NavMap.from_grid(grid, cfg.map_padding, include, config=config)
        except DynslamError as e:
            # The core names the field; the points (the goal among them) say which request.
            raise DynslamError(f"navigation map holding {include}: {e}") from None
        self._frontier_cells = None

    @property
    def nav_map(self) -> Any:
        """The current :class:`dynslam._core.NavMap`, or None before the first map."""
        return self._map

    # --- one cycle -------------------------------------------------------------------------

    def step(
        self,
        pose: np.ndarray | Sequence[float],
        velocity: np.ndarray | Sequence[float],
        objects: Sequence[DynamicObject],
        tracks: Mapping[int, Mapping[str, Any]],
        now: float,
        executing: tuple[float, float] | None = None,
    ) -> NavStep:
        """One decision: ``pose`` (x, y, theta) and ``velocity`` (vx, vy) of the robot now, the
        objects detected in this cycle and the tracker's live tracks (by id). ``executing`` is
        the step aside (world-frame velocity) the robot is executing, which the velocity check
        commits to (``avoid_commit_weight``), or None: only the driver knows what got through
        to the robot."""
        cfg = self.config
        here = (float(pose[0]), float(pose[1]))
        current = (float(velocity[0]), float(velocity[1]))
        if self._map is None or self.finished:
            return NavStep((0.0, 0.0), self._path, None, False, False)
        obstacles = self._obstacles(objects, tracks, here)
        self._record_flow(obstacles, now)
        # Plans keep a berth from fast movers' predicted lanes that grows with their speed.
        self._map.set_dynamic_objects(
            [
                (o.x, o.y, o.radius + o.half_length + cfg.plan_speed_berth * math.hypot(o.vx, o.vy), o.vx, o.vy)
                for o in obstacles
            ],
            cfg.prediction_horizon,
            cfg.prediction_step,
        )
        replan = self._choose_goal(here, now)
        if self.goal is None:
            return self._finish_step(here, current, (0.0, 0.0), obstacles, replan, False, executing)

        stopped = False
        centers = np.array([[o.x, o.y] for o in obstacles], dtype=np.float64).reshape(-1, 2)
        if self._path is not None and len(centers):
            hit = _core.first_conflict(self._path, self._index, centers, cfg.stop_clearance)
            if hit is not None:
                stopped = True
                if not self._held:
                    self.stops += 1
                    self.stop_points.append(here)
                replan = replan or "object"
        if replan is None:
            if self._path is None:
                # Waiting for a way to open: try again twice a second, not every cycle.
                if not self._planned_once:
                    replan = "start"
                elif now - self._last_plan >= 0.5:
                    replan = "blocked"
            elif now - self._last_plan >= cfg.replan_period:
                replan = "map"
            elif self._path_blocked():
                replan = "blocked"
        if replan is not None:
            self._plan(here, now)
            self.replans[replan] += 1
            if stopped and self._path is not None:
                # Stay stopped while the new path still passes the object within the clearance.
                stopped = _core.first_conflict(self._path, 0, centers, cfg.stop_clearance) is not None
        self._held = stopped
        if stopped or self._path is None:
            wanted = (0.0, 0.0)
        else:
            wanted = self._follow(here)
        return self._finish_step(here, current, wanted, obstacles, replan, stopped, executing)

    # --- pieces ----------------------------------------------------------------------------

    def _obstacles(
        self, objects: Sequence[DynamicObject], tracks: Mapping[int, Mapping[str, Any]], here: tuple[float, float]
    ) -> list[_Obstacle]:
        """Objects seen now (moving at their track's velocity once the track is confirmed) and
        confirmed tracks not seen now (coasting at their prediction until the tracker drops
        them). The velocity is used from confirmation on, before it has settled enough to be
        reported: a cart at 2 m/s cannot be taken for standing still for 0.4 s."""
        cfg = self.config
        out = []
        seen = set()
        for o in objects:
            xmin, ymin, xmax, ymax = o.bbox
            visible = min(max(0.5 * math.hypot(xmax - xmin, ymax - ymin), cfg.min_object_radius), cfg.max_object_radius)
            radius = visible
            cx, cy = o.center
            track = tracks.get(o.track) if o.track is not None else None
            half_length = 0.0
            if o.track is not None and track is not None and track.get("confirmed"):
                vx, vy = track["velocity"]
                speed = math.hypot(vx, vy)
                if speed > 0.3:
                    # Extents along and across the way it moves, the largest the track has
                    # shown: a cart seen end-on shows only its front. The footprint is a
                    # capsule of that length, put behind the face seen, where the body is.
                    ux, uy = vx / speed, vy / speed
                    pts = np.asarray(o.points, dtype=np.float64).reshape(-1, 2)
                    along = pts @ np.array([ux, uy])
                    across = pts @ np.array([-uy, ux])
                    seen_along = 0.5 * float(np.ptp(along)) if len(pts) else 0.0
                    seen_across = 0.5 * float(np.ptp(across)) if len(pts) else 0.0
                    prev_along, prev_across = self._extent.get(o.track, (0.0, 0.0))
                    ext_along, ext_across = max(seen_along, prev_along), max(seen_across, prev_across)
                    self._extent[o.track] = (ext_along, ext_across)
                    radius = min(max(ext_across, cfg.min_object_radius), cfg.max_object_radius)
                    half_length = min(max(ext_along - radius, 0.0), cfg.max_object_radius)
                    back = ext_along - seen_along
                    cx -= back * ux
                    cy -= back * uy
            else:
                # Just seen (from behind a shelf, say) and nothing known of its motion yet:
                # take it as walking at the robot until the tracker knows better.
                dx, dy = here[0] - o.center[0], here[1] - o.center[1]
                d = math.hypot(dx, dy)
                vx, vy = (cfg.unknown_speed * dx / d, cfg.unknown_speed * dy / d) if d > 1e-6 else (0.0, 0.0)
            if o.track is not None:
                seen.add(o.track)
            confirmed = track is not None and bool(track.get("confirmed"))
            out.append(_Obstacle(cx, cy, radius, vx, vy, half_length, tracked=confirmed))
        for tid, t in tracks.items():
            if tid in seen or not t.get("confirmed"):
                continue
            vx, vy = t["velocity"]
            along, across = self._extent.get(tid, (0.0, 0.0))
            radius = min(max(across, cfg.min_object_radius + 0.1), cfg.max_object_radius)
            half_length = min(max(along - radius, 0.0), cfg.max_object_radius)
            out.append(_Obstacle(t["position"][0], t["position"][1], radius, vx, vy, half_length, tracked=True))
        live = set(tracks)
        self._extent = {k: v for k, v in self._extent.items() if k in live}
        return out

    def _record_flow(self, obstacles: list[_Obstacle], now: float) -> None:
        """Adds the time since the last cycle to the flow map under every tracked object that
        moves, at its heading."""
        dt = 0.0 if self._last_stamp is None else min(max(now - self._last_stamp, 0.0), 1.0)
        self._last_stamp = now
        moving = [o for o in obstacles if o.tracked and math.hypot(o.vx, o.vy) > 0.3]
        if dt <= 0 or not moving:
            return
        positions = np.array([[o.x, o.y] for o in moving], dtype=np.float64)
        velocities = np.array([[o.vx, o.vy] for o in moving], dtype=np.float64)
        self.flow.record(positions, velocities, dt)

    def _choose_goal(self, here: tuple[float, float], now: float) -> str | None:
        cfg = self.config
        if self.mode == "goal":
            assert self.target_goal is not None
            wanted = self.target_goal
            if not self._map.is_free(*wanted):
                alt = self._map.free_goal_near(wanted[0], wanted[1], cfg.blocked_goal_radius, list(here))
                wanted = alt if alt is not None else wanted
            if self.goal is None or math.dist(wanted, self.goal) > 1e-6:
                changed = self.goal is not None
                self.goal = (float(wanted[0]), float(wanted[1]))
                self.goal_history.append(self.goal)
                return "goal" if changed else None
            return None
        # Exploration: a new frontier goal when there is none (checked every goal_check_period),
        # when the robot reached it, or when it is no longer next to unknown space.
        due = now - self._last_goal_check >= cfg.goal_check_period
        reached = self.goal is not None and math.dist(here, self.goal) <= max(cfg.goal_tolerance, 0.5)
        if self.goal is None:
            if not due:
                return None
        elif not reached and not (due and not self._still_frontier(self.goal)):
            return None
        self._last_goal_check = now
        start = here
        if not self._map.is_free(*here):
            # Inside an object's footprint or an inflated wall: search from where the robot
            # will step to, or the search finds nothing and exploration would seem over.
            near = self._map.free_goal_near(here[0], here[1], 1.0)
            if near is None:
                return None
            start = near
        self._excluded = [e for e in self._excluded if e[2] > now]
        exclude = [(x, y, cfg.excluded_goal_radius) for x, y, _ in self._excluded]
        search = dict(
            min_size=cfg.frontier_min_size, travel_weight=cfg.frontier_travel_weight, sensor_range=cfg.sensor_range
        )
        found = self._map.next_frontier_goal(list(start), exclude=exclude, **search)
        if found is None and self._map.next_frontier_goal(list(start), static_only=True, **search) is not None:
            # Frontiers are left, but none can be reached now: people or vehicles (their
            # footprints and predicted motion) stand in the way, or only goals the planner failed
            # on are left. Wait for the way to clear; exploration is over only when the static
            # map has no reachable frontier (a walker in the only door shuts it for seconds).
            self._no_frontier = 0
            self.goal = None
            self._path = None
            return None
        if found is None:
            self._no_frontier += 1
            if self._no_frontier >= cfg.finish_checks:
                self.finished = True
                self.goal = None
                self._path = None
            elif reached:
                self.goal = None
                self._path = None
            return None
        self._no_frontier = 0
        target = (float(found["target"][0]), float(found["target"][1]))
        self.goal = target
        self.goal_history.append(target)
        return "goal"

    def _still_frontier(self, goal: tuple[float, float]) -> bool:
        if self._frontier_cells is None:
            groups = self._map.frontiers()
            cells = [g["cells"] for g in groups if g["size"] >= self.config.frontier_min_size]
            self._frontier_cells = np.concatenate(cells) if cells else np.zeros((0, 2))
        if len(self._frontier_cells) == 0:
            return False
        d = np.hypot(self._frontier_cells[:, 0] - goal[0], self._frontier_cells[:, 1] - goal[1])
        return bool(d.min() <= 1.0)

    def _plan(self, here: tuple[float, float], now: float) -> None:
        assert self.goal is not None
        self._last_plan = now
        self._planned_once = True
        start = here
        if not self._map.is_free(*here):
            # Inside an inflated obstacle or an object's predicted swath: leave by the nearest
            # free cell, which is what the robot would do.
            near = self._map.free_goal_near(here[0], here[1], 1.0)
            if near is not None:
                start = near
        plan = self._map.plan(list(start), list(self.goal))
        if plan is None:
            self._path = None
            if self.mode == "explore":
                # A frontier goal that became unreachable (the map grew around it, or someone
                # stands in the only way): choose another now, and leave this one out a while.
                self._excluded.append((self.goal[0], self.goal[1], now + self.config.excluded_goal_time))
                self.goal = None
                self._last_goal_check = -math.inf
            return
        path = self._map.smooth(plan["path"], 0.05, 0.1)
        if start != here:
            path = np.vstack([np.array([here]), path])
        self._path = path
        self._index = 0

    def _path_blocked(self) -> bool:
        """Whether the path's next 3 m cross a lethal cell (a wall seen anew, an object)."""
        assert self._path is not None
        ahead = self._path[self._index + 1 : self._index + 30]
        return self._map.first_blocked(ahead) is not None

    def _follow(self, here: tuple[float, float]) -> tuple[float, float]:
        cfg = self.config
        assert self._path is not None and self.goal is not None
        path = self._path
        window = path[self._index : self._index + 40]
        d = np.hypot(window[:, 0] - here[0], window[:, 1] - here[1])
        self._index += int(np.argmin(d))
        rest = path[self._index :]
        dist = np.hypot(rest[:, 0] - here[0], rest[:, 1] - here[1])
        beyond = np.flatnonzero(dist >= cfg.lookahead)
        target = rest[beyond[0]] if len(beyond) else rest[-1]
        to_goal = math.dist(here, self.goal)
        if to_goal <= cfg.goal_tolerance * 0.5:
            return (0.0, 0.0)
        dx, dy = float(target[0] - here[0]), float(target[1] - here[1])
        norm = math.hypot(dx, dy)
        if norm < 1e-9:
            return (0.0, 0.0)
        # Slow down to stop at the goal within the acceleration limit.
        speed = min(cfg.max_speed, math.sqrt(2.0 * cfg.max_accel * to_goal))
        return (dx / norm * speed, dy / norm * speed)

    def _finish_step(
        self,
        here: tuple[float, float],
        current: tuple[float, float],
        wanted: tuple[float, float],
        obstacles: list[_Obstacle],
        replan: str | None,
        stopped: bool,
        executing: tuple[float, float] | None,
    ) -> NavStep:
        cfg = self.config
        # Faster movers get a wider berth: their predictions err by more, and a cart at 2 m/s
        # closes 0.5 m in a quarter of a second.
        movers = np.array(
            [
                [o.x, o.y, o.vx, o.vy, o.radius + cfg.speed_berth * math.hypot(o.vx, o.vy), o.half_length]
                for o in obstacles
            ],
            dtype=np.float64,
        ).reshape(-1, 6)
        # The flow map is read only where its weight is above 0 (the core skips it otherwise).
        vx, vy, _clearance, evasive = _core.choose_velocity(
            self._map, here, current, wanted, movers, executing, self.flow, self._avoid
        )
        return NavStep((vx, vy), self._path, replan, stopped, evasive)
