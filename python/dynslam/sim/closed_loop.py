"""The closed loop in the simulator: scan -> poses -> detection and tracking -> navigation map ->
plan or re-plan -> velocity command, for a holonomic robot, with the metrics of each run.

:func:`run` drives one run, exploring (active SLAM: frontier goals until none is reachable) or
driving to a goal. Every cycle it fills a :class:`~dynslam.records.CycleRecord` for an optional
visualiser and, at the end, returns a :class:`RunResult` whose :class:`RunMetrics` are measured
against the simulator's ground truth: collisions with people, goal reached, time, path length
against the shortest path in the static map, stops and re-plans, and the share of the reachable
free space mapped.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable, Literal

import numpy as np

from dynslam.autonomy.config import AutonomyConfig
from dynslam.autonomy.cycle import Cycle
from dynslam.errors import DynslamError
from dynslam.geometry import compose, pose_tuple, rotate
from dynslam.io.config import Config, check_config
from dynslam.io.worlds import load_simulator
from dynslam.records import CycleRecord, GridSnapshot, RunRecord
from dynslam.sim.truth import PERSON_RADIUS, CollisionMonitor, StaticTruth, start_pose
from dynslam.sim.world import to_scan

__all__ = ["ClosedLoopConfig", "RunMetrics", "RunResult", "run"]


@dataclass
class ClosedLoopConfig(Config):
    """One closed-loop run in the simulator: the robot's autonomy and the scenario it runs in."""

    WHAT = "closed-loop config"

    #: Mode, goal (world frame), grid, detector, SLAM and navigation parameters.
    autonomy: AutonomyConfig = field(default_factory=AutonomyConfig)
    #: Built-in scenario name or world file; its sensor pose is the robot's start.
    scenario: str = "demo-hall"
    #: Seed of the scenario's movers and noise.
    seed: int = 0
    #: Simulated seconds after which the run gives up.
    max_time: float = 240.0
    #: Poses from the embedded SLAM (True) or the simulator's exact ones (False).
    use_slam: bool = True
    #: How the simulated people and carts treat the robot: "yielding" (they see it after a
    #: reaction time, slow down and stand short of it where it is in their way, as people and
    #: drivers in a working hall do; after 6 s of waiting they walk on regardless) or
    #: "oblivious" (they walk their schedule through it: the worst case).
    people: Literal["yielding", "oblivious"] = "yielding"
    #: Relative standard deviation of the wheel odometry SLAM gets (per unit distance).
    odometry_noise: float = 0.02

    def validate(self, source: str | None = None) -> None:
        """Raise :class:`DynslamError` naming the first bad setting (the goal's place in the
        scenario's world is checked by :func:`run`, which loads it)."""
        where = source or self.WHAT
        check_config(self.to_dict(), ClosedLoopConfig, where)
        self.autonomy.validate(where, "autonomy.")
        if self.people not in ("yielding", "oblivious"):
            raise DynslamError(f"{where}: people must be 'yielding' or 'oblivious', got {self.people!r}")
        if not (math.isfinite(self.max_time) and self.max_time > 0):
            raise DynslamError(f"{where}: max_time must be a positive number of seconds, got {self.max_time}")


@dataclass
class RunMetrics:
    """What one run achieved, measured against ground truth."""

    scenario: str
    seed: int
    mode: str
    #: How the simulated people treated the robot ("yielding" or "oblivious").
    people: str
    #: Cycles run and simulated seconds.
    cycles: int
    time_s: float
    #: Collision episodes: a person's footprint (a disc of 0.25 m) or a cart's (its box) closer
    #: than 0.1 m to the robot's.
    collisions: int
    #: Those of the collisions that began while the robot stood still (under 0.05 m/s): a
    #: mover walked into it.
    collisions_at_rest: int
    #: Smallest gap (m) between the robot's footprint and any mover's over the run.
    min_mover_gap: float
    #: Smallest gap (m) between the robot's footprint and static structure.
    min_static_gap: float
    #: Goal mode: whether the robot reached the goal, and when (simulated s).
    goal_reached: bool | None
    time_to_goal_s: float | None
    #: Goal mode: whether a path exists in the static map at all.
    path_exists: bool | None
    #: Distance the robot drove (m), and the shortest path in the static map (goal mode).
    path_length: float
    shortest_path_length: float | None
    #: path_length / shortest_path_length (goal mode).
    path_ratio: float | None
    #: Stops by the 0.5 m rule, and re-plans by reason.
    stops: int
    replans: dict[str, int]
    #: Cycles in which the velocity check overrode the path follower.
    evasive_cycles: int
    #: Explore mode: share of the reachable free space known in the final map, and whether
    #: exploration ended because no reachable frontier was left.
    coverage: float | None
    exploration_complete: bool | None
    #: Mean and 95th percentile of the cycle time (ms), everything but visualisation.
    ms_per_cycle: float
    ms_per_cycle_p95: float
    #: Root mean square error of the estimated robot position (m).
    pose_rmse: float

    def to_dict(self) -> dict[str, Any]:
        """The metrics as plain data."""
        return asdict(self)


@dataclass
class RunResult:
    """The metrics of a run, what the summary picture needs, and the config it ran with
    (``config.write(path)`` and :meth:`ClosedLoopConfig.read` run it again)."""

    metrics: RunMetrics
    record: RunRecord
    config: ClosedLoopConfig


class _Odometry:
    """Wheel odometry: the commanded body-frame motion with a seeded relative error."""

    def __init__(self, noise: float, seed: int) -> None:
        self.pose = np.zeros(3)
        self.noise = noise
        self.rng = np.random.default_rng(seed + 7919)

    def advance(self, vx: float, vy: float, omega: float, dt: float) -> None:
        scale = 1.0 + self.noise * self.rng.standard_normal(3)
        step = np.array([vx * dt, vy * dt, omega * dt]) * scale
        self.pose = compose(self.pose, step)


def run(
    config: ClosedLoopConfig,
    on_cycle: Callable[[CycleRecord], None] | None = None,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Runs the closed loop until the goal is reached, exploration is complete or
    ``config.max_time`` has passed. ``on_cycle`` receives every cycle's record (a visualiser),
    ``progress`` the simulated seconds done."""
    config.validate()
    autonomy = config.autonomy
    nav_cfg = autonomy.navigation
    sim = load_simulator(config.scenario, config.seed)
    angles = sim.angles
    dt = sim.interval
    start = np.array(start_pose(sim), dtype=np.float64)
    sim.set_pose([float(v) for v in start])
    sim.set_give_way(nav_cfg.robot_radius if config.people == "yielding" else None)
    truth = StaticTruth(sim, start, nav_cfg.robot_radius)
    goal = autonomy.goal_point()
    if goal is not None:
        x0, y0, x1, y1 = sim.static_bounds() or (0.0, 0.0, 0.0, 0.0)
        if not (x0 <= goal[0] <= x1 and y0 <= goal[1] <= y1):
            raise DynslamError(
                f"{config.WHAT}: autonomy.goal {goal} lies outside the world of scenario {config.scenario} "
                f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g})"
            )

    cycle = Cycle(autonomy, start, slam=config.use_slam)
    navigator, grid = cycle.navigator, cycle.grid
    odometry = _Odometry(config.odometry_noise, config.seed)

    velocity = np.zeros(2)  # commanded world-frame velocity after the acceleration limit
    trajectory: list[np.ndarray] = []
    true_trajectory: list[np.ndarray] = []
    mover_tracks: dict[int, list[tuple[float, float]]] = {}
    object_centers: list[tuple[float, float]] = []
    object_tracks: list[int] = []
    cycle_ms: list[float] = []
    contacts = CollisionMonitor(sim, nav_cfg.robot_radius)
    collisions_at_rest = 0
    min_static_gap = math.inf
    goal_time: float | None = None
    evasive_cycles = 0
    path_length = 0.0
    index = 0
    stamp = 0.0
    executing: tuple[float, float] | None = None  # the step aside last commanded

    while True:
        executed = float(np.hypot(*velocity))  # the speed that brought the robot to this scan
        s = sim.step()
        stamp = s.stamp
        scan = to_scan(sim, s, angles)
        true_pose = np.asarray(s.pose, dtype=np.float64)
        cycle_record = cycle.step(scan, stamp, velocity, executing, odometry=odometry.pose.copy(), pose=true_pose)
        pose = np.asarray(cycle_record.pose, dtype=np.float64)
        decided = np.asarray(cycle_record.command[:2])
        # The simulator executes every command, through the acceleration limit of the platform;
        # the velocity check commits to the step aside it chose.
        executing = (float(decided[0]), float(decided[1])) if cycle_record.evasive else None
        dv = decided - velocity
        limit = nav_cfg.max_accel * dt
        norm = float(np.hypot(*dv))
        if norm > limit:
            dv *= limit / norm
        velocity = velocity + dv
        body = rotate(-pose[2], velocity)
        cycle_ms.append(cycle_record.cycle_ms)

        # Ground-truth bookkeeping (not part of the cycle time).
        trajectory.append(pose.copy())
        true_trajectory.append(true_pose.copy())
        if len(true_trajectory) > 1:
            path_length += float(np.hypot(*(true_trajectory[-1][:2] - true_trajectory[-2][:2])))
        movers_now = []
        for m in s.movers:
            x, y = m["pose"][0], m["pose"][1]
            size = contacts.cart_sizes.get(int(m["id"]))
            r = PERSON_RADIUS if size is None else 0.5 * math.hypot(*size)
            movers_now.append((int(m["id"]), float(x), float(y), r))
            if m["speed"] > 0 or m["id"] not in mover_tracks:
                mover_tracks.setdefault(int(m["id"]), []).append((float(x), float(y)))
        began = contacts.update(s.movers, true_pose)
        if executed < 0.05:
            collisions_at_rest += len(began)
        min_static_gap = min(min_static_gap, truth.clearance_at(true_pose[0], true_pose[1]) - nav_cfg.robot_radius)
        for o in cycle_record.objects:
            object_centers.append(o.center)
            object_tracks.append(-1 if o.track is None else o.track)
        evasive_cycles += cycle_record.evasive
        if goal is not None and goal_time is None and math.hypot(true_pose[0] - goal[0], true_pose[1] - goal[1]) <= nav_cfg.goal_tolerance:
            goal_time = stamp

        if on_cycle is not None:
            on_cycle(
                replace(
                    cycle_record,
                    true_pose=pose_tuple(true_pose),
                    command=(float(velocity[0]), float(velocity[1]), 0.0),
                    movers=movers_now,
                )
            )
        if progress is not None:
            progress(stamp)

        index += 1
        done = (autonomy.mode == "goal" and goal_time is not None) or navigator.finished
        if done or stamp + dt > config.max_time:
            break
        sim.command(body[0], body[1], 0.0, dt)
        odometry.advance(body[0], body[1], 0.0, dt)

    final = GridSnapshot(grid.classify(), grid.origin, grid.resolution)
    shortest = None
    path_exists = None
    if goal is not None:
        shortest = truth.shortest_path_length(start[:2], goal)
        path_exists = shortest is not None
    coverage = truth.coverage(final) if autonomy.mode == "explore" else None
    est = np.array(trajectory)
    tru = np.array(true_trajectory)
    rmse = float(np.sqrt(np.mean(np.sum((est[:, :2] - tru[:, :2]) ** 2, axis=1))))
    metrics = RunMetrics(
        scenario=str(config.scenario),
        seed=config.seed,
        mode=autonomy.mode,
        people=config.people,
        cycles=index,
        time_s=stamp,
        collisions=contacts.collisions,
        collisions_at_rest=collisions_at_rest,
        min_mover_gap=contacts.min_gap,
        min_static_gap=min_static_gap,
        goal_reached=None if goal is None else goal_time is not None,
        time_to_goal_s=goal_time,
        path_exists=path_exists,
        path_length=path_length,
        shortest_path_length=shortest,
        path_ratio=None if not shortest or goal_time is None else path_length / shortest,
        stops=navigator.stops,
        replans=dict(navigator.replans),
        evasive_cycles=evasive_cycles,
        coverage=coverage,
        exploration_complete=navigator.finished if autonomy.mode == "explore" else None,
        ms_per_cycle=float(np.mean(cycle_ms)),
        ms_per_cycle_p95=float(np.percentile(cycle_ms, 95)),
        pose_rmse=rmse,
    )
    record = RunRecord(
        grid=final,
        trajectory=est,
        true_trajectory=tru,
        mover_tracks={k: np.array(v) for k, v in mover_tracks.items()},
        object_centers=np.array(object_centers, dtype=np.float64).reshape(-1, 2),
        object_tracks=np.array(object_tracks, dtype=np.int64),
        goals=list(navigator.goal_history),
        stops=list(navigator.stop_points),
        metrics=metrics.to_dict(),
        title=f"{config.scenario} seed {config.seed}: {autonomy.mode}",
    )
    return RunResult(metrics=metrics, record=record, config=config)
