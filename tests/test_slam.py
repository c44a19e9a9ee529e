"""The SLAM pipeline from Python: simulated runs against their truth, FR079's first scans against
the published relations, and input it must refuse.

The full FR079 run (4,791 scans, the acceptance figures and the speed) is
``benches/slam_speed.py``; here only its first 600 scans run, which takes about a second.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from dynslam import DynslamError, _core, sim
from dynslam.io.datasets import Scan, open_dataset
from dynslam.perception.slam import Slam, default_config, run_slam

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
FR079 = DATA / "fr079-corrected.log.gz"
FR079_RELATIONS = DATA / "fr079.relations"
#: FR079's relation times are on another clock (shared/data/README.md).
FR079_OFFSET = 1211.46


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b, row by row for (n, 3) arrays."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    dth = np.angle(np.exp(1j * (b[:, 2] - a[:, 2])))
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, dth])


def simulated(name: str, seed: int = 1) -> tuple[list[Scan], np.ndarray]:
    """A scenario's scans without their poses, and the true laser poses."""
    s = sim.load_simulator(name, seed, noise="ideal")
    angles = np.asarray(s.angles)
    scans, truth = [], []
    while (raw := s.next_scan()) is not None:
        scan = sim.to_scan(s, raw, angles)
        truth.append(np.asarray(scan.pose))
        scan.pose = None
        scans.append(scan)
    return scans, np.array(truth)


def ate(est: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """(rmse, max) position error and max heading error (deg) after aligning the first pose."""
    aligned = np.array([compose(truth[0], p) for p in est])
    d = np.hypot(*(aligned[:, :2] - truth[:, :2]).T)
    dth = np.abs(np.angle(np.exp(1j * (aligned[:, 2] - truth[:, 2]))))
    return float(np.sqrt(np.mean(d**2))), float(d.max()), float(np.degrees(dth.max()))


def test_defaults_come_from_the_core_and_bad_options_are_named() -> None:
    cfg = default_config()
    assert cfg == json.loads(_core.default_slam_config())
    assert cfg["resolution"] == 0.05 and cfg["loop_closure"] is True
    assert Slam(loop_closure=False).config["loop_closure"] is False
    assert Slam({"sigma": 0.08}, sigma=0.07).config["sigma"] == 0.07
    with pytest.raises(DynslamError, match="bogus"):
        Slam(bogus=1)
    with pytest.raises(DynslamError, match="keyframe_distance"):
        Slam(keyframe_distance=-1.0)
    with pytest.raises(DynslamError, match="SLAM config: sigma = nan"):
        Slam(sigma=float("nan"))
    with pytest.raises(DynslamError, match="laser_offset"):
        Slam(laser_offset=[0.0, float("inf"), 0.0])


@pytest.mark.parametrize(
    ("scenario", "rmse_bound", "max_bound"),
    [("static-scene", 0.01, 0.02), ("busy-hall", 0.02, 0.05)],
)
def test_simulated_runs_track_the_truth(scenario: str, rmse_bound: float, max_bound: float) -> None:
    # Busy hall: people walk through the scans and their returns go in unmasked.
    scans, truth = simulated(scenario)
    slam = Slam()
    first = slam.update(scans[0])
    np.testing.assert_array_equal(first, [0.0, 0.0, 0.0])
    for scan in scans[1:]:
        pose = slam.update(scan)
        assert pose.shape == (3,) and np.all(np.isfinite(pose))
    slam.finish()
    traj = slam.trajectory()
    assert len(traj) == len(scans) and traj[0][0] == scans[0].stamp
    est = np.array([p for _, p in traj])
    rmse, worst, heading = ate(est, truth)
    print(f"{scenario}: ATE rmse {rmse:.4f} m, max {worst:.4f} m, heading max {heading:.3f} deg")
    assert rmse < rmse_bound and worst < max_bound and heading < 2.0


def test_dynamic_mask_leaves_those_beams_out() -> None:
    scans, truth = simulated("static-scene")
    slam = Slam()
    # Masking a third of every scan's beams still leaves plenty to match.
    for scan in scans:
        mask = np.zeros(len(scan), dtype=bool)
        mask[: len(scan) // 3] = True
        slam.update(scan, dynamic=mask)
    slam.finish()
    rmse, _, _ = ate(np.array([p for _, p in slam.trajectory()]), truth)
    assert rmse < 0.03
    with pytest.raises(DynslamError, match="mask"):
        slam.update(scans[-1], dynamic=np.zeros(3, dtype=bool))


def test_odometry_is_used_when_given() -> None:
    scans, truth = simulated("static-scene")
    # Every fourth scan only: 0.24 m and several degrees between scans, still tracked.
    scans, truth = scans[::4], truth[::4]
    slam = Slam()
    for scan, odom in zip(scans, truth):
        slam.update(scan, odometry=odom)
    slam.finish()
    rmse, worst, _ = ate(np.array([p for _, p in slam.trajectory()]), truth)
    assert rmse < 0.03 and worst < 0.08


def test_bad_input_raises_and_changes_nothing() -> None:
    scans, _ = simulated("static-scene")
    slam = Slam()
    slam.update(scans[0])
    later = scans[5]
    with pytest.raises(DynslamError, match="odometry"):
        slam.update(later, odometry=np.array([0.0, float("nan"), 0.0]))
    with pytest.raises(DynslamError, match="odometry"):
        slam.update(later, odometry=np.array([0.0, 0.0]))
    empty = Scan(ranges=np.zeros(0), angles=np.zeros(0), stamp=later.stamp)
    with pytest.raises(DynslamError, match="ranges"):
        slam.update(empty)
    with pytest.raises(DynslamError, match="earlier"):
        slam.update(Scan(ranges=later.ranges, angles=later.angles, stamp=-1.0, range_max=30.0))
    assert slam.scans == 1
    # A scan with no valid return keeps its predicted pose.
    blank = Scan(
        ranges=np.full(len(later), np.inf), angles=later.angles, stamp=later.stamp, range_max=30.0
    )
    slam.update(blank)
    assert slam.last_update["matched"] is False and slam.last_update["keyframe"] is None
    assert slam.scans == 2


def test_run_slam_returns_every_stamp_and_pose() -> None:
    scans, _ = simulated("static-scene")
    out = run_slam(scans[:30], loop_closure=False)
    assert [t for t, _ in out] == [s.stamp for s in scans[:30]]
    np.testing.assert_array_equal(out[0][1], [0.0, 0.0, 0.0])
    assert all(p.shape == (3,) for _, p in out)


def test_run_slam_skips_scans_stamped_earlier_with_a_warning() -> None:
    scans, _ = simulated("static-scene")
    scans = scans[:20]
    back = Scan(
        ranges=scans[5].ranges, angles=scans[5].angles, stamp=scans[5].stamp - 1.0, range_max=30.0
    )
    with pytest.warns(RuntimeWarning, match="1 scans skipped"):
        out = run_slam([*scans[:10], back, *scans[10:]])
    assert [t for t, _ in out] == [s.stamp for s in scans]


@pytest.mark.skipif(not FR079.exists(), reason="shared FR079 log not present")
def test_fr079_first_600_scans_against_the_relations() -> None:
    scans = []
    for scan in open_dataset(FR079, use_poses=False):
        assert scan.pose is None and scan.odometry is None
        scans.append(scan)
        if len(scans) == 600:
            break
    start = time.perf_counter()
    slam = Slam()
    for scan in scans:
        slam.update(scan)
    slam.finish()
    seconds = time.perf_counter() - start
    stamps, poses = slam.trajectory_arrays()
    rel = np.loadtxt(FR079_RELATIONS)
    t1, t2 = rel[:, 0] - FR079_OFFSET, rel[:, 1] - FR079_OFFSET
    i = np.clip(np.searchsorted(stamps, t1), 1, len(stamps) - 1)
    j = np.clip(np.searchsorted(stamps, t2), 1, len(stamps) - 1)
    i = np.where(np.abs(stamps[i - 1] - t1) <= np.abs(stamps[i] - t1), i - 1, i)
    j = np.where(np.abs(stamps[j - 1] - t2) <= np.abs(stamps[j] - t2), j - 1, j)
    ok = (np.abs(stamps[i] - t1) <= 0.05 + 1e-9) & (np.abs(stamps[j] - t2) <= 0.05 + 1e-9)
    est = between(poses[i[ok]], poses[j[ok]])
    err = between(rel[ok][:, [2, 3, 7]], est)
    trans = np.hypot(err[:, 0], err[:, 1])
    rot = np.degrees(np.abs(err[:, 2]))
    print(
        f"FR079 first 600 scans: {ok.sum()} relations, {trans.mean():.4f} ± {trans.std():.4f} m, "
        f"{rot.mean():.3f} ± {rot.std():.3f} deg, {seconds:.2f} s, {slam.loop_closures} closures"
    )
    assert ok.sum() > 90
    # Measured 0.022 m; GMapping scores 0.061 over the whole log.
    assert trans.mean() < 0.05 and rot.mean() < 0.6
    # 600 scans span 131 s of log; 20x real time would be 6.5 s.
    assert seconds < 6.5


def test_slam_gives_its_map_as_an_array_with_origin_and_resolution() -> None:
    from dynslam import sim
    import dynslam

    simulator = sim.load_simulator("static-scene", 0, noise="ideal")
    slam = dynslam.Slam()
    for scan, _truth in sim.iter_scans(simulator):
        slam.update(scan)
    grid = slam.occupancy_map(resolution=0.1)
    probabilities = grid.probabilities()
    assert grid.resolution == pytest.approx(0.1)
    assert probabilities.shape == grid.shape and probabilities.ndim == 2
    assert np.all((probabilities >= 0.0) & (probabilities <= 1.0))
    classes = grid.classify()
    assert (classes == 100).sum() > 100 and (classes == 0).sum() > 1000
    # The map's frame is the first laser pose, so the sensor's start cell is free.
    cell = grid.world_to_cell(0.0, 0.0)
    assert cell is not None and classes[cell[1], cell[0]] == 0
    assert dynslam.Detector and dynslam.DetectorConfig and dynslam.DynamicObject
