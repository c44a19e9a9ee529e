"""The simulator end to end: scenarios run, their logs re-read, their truth matches the beams."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dynslam import DynslamError, _core, sim
from dynslam.io.datasets import open_dataset

SCENARIOS = sim.scenario_names()
#: Farthest a hit centroid can lie from a person's centre: legs swing ~0.2 m forward and stand
#: 0.1 m aside, plus their radius and range noise.
PERSON_REACH = 0.35


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, sim.SimRun]:
    out = tmp_path_factory.mktemp("sim")
    return {name: sim.simulate(name, out / name, seed=3, noise="ideal") for name in SCENARIOS}


def load(run: sim.SimRun) -> dict:
    return json.loads(run.truth_path.read_text())


def test_scenario_list_covers_the_paper_cases() -> None:
    assert SCENARIOS[0] == sim.DEFAULT_SCENARIO
    for name in (
        "stationary-walker",
        "moving-sensor",
        "fast-sampling",
        "wall-walker",
        "glass-wall",
        "busy-hall",
        "static-scene",
    ):
        assert name in SCENARIOS


@pytest.mark.parametrize("name", SCENARIOS)
def test_log_rereads_through_the_carmen_reader(runs: dict[str, sim.SimRun], name: str) -> None:
    run = runs[name]
    truth = load(run)
    scans = list(open_dataset(run.log_path))
    assert len(scans) == run.scans == len(truth["scans"])
    # The same seed again gives the same ranges that the log holds.
    again = sim.load_simulator(name, seed=3, noise="ideal")
    for scan, record in zip(scans, truth["scans"]):
        expected = again.next_scan()
        assert expected is not None
        assert scan.index == record["scan"]
        assert scan.stamp == pytest.approx(record["stamp"], abs=1e-9)
        np.testing.assert_allclose(scan.pose, record["pose"], atol=1e-9)
        np.testing.assert_allclose(scan.ranges, expected.ranges, atol=1e-9)
        assert len(scan) == truth["lidar"]["beams"] == len(record["labels"])
        # Beams without a return are exactly the invalid ones.
        labels = np.asarray(record["labels"])
        assert np.array_equal(~scan.valid, labels == -2)


@pytest.mark.parametrize("name", SCENARIOS)
def test_truth_matches_the_beams(runs: dict[str, sim.SimRun], name: str) -> None:
    run = runs[name]
    truth = load(run)
    kinds = {m["id"]: m["kind"] for m in truth["movers"]}
    for scan, record in zip(open_dataset(run.log_path), truth["scans"]):
        labels = np.asarray(record["labels"])
        points = scan.points_global()
        point_labels = labels[scan.valid]
        for mover in record["movers"]:
            mine = points[point_labels == mover["id"]]
            assert len(mine) == mover["hits"]
            assert mover["speed"] == pytest.approx(np.hypot(*mover["velocity"]), rel=1e-9)
            if mover["hits"] == 0:
                assert mover["hit_centroid"] is None
                continue
            centroid = np.asarray(mover["hit_centroid"])
            np.testing.assert_allclose(mine.mean(axis=0), centroid, atol=1e-6)
            # The centroid lies on the mover that was hit.
            distance = np.hypot(*(centroid - np.asarray(mover["pose"][:2])))
            if kinds[mover["id"]] == "person":
                assert distance < PERSON_REACH
            else:
                size = truth["world"]["movers"][mover["id"]]["size"]
                assert distance < 0.5 * np.hypot(*size)


def counted(record: dict) -> list[dict]:
    return [m for m in record["movers"] if m["speed"] > 0.2 and m["hits"] >= 5]


@pytest.mark.parametrize("seed", range(5))
def test_stationary_walker_is_seen_in_the_last_12_of_16_scans(tmp_path: Path, seed: int) -> None:
    truth = load(sim.simulate("stationary-walker", tmp_path, seed=seed))
    hits = [s["movers"][0]["hits"] for s in truth["scans"]]
    assert len(hits) == 16
    assert hits[:4] == [0, 0, 0, 0]
    assert all(h > 0 for h in hits[4:])
    assert all(s["pose"] == truth["scans"][0]["pose"] for s in truth["scans"])


def test_moving_sensor_moves_3_3_m_over_16_scans_at_1_2_s(runs: dict[str, sim.SimRun]) -> None:
    truth = load(runs["moving-sensor"])
    poses = np.asarray([s["pose"] for s in truth["scans"]])
    stamps = np.asarray([s["stamp"] for s in truth["scans"]])
    assert len(poses) == 16
    np.testing.assert_allclose(np.diff(stamps), 1.2)
    assert np.hypot(*(poses[-1, :2] - poses[0, :2])) == pytest.approx(3.3, abs=0.05)
    assert sum(len(counted(s)) for s in truth["scans"]) >= 12


def test_fast_sampling_walkers_move_less_than_their_size_per_scan(
    runs: dict[str, sim.SimRun],
) -> None:
    truth = load(runs["fast-sampling"])
    dt = truth["lidar"]["scan_interval"]
    speeds = [m["speed"] for s in truth["scans"] for m in s["movers"]]
    # A person is ~0.3 m across; moving under 7 cm a scan, consecutive boxes overlap.
    assert max(speeds) * dt < 0.07
    assert min(m["speed"] for s in truth["scans"][5:] for m in s["movers"]) > 0.2


def test_wall_walkers_stay_within_0_15_m_of_the_wall(runs: dict[str, sim.SimRun]) -> None:
    truth = load(runs["wall-walker"])
    along_wall = 0
    for s in truth["scans"]:
        legs, body = s["movers"]
        # Top wall at y = 2 (legs: 0.1 aside + 0.065 radius); right wall at x = 7 (radius 0.22).
        # Both walk the wall's lane between their inner waypoints, both ways, and leave it
        # only for their U-turns at the ends.
        if abs(legs["pose"][0]) <= 3.3:
            assert 2.0 - (legs["pose"][1] + 0.165) <= 0.15
            along_wall += 1
        if -1.2 <= body["pose"][1] <= 0.3:
            assert 7.0 - (body["pose"][0] + 0.22) <= 0.15
            along_wall += 1
    # Most of the rest of the time goes to the U-turns; still 40 % of walker-scans are along the
    # wall, 48 of each walker's 60 scans at most.
    assert along_wall >= 0.4 * 2 * len(truth["scans"])
    # The legs walker is well seen (5 beams or more) nearly all the time; its U-turns take it
    # 4.8 m from the sensor, where a leg spans fewer beams.
    seen = [s["movers"][0]["hits"] >= 5 for s in truth["scans"]]
    assert sum(seen) >= 0.85 * len(seen)


def test_glass_wall_makes_spurious_returns(runs: dict[str, sim.SimRun]) -> None:
    truth = load(runs["glass-wall"])
    spurious = sum(np.count_nonzero(np.asarray(s["labels"]) == -3) for s in truth["scans"])
    assert spurious > 100
    # The walker behind the glass is still seen through it.
    assert sum(1 for s in truth["scans"] if s["movers"][1]["hits"] >= 5) > 30


def test_busy_hall_has_walkers_a_standing_person_and_a_fast_cart(
    runs: dict[str, sim.SimRun],
) -> None:
    truth = load(runs["busy-hall"])
    kinds = [m["kind"] for m in truth["movers"]]
    assert kinds.count("person") >= 5 and "cart" in kinds
    last = truth["scans"][-1]["movers"]
    assert any(m["speed"] == 0.0 for m in last)
    cart = kinds.index("cart")
    assert max(s["movers"][cart]["speed"] for s in truth["scans"]) > 2.0
    assert len({tuple(s["pose"]) for s in truth["scans"]}) == len(truth["scans"])


def test_static_scene_has_no_movers(runs: dict[str, sim.SimRun]) -> None:
    truth = load(runs["static-scene"])
    assert truth["movers"] == []
    assert all(-2 <= label <= -1 for s in truth["scans"] for label in s["labels"])


def test_seed_makes_runs_reproducible(tmp_path: Path) -> None:
    a = sim.simulate("wall-walker", tmp_path / "a", seed=11)
    b = sim.simulate("wall-walker", tmp_path / "b", seed=11)
    c = sim.simulate("wall-walker", tmp_path / "c", seed=12)
    assert a.log_path.read_bytes() == b.log_path.read_bytes()
    assert a.truth_path.read_bytes() == b.truth_path.read_bytes()
    assert a.log_path.read_bytes() != c.log_path.read_bytes()


WORLD = """
name = "corridor"
scans = 4
[lidar]
fov_deg = 180.0
step_deg = 1.0
[[walls]]
points = [[-3.0, 1.0], [3.0, 1.0]]
[[movers]]
kind = "person"
path = [[-2.0, 0.5], [2.0, 0.5]]
speed = 1.0
"""


def test_world_files_in_toml_and_json(tmp_path: Path) -> None:
    toml_path = tmp_path / "corridor.toml"
    toml_path.write_text(WORLD)
    run = sim.simulate(toml_path, tmp_path / "out")
    assert run.scans == 4 and run.beams == 181
    spec = json.loads(run.truth_path.read_text())["world"]
    json_path = tmp_path / "corridor.json"
    json_path.write_text(json.dumps(spec))
    again = sim.simulate(json_path, tmp_path / "out-json")
    assert again.log_path.read_bytes() == run.log_path.read_bytes()


def test_bad_world_files_name_the_file_and_the_place(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(WORLD.replace("speed = 1.0", "speed = 9.0"))
    with pytest.raises(DynslamError, match=r"bad\.toml.*movers\[0\]\.speed"):
        sim.load_simulator(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text(WORLD.replace("scans = 4", "scans = = 4"))
    with pytest.raises(DynslamError, match=r"broken\.toml.*line 3"):
        sim.load_simulator(broken)
    with pytest.raises(DynslamError, match="unknown scenario"):
        sim.load_simulator("no-such-scenario")
    with pytest.raises(DynslamError, match="missing.toml"):
        sim.load_simulator(tmp_path / "missing.toml")


_CORRIDOR = """
name = "corridor"
scans = 400
[sensor]
pose = [1.0, 0.1, 0.0]
[lidar]
noise_std = 0.0
[[walls]]
points = [[-5.0, -1.5], [5.0, -1.5], [5.0, 1.5], [-5.0, 1.5]]
closed = true
[[movers]]
kind = "%s"
path = [[-4.0, 0.0], [4.0, 0.0]]
speed = %g
jitter = 0.0
"""


@pytest.mark.parametrize(("kind", "speed", "reach"), [("person", 1.2, 0.25), ("cart", 1.8, 0.6)])
def test_people_and_carts_give_way_to_a_robot_in_their_way_unless_oblivious(kind: str, speed: float, reach: float) -> None:
    def closest(give_way: bool) -> float:
        s = _core.Simulator.from_toml(_CORRIDOR % (kind, speed), "corridor.toml", 4)
        s.set_pose([1.0, 0.1, 0.0])
        s.set_give_way(0.3 if give_way else None)
        return min(
            float(np.hypot(m["pose"][0] - 1.0, m["pose"][1] - 0.1)) for _ in range(80) for m in s.step().movers
        )

    # It stands short of the robot's footprint with room to spare, or walks through it.
    assert closest(True) > reach + 0.3 + 0.1
    assert closest(False) < 0.2
    with pytest.raises(DynslamError, match="robot_radius"):
        _core.Simulator.scenario("demo-hall", 0).set_give_way(-1.0)


def test_built_ins_are_realistic_and_can_be_made_ideal(tmp_path: Path) -> None:
    # Every built-in uses the realistic lidar unless asked; a world file without the key is ideal.
    for name in SCENARIOS:
        assert sim.load_simulator(name).noise == "realistic"
        assert sim.load_simulator(name, noise="ideal").noise == "ideal"
    world = tmp_path / "corridor.toml"
    world.write_text(WORLD.replace("step_deg = 1.0", 'step_deg = 1.0\nnoise = "realistic"'))
    assert sim.load_simulator(world).noise == "realistic"
    # Overridden back to ideal, the world's scans are those of the same world without the key.
    plain = tmp_path / "plain.toml"
    plain.write_text(WORLD)
    a, b = sim.load_simulator(world, seed=2, noise="ideal"), sim.load_simulator(plain, seed=2)
    for _ in range(4):
        sa, sb = a.next_scan(), b.next_scan()
        assert sa is not None and sb is not None
        np.testing.assert_array_equal(sa.ranges, sb.ranges)
        assert sa.logged_pose == sa.pose
    # Realistic scans differ from ideal ones but keep the movers and every beam valid or absent.
    real = sim.load_simulator("busy-hall", seed=2, noise="realistic")
    ideal = sim.load_simulator("busy-hall", seed=2, noise="ideal")
    s, t = real.next_scan(), ideal.next_scan()
    assert s is not None and t is not None
    assert not np.array_equal(s.ranges, t.ranges)
    assert [m["pose"] for m in s.movers] == [m["pose"] for m in t.movers]
    assert np.all(np.isfinite(s.ranges))
    assert np.all((s.ranges == real.range_max) == (s.labels == -2))
    for bad in ("Realistic", "noisy", ""):
        with pytest.raises(DynslamError, match="noise"):
            sim.load_simulator("busy-hall", noise=bad)
    bad_world = tmp_path / "bad.toml"
    bad_world.write_text(WORLD.replace("step_deg = 1.0", 'step_deg = 1.0\nnoise = "fuzzy"'))
    with pytest.raises(DynslamError, match=r"(?s)bad\.toml.*line 7.*noise = \"fuzzy\".*realistic"):
        sim.load_simulator(bad_world)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def test_realistic_log_poses_drift_like_odometry_and_the_truth_keeps_the_true_pose(
    tmp_path: Path,
) -> None:
    run = sim.simulate("busy-hall", tmp_path, seed=5, noise="realistic")
    assert run.noise == "realistic"
    truth = load(run)
    assert truth["lidar"]["noise"] == truth["world"]["lidar"]["noise"] == "realistic"
    scans = list(open_dataset(run.log_path))
    logged = np.asarray([s.pose for s in scans])
    true = np.asarray([r["pose"] for r in truth["scans"]])
    recorded = np.asarray([r["logged_pose"] for r in truth["scans"]])
    np.testing.assert_allclose(logged, recorded, atol=1e-9)
    # The truth file's poses are the simulator's true ones, those of the ideal run of the seed.
    ideal = load(sim.simulate("busy-hall", tmp_path / "ideal", seed=5, noise="ideal"))
    np.testing.assert_allclose(true, np.asarray([r["pose"] for r in ideal["scans"]]), atol=1e-12)
    # The first scan's logged pose is the truth; then they part, by more the further it drove.
    np.testing.assert_allclose(logged[0], true[0], atol=1e-9)
    error = np.hypot(*(logged[:, :2] - true[:, :2]).T)
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(true[:, :2], axis=0).T))])
    assert error[-1] > 0.01 and np.max(np.abs(_wrap(logged[:, 2] - true[:, 2]))) > 1e-4
    assert error[-1] < 0.15 * travelled[-1]
    assert np.mean(error[len(error) // 2 :]) > np.mean(error[1 : len(error) // 4])
    # The log's odometry (ROBOTLASER1's robot pose) is the same drifting pose.
    np.testing.assert_allclose([s.odometry for s in scans], logged, atol=1e-9)
    # The ideal run's log holds the true poses.
    np.testing.assert_allclose(
        [s.pose for s in open_dataset(tmp_path / "ideal" / "busy-hall.clf")], true, atol=1e-9
    )


def test_a_stationary_sensor_logs_its_true_pose_in_realistic_mode(tmp_path: Path) -> None:
    run = sim.simulate("stationary-walker", tmp_path, seed=1, noise="realistic")
    truth = load(run)
    for scan, record in zip(open_dataset(run.log_path), truth["scans"]):
        np.testing.assert_allclose(scan.pose, record["pose"], atol=1e-12)


def test_cli_noise_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from dynslam.cli import main

    args = ["sim", "moving-sensor", "--quiet", "--out"]
    assert main([*args, str(tmp_path / "r"), "--noise", "realistic"]) == 0
    assert "realistic lidar" in capsys.readouterr().out
    assert main([*args, str(tmp_path / "i"), "--noise", "ideal"]) == 0
    assert "ideal lidar" in capsys.readouterr().out
    real = json.loads((tmp_path / "r" / "moving-sensor.truth.json").read_text())
    ideal = json.loads((tmp_path / "i" / "moving-sensor.truth.json").read_text())
    assert (real["lidar"]["noise"], ideal["lidar"]["noise"]) == ("realistic", "ideal")
    assert [s["pose"] for s in real["scans"]] == [s["pose"] for s in ideal["scans"]]
    logs = [(tmp_path / d / "moving-sensor.clf").read_bytes() for d in ("r", "i")]
    assert logs[0] != logs[1]
    # The flag overrides a world file's choice too.
    world = tmp_path / "corridor.toml"
    world.write_text(WORLD.replace("step_deg = 1.0", 'step_deg = 1.0\nnoise = "realistic"'))
    assert main(["sim", str(world), "--out", str(tmp_path / "w"), "--noise", "ideal", "--quiet"]) == 0
    written = json.loads((tmp_path / "w" / "corridor.truth.json").read_text())
    assert written["lidar"]["noise"] == "ideal"
    with pytest.raises(SystemExit) as exit_info:
        main(["sim", "moving-sensor", "--out", str(tmp_path), "--noise", "fuzzy"])
    assert exit_info.value.code == 2
    assert "invalid choice" in capsys.readouterr().err
