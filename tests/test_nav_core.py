"""The navigation binding: NavMap (costs, unknown policy, dynamic objects, planning, free goals,
smoothing, frontiers), first_conflict and the A* bench helpers."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from dynslam import _core
import dynslam

RES = 0.1


def grid(rows: list[str]) -> np.ndarray:
    """int8 ROS values from text rows, top row first: '#' occupied, '?' unknown, else free."""
    lut = {"#": 100, "?": -1}
    values = np.array([[lut.get(c, 0) for c in row] for row in rows], dtype=np.int8)
    return np.ascontiguousarray(values[::-1])  # row 0 at the bottom


def navmap(rows: list[str], **kw: Any) -> _core.NavMap:
    kw.setdefault("robot_radius", 0.0)
    kw.setdefault("inflation_radius", 0.0)
    return _core.NavMap.from_classes(grid(rows), RES, (0.0, 0.0), config=_core.NavConfig(**kw))


def centre(ix: int, iy: int) -> list[float]:
    return [(ix + 0.5) * RES, (iy + 0.5) * RES]


WALL = [
    "..........",
    "....#.....",
    "....#.....",
    "....#.....",
    "....#.....",
    "....#.....",
]


def test_plan_goes_around_a_wall() -> None:
    m = navmap(WALL)
    plan = m.plan(centre(1, 2), centre(8, 2))
    assert plan is not None
    path, cells = plan["path"], plan["cells"]
    assert path.shape == (len(cells), 2) and path.dtype == np.float64
    assert tuple(cells[0]) == (1, 2) and tuple(cells[-1]) == (8, 2)
    lethal = m.lethal()
    assert not any(lethal[iy, ix] for ix, iy in cells)
    assert max(iy for _, iy in cells) == 5, "over the top of the wall"
    assert plan["cost"] > 0.7 and plan["expanded"] > 0
    # Steps are 8-connected and never cut the wall's corner.
    steps = np.abs(np.diff(cells, axis=0))
    assert steps.max() == 1
    # Smoothing keeps the ends, shortens the path and never crosses the wall.
    smooth = m.smooth(path, tolerance=0.0)
    assert len(smooth) < len(path)
    np.testing.assert_allclose(smooth[[0, -1]], path[[0, -1]])
    fine = m.smooth(path, spacing=0.05)
    assert all(m.is_free(x, y) for x, y in fine)


def test_costs_inflate_obstacles() -> None:
    m = navmap(WALL, robot_radius=0.1, inflation_radius=0.35)
    costs = m.costs()
    assert costs.dtype == np.float32 and costs.shape == (6, 10)
    assert np.isinf(costs[2, 4]) and np.isinf(costs[2, 3]), "the wall and 0.1 m beside it"
    assert 0 < costs[2, 2] < 1 and costs[2, 2] > costs[2, 1] and costs[2, 0] == 0
    assert (m.lethal() == np.isinf(costs)).all()
    assert m.distances()[2, 2] == pytest.approx(0.2)
    assert m.config()["robot_radius"] == 0.1


def test_small_obstacles_such_as_a_standing_persons_legs_get_an_extra_berth() -> None:
    # Two legs (0.1 m cells) 0.2 m apart in the middle of a room, and a wall along the bottom.
    cells = np.zeros((20, 20), dtype=np.int8)
    cells[0, :] = 100
    cells[10, 9] = cells[10, 11] = 100
    plain = _core.NavMap.from_classes(cells, 0.1, [0.0, 0.0])
    roomy = _core.NavMap.from_classes(
        cells, 0.1, [0.0, 0.0], config=_core.NavConfig(small_obstacle_size=0.45, small_obstacle_berth=0.2)
    )
    # 0.4 m beside a leg: clear of a 0.3 m robot, but not with the berth; beside the wall, the same.
    assert not plain.lethal()[10, 15] and roomy.lethal()[10, 15]
    assert plain.costs()[4, 1] == roomy.costs()[4, 1]
    assert roomy.config()["small_obstacle_berth"] == 0.2


def test_unknown_policy() -> None:
    rows = ["..???..", "..???..", "..???.."]
    free = navmap(rows, unknown="free")
    lethal = navmap(rows, unknown="lethal")
    cost = navmap(rows, unknown=0.4)
    assert free.costs()[1, 3] == 0 and np.isinf(lethal.costs()[1, 3])
    assert cost.costs()[1, 3] == pytest.approx(0.4)
    assert lethal.plan(centre(0, 1), centre(6, 1)) is None, "unknown wall"
    through = free.plan(centre(0, 1), centre(6, 1))
    assert through is not None and through["cost"] == pytest.approx(0.6)
    assert cost.plan(centre(0, 1), centre(6, 1))["cost"] > 0.6
    assert cost.config()["unknown"] == pytest.approx(0.4)
    assert lethal.config()["unknown"] == "lethal"


def test_navmap_from_an_occupancy_grid() -> None:
    g = _core.OccupancyGrid(0.05, bounds=[-2.0, -2.0, 2.0, 2.0])
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    ranges = np.full(360, 1.5)
    for _ in range(3):
        g.integrate(ranges, angles, [0.0, 0.0, 0.0], 0.1, 10.0)
    m = _core.NavMap(g, config=_core.NavConfig(robot_radius=0.2, inflation_radius=0.4))
    assert m.shape == g.shape and m.origin == g.origin and m.resolution == g.resolution
    assert m.is_free(0.0, 0.0) and not m.is_free(1.5, 0.0) and not m.is_free(1.4, 0.0)
    assert m.plan([0.0, 0.0], [0.5, 0.5]) is not None
    assert m.plan([0.0, 0.0], [1.9, 1.9]) is None, "outside the ring of walls"
    with pytest.raises(dynslam.DynslamError, match="grid"):
        _core.NavMap(object())


CORRIDOR = [
    "##############################",
    "..............................",
    "..............................",
    "..............................",
    "..............................",
    "##############################",
]


def test_dynamic_object_blocks_a_corridor() -> None:
    m = navmap(CORRIDOR, robot_radius=0.1, inflation_radius=0.2)
    s, g = centre(0, 2), centre(29, 2)
    assert m.plan(s, g) is not None
    # A person standing in the middle fills the corridor: no plan.
    stamped = m.set_dynamic_objects([(1.5, 0.3, 0.25, 0.0, 0.0)], horizon=0.0, step=0.1)
    assert stamped > 0
    assert m.plan(s, g) is None
    # A smaller person near the lower wall: the plan goes around, on the upper side.
    m.set_dynamic_objects([(1.5, 0.1, 0.05, 0.0, 0.0)], horizon=0.0, step=0.1)
    plan = m.plan(s, g)
    assert plan is not None
    near = [p for p in plan["path"] if abs(p[0] - 1.5) < 0.05]
    assert all(p[1] > 0.25 for p in near), near
    # A walker: its predicted positions are stamped ahead of it.
    m.set_dynamic_objects([(0.5, 0.3, 0.05, 1.0, 0.0)], horizon=1.0, step=0.25)
    assert not m.is_free(1.5, 0.3) and m.is_free(2.5, 0.3)
    m.clear_dynamic_objects()
    assert m.is_free(1.5, 0.3) and m.plan(s, g) is not None


def test_blocked_goal_gives_a_nearby_free_goal() -> None:
    m = navmap(CORRIDOR, robot_radius=0.1, inflation_radius=0.2)
    goal = (2.05, 0.25)
    assert m.free_goal_near(*goal) == goal
    m.set_dynamic_objects([(goal[0], goal[1], 0.1, 0.0, 0.0)], horizon=0.0, step=0.1)
    assert not m.is_free(*goal)
    assert m.plan(centre(0, 2), list(goal)) is None
    new = m.free_goal_near(*goal, max_radius=1.0)
    assert new is not None and m.is_free(*new)
    assert 0.2 <= np.hypot(new[0] - goal[0], new[1] - goal[1]) < 0.35
    # The person fills the corridor, so the nearest free cell may lie beyond it; asked for one
    # the robot can reach, the answer is on the robot's side.
    reach = m.free_goal_near(*goal, max_radius=1.0, from_xy=[0.05, 0.25])
    assert reach is not None and m.is_free(*reach) and reach[0] < goal[0]
    assert m.plan(centre(0, 2), list(reach)) is not None
    assert m.free_goal_near(*goal, max_radius=0.05) is None


def test_first_conflict_with_the_half_metre_clearance() -> None:
    path = np.column_stack([np.arange(11.0), np.zeros(11)])
    people = np.array([[7.0, 0.45], [4.2, 0.6], [2.0, -0.3]])
    assert _core.first_conflict(path, 3, people, 0.5) == (0, 6, pytest.approx(0.45))
    assert _core.first_conflict(path, 0, people, 0.5)[:2] == (2, 1)
    assert _core.first_conflict(path, 8, people, 0.5) is None
    assert _core.first_conflict(path, 3, people, 0.61)[:2] == (1, 4)
    assert _core.distance_to_path(path, 5, 2.0, 0.0) == (pytest.approx(3.0), 5)


def test_frontiers_and_exploration_goal() -> None:
    rows = [
        "??..................??????????",
        "??..................??????????",
        "....................??????????",
        "....................??????????",
        "....................??????????",
    ]
    m = navmap(rows, unknown=0.5)
    fronts = m.frontiers()
    assert sorted(f["size"] for f in fronts) == [4, 5]
    assert all(f["cells"].shape == (f["size"], 2) for f in fronts)
    goal = m.next_frontier_goal([0.25, 0.05], min_size=3, travel_weight=0.1, sensor_range=1.0)
    assert goal is not None and goal["target"][0] > 1.5
    assert goal["groups"] == 2 and goal["candidates"] == 2
    assert goal["score"] == pytest.approx(goal["gain"] - 0.1 * goal["travel_cost"])
    near = m.next_frontier_goal([0.25, 0.05], min_size=3, travel_weight=10.0, sensor_range=1.0)
    assert near["target"][0] < 0.5
    assert m.next_frontier_goal([0.25, 0.05], min_size=6) is None, "exploration over"


def test_astar_grid_and_bench_grids() -> None:
    blocked = np.zeros((3, 3), dtype=np.uint8)
    blocked[0, 1] = 1  # (ix 1, iy 0)
    cost, cells = _core.testing.astar_grid(blocked, (0, 0), (2, 0))
    # Around the block without cutting its corners: up, across, down (no diagonal is allowed).
    assert cost == pytest.approx(4.0)
    assert cells.dtype == np.int64
    assert cells.tolist() == [[0, 0], [0, 1], [1, 1], [2, 1], [2, 0]]
    cost, _ = _core.testing.astar_grid(np.zeros((3, 3), np.uint8), (0, 0), (2, 2))
    assert cost == pytest.approx(2 * np.sqrt(2))
    for a, b in zip(cells[:-1], cells[1:]):
        if a[0] != b[0] and a[1] != b[1]:
            assert blocked[a[1], b[0]] == 0 and blocked[b[1], a[0]] == 0
    blocked[:, 1] = 1
    assert _core.testing.astar_grid(blocked, (0, 0), (2, 0)) is None
    g = _core.testing.bench_grid("maze", 64, 3)
    assert g.dtype == np.uint8 and g.shape == (64, 64)
    assert (g == _core.testing.bench_grid("maze", 64, 3)).all()
    assert _core.testing.astar_grid(g, (1, 1), (62, 62)) is not None


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda: navmap(WALL, robot_radius=-1.0), "nav.robot_radius"),
        (lambda: navmap(WALL, robot_radius=0.3, inflation_radius=0.1), "nav.inflation_radius"),
        (lambda: navmap(WALL, cost_scale=float("nan")), "nav.cost_scale"),
        (lambda: navmap(WALL, unknown="sometimes"), "nav.unknown"),
        (lambda: navmap(WALL, unknown=2.0), "nav.unknown"),
        (lambda: _core.NavMap.from_classes(grid(WALL), float("nan"), (0.0, 0.0)), "resolution"),
        (lambda: _core.NavMap.from_classes(grid(WALL), 0.1, (0.0, float("inf"))), "origin.y"),
        (lambda: _core.NavMap.from_classes(grid(WALL), 0.1, (0.0,)), "origin"),
        (lambda: _core.NavMap.from_classes(np.full((2, 2), 120, np.int8), 0.1, (0, 0)), "values[0]"),
        (lambda: navmap(WALL).plan([float("nan"), 0.0], [0.5, 0.5]), "start.x"),
        (lambda: navmap(WALL).plan([0.05, 0.05], [0.5, 9.0]), "goal.y"),
        (lambda: navmap(WALL).plan([0.05], [0.5, 0.5]), "start"),
        (lambda: navmap(WALL).is_free(float("inf"), 0.0), "point.x"),
        (lambda: navmap(WALL).free_goal_near(0.5, 0.5, -1.0), "max_radius"),
        (lambda: navmap(WALL).free_goal_near(50.0, 0.5), "goal.x"),
        (lambda: navmap(WALL).set_dynamic_objects([(0.5, 0.5, -0.1, 0.0, 0.0)]), "objects[0].radius"),
        (lambda: navmap(WALL).set_dynamic_objects([(float("nan"), 0.5, 0.1, 0.0, 0.0)]), "objects[0].center.x"),
        (lambda: navmap(WALL).set_dynamic_objects([], horizon=1.0, step=0.0), "step_s"),
        (lambda: navmap(WALL).set_dynamic_objects([], horizon=-1.0), "horizon_s"),
        (lambda: navmap(WALL).smooth(np.array([[0.05, 0.05], [9.0, 0.05]])), "path[1].x"),
        (lambda: navmap(WALL).smooth(np.zeros((3, 3))), "path"),
        (lambda: navmap(WALL).smooth(np.array([[0.05, 0.05], [0.5, 0.05]]), spacing=0.0), "spacing"),
        (lambda: navmap(WALL).next_frontier_goal([0.05, 0.05], min_size=0), "frontier.min_size"),
        (lambda: navmap(WALL).next_frontier_goal([float("nan"), 0.05]), "robot.x"),
        (lambda: _core.first_conflict(np.zeros((3, 2)), 5, np.zeros((1, 2)), 0.5), "from_index"),
        (lambda: _core.first_conflict(np.zeros((3, 2)), 0, np.zeros((1, 2)), -0.5), "clearance"),
        (lambda: _core.first_conflict(np.zeros((3, 2)), 0, np.full((1, 2), np.nan), 0.5), "centers[0].x"),
        (lambda: _core.testing.astar_grid(np.zeros((3, 3), np.uint8), (3, 0), (0, 0)), "start.ix"),
        (lambda: _core.testing.astar_grid(np.zeros((3, 3), np.uint8), (0, 0), (0, 7)), "goal.iy"),
        (lambda: _core.testing.bench_grid("spiral", 64, 0), "spiral"),
        (lambda: _core.testing.bench_grid("open", 8, 0), "size"),
        (lambda: navmap(WALL, small_obstacle_berth=float("nan")), "small_obstacle_berth"),
    ],
)
def test_bad_inputs_raise_naming_the_field(call, field: str) -> None:  # noqa: ANN001
    with pytest.raises(dynslam.DynslamError, match=field.replace("[", r"\[").replace("]", r"\]")):
        call()


def test_flow_map_predicts_along_the_way_others_took_and_names_bad_rows():
    flow = _core.FlowMap(0.2, 1.0)
    # Ten walkers' worth of going along y = 0 to x = 3, then a quarter turn up to x = 4, y = 1.
    xs = np.arange(0.0, 3.0, 0.1)
    a = np.arange(-np.pi / 2, 0.0, 0.1)
    pts = np.vstack([np.c_[xs, np.zeros_like(xs)], np.c_[3.0 + np.cos(a), 1.0 + np.sin(a)], np.c_[np.full(20, 4.0), 1.0 + np.arange(20) * 0.1]])
    vel = np.vstack([np.c_[np.ones_like(xs), np.zeros_like(xs)], np.c_[-np.sin(a), np.cos(a)], np.c_[np.zeros(20), np.ones(20)]])
    for _ in range(10):
        flow.record(pts, vel, 0.1)
    assert len(flow) > 20
    path = flow.predict(1.0, 0.0, 1.0, 0.0, steps=40, step=0.1)
    assert path.shape == (40, 2)
    assert path[-1, 1] > 0.8 and path[-1, 0] < 4.6, path[-1]
    # Where nothing was seen a mover goes straight on.
    straight = flow.predict(1.0, -5.0, 1.0, 0.0, steps=10, step=0.1)
    np.testing.assert_allclose(straight[-1], [2.0, -5.0], atol=1e-9)
    bad = pts[:3].copy()
    bad[2, 0] = np.nan
    with pytest.raises(dynslam.DynslamError, match=r"flow\[2\]\.x"):
        flow.record(bad, vel[:3], 0.1)
    with pytest.raises(dynslam.DynslamError, match="positions"):
        flow.record(pts[:3], vel[:2], 0.1)
    with pytest.raises(dynslam.DynslamError, match="flow.resolution"):
        _core.FlowMap(0.0)


def test_a_map_from_a_core_grid_is_padded_in_the_core_to_hold_the_goal() -> None:
    g = _core.OccupancyGrid(0.25, bounds=(0.0, 0.0, 0.5, 0.5))
    m = _core.NavMap.from_grid(g, 0.5, [(1.0, -1.0)])
    # 2 x 2 cells grown by 2 cells left, 6 below (the goal's 1 m and the padding), 4 right and 2 up.
    assert m.shape == (10, 8) and m.origin == (-0.5, -1.5)
    assert (m.classes() == -1).all()  # nothing integrated: all unknown
    # The same as the classes padded by hand and built from them.
    by_hand = _core.NavMap.from_classes(np.full((10, 8), -1, np.int8), 0.25, (-0.5, -1.5))
    np.testing.assert_array_equal(m.costs(), by_hand.costs())
    with pytest.raises(dynslam.DynslamError, match="too far from the mapped area"):
        _core.NavMap.from_grid(g, 0.5, [(1e9, 0.0)])
    with pytest.raises(dynslam.DynslamError, match="padding"):
        _core.NavMap.from_grid(g, -1.0)
    with pytest.raises(dynslam.DynslamError, match="OccupancyGrid"):
        _core.NavMap.from_grid(object())


def test_first_blocked_is_the_first_point_off_the_map_or_lethal() -> None:
    m = navmap(["....", ".#..", "...."])
    pts = np.array([centre(0, 0), centre(1, 1), centre(3, 2)])
    assert m.first_blocked(pts) == 1
    assert m.first_blocked(pts[[0, 2]]) is None
    assert m.first_blocked(np.array([[9.0, 0.05]])) == 0
    assert m.first_blocked(np.zeros((0, 2))) is None


def test_the_velocity_check_takes_the_map_and_one_config_with_the_core_defaults() -> None:
    d = _core.AvoidConfig()
    # The values the navigation runs with (NavigationConfig's defaults come from here).
    assert (d.max_speed, d.max_accel, d.commit_weight, d.margin, d.horizon) == (1.0, 1.0, 1.0, 0.25, 3.0)
    from dynslam.navigation import NavigationConfig

    n = NavigationConfig()
    assert (n.evade_speed, n.max_accel, n.avoid_commit_weight, n.avoid_margin) == (1.0, 1.0, 1.0, 0.25)
    assert _core.AvoidConfig(margin=0.4).margin == 0.4 and _core.AvoidConfig(margin=0.4).horizon == 3.0
    with pytest.raises(dynslam.DynslamError, match="horizon"):
        _core.AvoidConfig(horizon=float("nan"))
    # A wall above the robot (occupied row at y = 0.85 m, lethal within 0.3 m); a walker coming
    # straight at it: it steps aside, down, away from the wall.
    rows = ["#" * 100] + ["." * 100] * 30
    values = grid(rows)
    m = _core.NavMap.from_classes(values, RES, (-5.0, -2.2), config=_core.NavConfig(robot_radius=0.3))
    walker = np.array([[2.5, 0.0, -1.2, 0.0, 0.25, 0.0]])
    choice = _core.choose_velocity(m, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), walker)
    assert choice[3] and choice[1] < 0.0
    # A dynamic object stamped on the map, where the robot steps to, is not a wall to the check.
    m.set_dynamic_objects([(0.0, -0.8, 0.3, 0.0, 0.0)], 0.0)
    assert _core.choose_velocity(m, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), walker) == choice
    free = _core.choose_velocity(None, (0.0, 0.0), (0.3, 0.0), (0.3, 0.0), np.zeros((0, 6)), config=d)
    assert free == (0.3, 0.0, float("inf"), False)
    with pytest.raises(dynslam.DynslamError, match="movers"):
        _core.choose_velocity(m, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), np.zeros((1, 5)))


def test_path_geometry_is_the_core_s() -> None:
    line = np.array([[float(i), 0.0] for i in range(11)])
    np.testing.assert_array_equal(_core.path_ahead(line, (3.4, 0.3), 0.0), line[4:])
    np.testing.assert_array_equal(_core.path_ahead(line, (9.9, 0.0), 5.0), line[10:])
    np.testing.assert_allclose(
        _core.distances_to_polyline(np.array([[1.0, 0.5], [12.0, 0.0]]), line), [0.5, 2.0]
    )
    np.testing.assert_array_equal(_core.simplify_path(line, 0.01), line[[0, 10]])
    with pytest.raises(dynslam.DynslamError, match="tolerance"):
        _core.simplify_path(line, -1.0)
    with pytest.raises(dynslam.DynslamError, match="line"):
        _core.distances_to_polyline(line, np.zeros((0, 2)))


def test_flood_fill_is_four_connected() -> None:
    open_ = grid(["..#..", "..#..", "###.#", "...#."]) == 0
    reached = _core.flood_fill(open_, (4, 3))
    assert reached.sum() == 5 and reached[1, 3] and not reached[0, 4]
    assert _core.flood_fill(open_, (0, 0)).sum() == 3
    assert not _core.flood_fill(open_, (2, 3)).any()
    with pytest.raises(dynslam.DynslamError, match="seed.ix"):
        _core.flood_fill(open_, (5, 0))


def test_the_simulator_tells_its_start_pose_and_movers() -> None:
    sim = _core.Simulator.scenario("demo-hall", 0)
    movers = sim.movers()
    assert [m["id"] for m in movers] == list(range(len(movers)))
    assert {m["kind"] for m in movers} <= {"person", "cart"}
    assert all(len(m["size"]) == 2 for m in movers)
    x, y, theta = sim.start_pose
    assert all(np.isfinite([x, y, theta]))


def test_nav_config_holds_the_core_defaults_once_and_names_a_bad_field() -> None:
    from dynslam.navigation.config import NavigationConfig

    default = _core.NavConfig()
    # What a map built without a config gets, and what navigation starts from, are the core's.
    assert navmap(WALL, robot_radius=default.robot_radius, inflation_radius=default.inflation_radius).config() == (
        _core.NavMap.from_classes(grid(WALL), RES, (0.0, 0.0)).config()
    )
    nav = NavigationConfig()
    assert (nav.inflation_radius, nav.unknown_cost) == (default.inflation_radius, default.unknown)
    assert _core.NavConfig(unknown="free").unknown == "free" and _core.NavConfig(unknown=0.25).unknown == 0.25
    with pytest.raises(dynslam.DynslamError, match="nav.inflation_radius"):
        _core.NavConfig(robot_radius=0.5, inflation_radius=0.2)
