"""Tests of navigation's rules (dynslam.navigation), the autonomy cycle (dynslam.autonomy) and the
closed loop (dynslam.sim.closed_loop)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dynslam import _core
from dynslam.autonomy.config import AutonomyConfig
from dynslam.cli import main
from dynslam.errors import DynslamError
from dynslam.geometry import compose
from dynslam.navigation import NavigationConfig, Navigator
from dynslam.perception.detection import DynamicObject
from dynslam.sim import load_simulator
from dynslam.sim.closed_loop import ClosedLoopConfig, run
from dynslam.sim.truth import StaticTruth

E2E_ROOM = Path(__file__).parent / "data" / "e2e-room.toml"


class _Grid:
    """A known map: free everywhere in a 10 m x 6 m room, walls around it."""

    def __init__(self) -> None:
        self.resolution = 0.05
        self.origin = (-5.0, -3.0)
        cells = np.zeros((120, 200), dtype=np.int8)
        cells[0, :] = cells[-1, :] = 100
        cells[:, 0] = cells[:, -1] = 100
        self._cells = cells

    def classify(self) -> np.ndarray:
        return self._cells


def _object(x: float, y: float, track: int | None = None) -> DynamicObject:
    return DynamicObject(
        points=np.array([[x, y]]),
        bbox=(x - 0.15, y - 0.15, x + 0.15, y + 0.15),
        center=(x, y),
        stamp=0.0,
        scan_index=0,
        track=track,
        confirmed=track is not None,
        velocity=None,
    )


def _navigator(goal: tuple[float, float]) -> Navigator:
    nav = Navigator(NavigationConfig(), mode="goal", goal=goal)
    nav.set_map(_Grid())
    return nav


def _min_distance(path: np.ndarray, point: tuple[float, float]) -> float:
    return float(np.min(np.hypot(path[:, 0] - point[0], path[:, 1] - point[1])))


class _Room:
    """A 4 m x 4 m room whose east wall has a 1.6 m door (y 1.2-2.8 m) onto unknown space, as
    the navigator's grid; ``shut`` walls the door up."""

    def __init__(self, shut: bool = False) -> None:
        self.resolution = 0.05
        self.origin = (0.0, 0.0)
        cells = np.full((80, 160), -1, dtype=np.int8)
        cells[:, :81] = 0
        cells[0, :81] = cells[-1, :81] = 100
        cells[:, 0] = 100
        cells[:, 80] = 100
        if not shut:
            cells[24:56, 80] = 0
        self._cells = cells

    def classify(self) -> np.ndarray:
        return self._cells


def _explore_in_the_room(shut: bool, walker_until: float, seconds: float) -> tuple[Navigator, list[float]]:
    """Steps an exploring navigator at (1, 2) in :class:`_Room` every 0.1 s, a walker standing in
    the door (a confirmed track) until ``walker_until``; returns it and the stamps at which it
    had a goal."""
    nav = Navigator(NavigationConfig(), mode="explore")
    nav.set_map(_Room(shut))
    pose = np.array([1.0, 2.0, 0.0])
    door = (4.0, 2.0)
    with_goal = []
    for k in range(int(round(seconds / 0.1))):
        now = 0.1 * k
        if now < walker_until:
            objects = [_object(*door, track=3)]
            tracks = {3: {"id": 3, "confirmed": True, "velocity_known": True, "position": door, "velocity": (0.0, 0.0)}}
        else:
            objects, tracks = [], {}
        nav.step(pose, (0.0, 0.0), objects, tracks, now)
        if nav.goal is not None:
            with_goal.append(now)
        if nav.finished:
            break
    return nav, with_goal


def test_exploration_waits_while_a_walker_shuts_the_only_door_and_ends_when_a_wall_does() -> None:
    # A walker standing in the door hides the only frontier from the robot for 10 s: the robot
    # waits (no goal), and exploration is not over; once the walker has gone the frontier is a
    # goal again. Before, three checks without a reachable frontier (2 s) ended it.
    nav, with_goal = _explore_in_the_room(shut=False, walker_until=10.0, seconds=12.0)
    assert not nav.finished
    assert with_goal and min(with_goal) >= 10.0, with_goal
    assert nav.goal is not None and nav.goal[0] > 3.5
    # The same room with the door walled up: nothing is left to explore, and it ends within
    # finish_checks goal checks.
    nav, with_goal = _explore_in_the_room(shut=True, walker_until=0.0, seconds=12.0)
    assert nav.finished and not with_goal


def test_an_object_ahead_on_the_path_stops_the_robot_and_a_new_path_keeps_clear() -> None:
    nav = _navigator((4.0, 0.0))
    pose = np.array([-4.0, 0.0, 0.0])
    first = nav.step(pose, (0.0, 0.0), [], {}, 0.0)
    assert first.replan == "start" and first.path is not None and not first.stopped
    assert math.hypot(*first.velocity) > 0.0
    # A person standing (a confirmed track, not moving) 3 m ahead on the straight path.
    person = (-1.0, 0.0)
    assert _min_distance(first.path, person) < 0.5
    tracks = {7: {"id": 7, "confirmed": True, "velocity_known": True, "position": person, "velocity": (0.0, 0.0)}}
    step = nav.step(pose, (0.3, 0.0), [_object(*person, track=7)], tracks, 0.1)
    assert nav.stops == 1
    assert step.replan == "object"
    assert step.path is not None
    # The new path keeps more than the 0.5 m of the rule from the object's centre.
    assert _min_distance(step.path, person) > 0.5
    # And the robot drives on along it, away from the person's side.
    later = nav.step(pose, step.velocity, [_object(*person, track=7)], tracks, 0.2)
    assert not later.stopped and math.hypot(*later.velocity) > 0.0


def test_an_object_near_the_path_while_no_way_around_keeps_the_robot_stopped() -> None:
    nav = _navigator((4.0, 0.0))
    pose = np.array([-4.0, 0.0, 0.0])
    nav.step(pose, (0.0, 0.0), [], {}, 0.0)
    # A wall of people standing across the whole room (confirmed tracks): no path.
    ys = np.arange(-2.7, 2.8, 0.3)
    people = [_object(-1.0, y, track=k) for k, y in enumerate(ys)]
    tracks = {
        k: {"id": k, "confirmed": True, "velocity_known": True, "position": (-1.0, y), "velocity": (0.0, 0.0)}
        for k, y in enumerate(ys)
    }
    step = nav.step(pose, (0.3, 0.0), people, tracks, 0.1)
    assert step.stopped and step.path is None
    assert step.velocity == (0.0, 0.0)
    assert nav.stops == 1
    # Still blocked a cycle later: still stopped, and counted as one stop.
    step = nav.step(pose, (0.0, 0.0), people, tracks, 0.2)
    assert step.velocity == (0.0, 0.0) and nav.stops == 1


def test_an_object_on_the_goal_makes_the_robot_drive_to_a_free_goal_beside_it() -> None:
    goal = (3.0, 1.0)
    nav = _navigator(goal)
    pose = np.array([-4.0, 0.0, 0.0])
    nav.step(pose, (0.0, 0.0), [], {}, 0.0)
    assert nav.goal == goal
    blocker = _object(*goal)
    step = nav.step(pose, (0.0, 0.0), [blocker], {}, 0.1)
    assert nav.goal != goal
    assert nav.goal is not None and math.dist(nav.goal, goal) <= NavigationConfig().blocked_goal_radius
    # The chosen goal is free of the object and its inflation.
    assert nav.nav_map.is_free(*nav.goal)
    assert step.replan == "goal"
    # Once the object has gone the goal asked for is back.
    nav.step(pose, (0.0, 0.0), [], {}, 0.2)
    assert nav.goal == goal


def test_compose_is_the_se2_product() -> None:
    a = np.array([1.0, 2.0, math.pi / 2])
    b = np.array([1.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(compose(a, b), [1.0, 3.0, math.pi], atol=1e-12)


def test_static_truth_measures_clearance_paths_and_coverage() -> None:
    sim = load_simulator(str(E2E_ROOM), 0)
    truth = StaticTruth(sim, np.array([-4.5, -0.5, 0.0]), 0.3)
    assert truth.clearance_at(-4.5, -0.5) > 0.3
    length = truth.shortest_path_length((-4.5, -0.5), (2.5, -0.5))
    assert length is not None and length >= 7.0 - 1e-6
    assert truth.reachable.any()


def test_closed_loop_reaches_a_goal_among_walking_people_without_collision() -> None:
    result = run(ClosedLoopConfig(AutonomyConfig(mode="goal", goal=(2.5, -0.5)), scenario=str(E2E_ROOM), seed=0, max_time=60.0))
    m = result.metrics
    assert m.goal_reached, m
    assert m.collisions == 0
    assert m.min_mover_gap > 0.1
    assert m.path_ratio is not None and 1.0 <= m.path_ratio < 2.0
    assert m.pose_rmse < 0.1
    assert math.isfinite(m.ms_per_cycle)
    # The run's record holds what the summary picture needs.
    assert len(result.record.trajectory) == m.cycles
    assert result.record.grid.cells.ndim == 2


def test_bad_closed_loop_configs_are_errors() -> None:
    with pytest.raises(DynslamError, match="needs a goal"):
        run(ClosedLoopConfig(AutonomyConfig(mode="goal", goal=None)))
    with pytest.raises(DynslamError, match="max_time"):
        run(ClosedLoopConfig(max_time=float("nan")))
    with pytest.raises(DynslamError, match="mode"):
        run(ClosedLoopConfig(AutonomyConfig(mode="dance")))  # type: ignore[arg-type]
    with pytest.raises(DynslamError, match="outside the world"):
        run(ClosedLoopConfig(AutonomyConfig(mode="goal", goal=(1e9, 0.0))))


def test_a_goal_far_off_the_map_is_an_error_not_a_huge_map() -> None:
    nav = Navigator(NavigationConfig(), mode="goal", goal=(1e9, 0.0))
    with pytest.raises(DynslamError, match="too far from the mapped area"):
        nav.set_map(_Grid())


def test_demo_writes_a_recording_with_the_expected_entities_and_a_picture(tmp_path: Path, capsys) -> None:
    from rerun.chunk import RrdReader

    assert main(["demo", "--out", str(tmp_path), "--max-time", "20", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "collisions" in out and "coverage" in out
    rrd = tmp_path / "demo.rrd"
    png = tmp_path / "summary.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    entities = {chunk.entity_path for chunk in RrdReader(str(rrd)).stream().to_chunks()}
    for entity in (
        "/world/map",
        "/world/robot/scan/static",
        "/world/robot/scan/dynamic",
        "/world/robot/body",
        "/world/objects",
        "/world/predictions",
        "/world/path",
        "/world/robot",
        "/world/people_truth",
        "/metrics/cycle_ms",
    ):
        assert entity in entities, (entity, sorted(entities))


def test_navigate_rejects_a_malformed_goal(capsys) -> None:
    assert main(["navigate", "--goal", "nowhere", "--no-rerun", "--quiet"]) == 2
    assert "--goal" in capsys.readouterr().err


def test_simulator_clearance_grid_is_exposed() -> None:
    sim = _core.Simulator.scenario("demo-hall", 0)
    x0, y0, x1, y1 = sim.static_bounds()
    assert (x0, y0, x1, y1) == pytest.approx((-12.0, -8.0, 12.0, 8.0))
    grid = sim.static_clearance((x0, y0), 10, 10, 0.5)
    # Cell (0, 0) is centred 0.25 m from both outer walls.
    assert grid.shape == (10, 10) and float(grid[0, 0]) == pytest.approx(0.25, abs=1e-6)


def test_closed_loop_people_model_is_recorded_and_checked() -> None:
    m = run(ClosedLoopConfig(AutonomyConfig(mode="goal", goal=(2.5, -0.5)), scenario=str(E2E_ROOM), seed=1,
                             max_time=60.0, people="oblivious")).metrics
    assert m.people == "oblivious" and m.goal_reached
    assert 0 <= m.collisions_at_rest <= m.collisions
    with pytest.raises(DynslamError, match="people"):
        run(ClosedLoopConfig(people="polite"))  # type: ignore[arg-type]


def test_perception_acts_on_the_scan_it_sees_even_with_a_lagged_detector_config() -> None:
    from dynslam.perception.perception import Perception
    from dynslam.perception.detection import DetectorConfig
    from dynslam.sim import iter_scans

    simulator = load_simulator("stationary-walker", 0)
    perception = Perception(np.zeros(3), slam=None, detector=DetectorConfig(lag=3.0), resolution=0.05, max_free_range=5.0)
    seen = 0
    for scan, _truth in iter_scans(simulator):
        perceived = perception.step(scan, pose=scan.pose)
        # A robot cannot wait 3 s to learn what stands in its way: objects are of this scan.
        assert all(o.scan_index == scan.index for o in perceived.objects)
        seen += len(perceived.objects)
        if perceived.objects:
            assert perceived.dynamic.any()
    assert seen >= 10


def test_the_step_aside_the_robot_executes_is_an_argument_the_navigator_keeps_no_memory_of() -> None:
    """A walker head-on, dead ahead: either side will do. With the commit weight the velocity
    check keeps to the side the robot executes, as its driver says; without it, it does not."""
    pose = np.array([-4.0, 0.0, 0.0])
    walker = (-2.5, 0.0)
    tracks = {7: {"id": 7, "confirmed": True, "velocity_known": True, "position": walker, "velocity": (-1.2, 0.0)}}

    def step_aside(commit_weight: float, executing: tuple[float, float] | None) -> tuple[float, float]:
        nav = Navigator(NavigationConfig(avoid_commit_weight=commit_weight), mode="goal", goal=(4.0, 0.0))
        nav.set_map(_Grid())
        nav.step(pose, (0.0, 0.0), [], {}, 0.0)
        step = nav.step(pose, (0.3, 0.0), [_object(*walker, track=7)], tracks, 0.1, executing=executing)
        assert step.evasive
        return step.velocity

    left = step_aside(1.0, None)
    assert left[1] > 0.5  # nothing executed: the check's own choice
    assert step_aside(1.0, (0.0, 0.8))[1] > 0.5
    assert step_aside(1.0, (0.0, -0.8))[1] < -0.5  # committed to the right the robot is taking
    assert step_aside(0.0, (0.0, -0.8)) == left  # no commitment asked for


def test_the_cycle_records_each_step_and_estimates_the_velocity_from_its_poses() -> None:
    from dynslam.autonomy import Cycle
    from dynslam.perception.detection import DetectorConfig
    from dynslam.sim import iter_scans

    config = AutonomyConfig()
    cfg = config.navigation
    cycle = Cycle(config, np.zeros(3), slam=False)
    measured = Cycle(config, np.zeros(3), slam=False)
    history: list[tuple[float, np.ndarray]] = []
    last_map = -math.inf
    for k, (scan, _truth) in enumerate(iter_scans(load_simulator("static-scene", 0))):
        if k == 40:
            break
        record = cycle.step(scan, scan.stamp, None, None, pose=scan.pose)
        assert record.index == k and record.stamp == scan.stamp
        assert record.pose == tuple(float(v) for v in scan.pose)
        assert record.true_pose is None and record.movers == []
        assert len(record.dynamic) == len(record.points) == int(scan.valid.sum())
        # Without a measured velocity: from the poses of the last 8 scans.
        history = (history + [(scan.stamp, np.asarray(scan.pose))])[-8:]
        (t0, p0), (t1, p1) = history[0], history[-1]
        expected = (p1[:2] - p0[:2]) / (t1 - t0) if t1 - t0 > 1e-3 else np.zeros(2)
        assert record.velocity == pytest.approx(tuple(expected))
        # The navigation map (and with it the grid's snapshot) every map_period.
        rebuilt = scan.stamp - last_map >= cfg.map_period
        assert (record.grid is not None) == rebuilt
        last_map = scan.stamp if rebuilt else last_map
        decision = cycle.decision
        assert decision is not None and record.command == (*decision.velocity, 0.0)
        assert record.path is decision.path and record.evasive == decision.evasive
        # A velocity the driver measured is the one planned from.
        assert measured.step(scan, scan.stamp, (0.25, -0.5), None, pose=scan.pose).velocity == (0.25, -0.5)
    assert k == 40 and np.hypot(*record.velocity) > 0.1  # the sensor drives through the hall


def test_the_cycle_rebuilds_the_navigation_map_every_map_period_and_perception_never_sees_the_navigator() -> None:
    from dynslam.autonomy import Cycle
    from dynslam.sim import iter_scans

    cycle = Cycle(AutonomyConfig(navigation=NavigationConfig(map_period=1.0)), np.zeros(3), slam=False)
    assert not hasattr(cycle.perception, "navigator")
    given: list[tuple[float, object]] = []
    set_map = cycle.navigator.set_map

    def spy(grid: object, extra_points=()) -> None:  # noqa: ANN001 - the navigator's signature
        given.append((stamp, grid))
        set_map(grid, extra_points)

    cycle.navigator.set_map = spy  # type: ignore[method-assign]
    stamps, snapshots = [], []
    for k, (scan, _truth) in enumerate(iter_scans(load_simulator("static-scene", 0))):
        if k == 45:
            break
        stamp = 0.25 * k  # the cycle's clock, not the scan's stamp: the driver's ``now``
        record = cycle.step(scan, stamp, None, None, pose=scan.pose)
        stamps.append(stamp)
        if record.grid is not None:
            snapshots.append(stamp)
    # The first cycle, then every 1.0 s of the cycle's clock (every fourth at 0.25 s a cycle).
    assert [t for t, _ in given] == snapshots == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0]
    assert all(grid is cycle.grid for _, grid in given)


def test_one_collision_monitor_measures_people_as_discs_and_carts_as_boxes() -> None:
    from dynslam.sim.truth import CollisionMonitor

    monitor = CollisionMonitor(load_simulator("busy-hall", 0), robot_radius=0.3)
    assert monitor.cart_sizes == {6: (1.4, 0.8)}
    # A cart 1.4 m x 0.8 m heading along +x at the origin, a person at (0, 3).
    cart = {"id": 6, "pose": (0.0, 0.0, 0.0)}
    person = {"id": 0, "pose": (0.0, 3.0, 0.0)}
    # Beside the cart's long side, 0.05 m off its box: a collision begins, once.
    assert monitor.update([cart, person], (0.0, -0.75)) == [(6, pytest.approx(0.05))]
    assert monitor.update([cart, person], (0.2, -0.75)) == []
    assert monitor.collisions == 1 and monitor.min_gap == pytest.approx(0.05)
    # 0.15 m off the long side: clear, where a disc of 0.7 m round the cart would overlap.
    assert monitor.update([cart, person], (0.0, -0.85)) == []
    # The person's disc of 0.25 m: 0.05 m off it begins another episode.
    assert monitor.update([cart, person], (0.0, 2.4)) == [(0, pytest.approx(0.05))]
    # Parted and back: the cart again.
    assert monitor.update([cart, person], (0.0, -0.75)) == [(6, pytest.approx(0.05))]
    assert monitor.collisions == 3
