"""Background labelling of stationary logs: against the simulator's truth, and on the real bag."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dynslam import DynslamError, sim
from dynslam.eval.detections import Detection, load_truth, score
from dynslam.eval.labels import (
    background_model,
    cluster_points,
    foreground_mask,
    label_stationary,
    write_labels,
)
from dynslam.io.datasets import Scan

BAG = Path(__file__).resolve().parents[2] / "shared" / "data" / "people-stationary-robot.bag"
STATIONARY = ("fast-sampling", "stationary-walker", "wall-walker")
#: A derived counted mover and the simulator's are the same when their hit centroids are this
#: close (metres).
SAME_MOVER = 0.3


def counted(movers: list[dict]) -> list[dict]:
    """The movers the scoring rule counts: faster than 0.2 m/s, at least 5 hits."""
    return [m for m in movers if m["speed"] > 0.2 and m["hits"] >= 5 and m["hit_centroid"]]


def to_laser(point: list[float], pose: list[float]) -> tuple[float, float]:
    """A global point of the simulator's truth in the laser frame of ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    return (c * dx + s * dy, -s * dx + c * dy)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[sim.SimRun, dict, dict]]:
    """Per stationary scenario: the run, the simulator's truth and the derived truth."""
    out = tmp_path_factory.mktemp("sim")
    result = {}
    for name in STATIONARY:
        run = sim.simulate(name, out, seed=1, noise="ideal")
        result[name] = (run, json.loads(run.truth_path.read_text()), label_stationary(run.log_path))
    return result


@pytest.mark.parametrize("name", STATIONARY)
def test_mover_beams_agree_with_the_simulator(runs: dict, name: str) -> None:
    _run, truth, derived = runs[name]
    assert len(derived["scans"]) == len(truth["scans"])
    tp = fp = fn = 0
    for t_scan, d_scan in zip(truth["scans"], derived["scans"]):
        t_labels, d_labels = np.array(t_scan["labels"]), np.array(d_scan["labels"])
        assert d_scan["pose"] == [0.0, 0.0, 0.0]
        # No return is no return in both.
        np.testing.assert_array_equal(d_labels == -2, t_labels == -2)
        t_mover, d_mover = t_labels >= 0, d_labels >= 0
        tp += int(np.sum(t_mover & d_mover))
        fp += int(np.sum(~t_mover & d_mover))
        fn += int(np.sum(t_mover & ~d_mover))
    precision, recall = tp / (tp + fp), tp / (tp + fn)
    print(f"{name}: mover beams precision {precision:.3f} recall {recall:.3f} ({tp} tp)")
    # Measured with seed 1: precision 1.000 everywhere; recall 1.000, 0.989, 0.993.
    assert precision >= 0.98
    assert recall >= 0.97


@pytest.mark.parametrize("name", STATIONARY)
def test_counted_movers_agree_with_the_simulator(runs: dict, name: str) -> None:
    _run, truth, derived = runs[name]
    found = total = extra = derived_total = scans_agreeing = 0
    for t_scan, d_scan in zip(truth["scans"], derived["scans"]):
        true_points = [
            to_laser(m["hit_centroid"], t_scan["pose"]) for m in counted(t_scan["movers"])
        ]
        our_points = [m["hit_centroid"] for m in counted(d_scan["movers"])]
        agree = True
        for p in true_points:
            total += 1
            if any(math.dist(p, q) <= SAME_MOVER for q in our_points):
                found += 1
            else:
                agree = False
        for q in our_points:
            derived_total += 1
            if not any(math.dist(p, q) <= SAME_MOVER for p in true_points):
                extra += 1
                agree = False
        scans_agreeing += agree
    scans = len(truth["scans"])
    print(
        f"{name}: {found}/{total} counted movers found, {extra}/{derived_total} extra, "
        f"{scans_agreeing}/{scans} scans agree"
    )
    # Measured with seed 1: found 154/158, 10/10, 115/118; extra 1, 0, 0; scans 75/80, 16/16,
    # 57/60. The misses are speeds near 0.2 m/s (hit centroids of legs move unevenly) and
    # the walkers' instant turns, which the smoothed speed reads as slow.
    assert total > 0
    assert found / total >= 0.95
    assert extra / derived_total <= 0.05
    assert scans_agreeing / scans >= 0.9


def test_a_detector_of_the_true_movers_scores_well_against_the_derived_truth(
    runs: dict, tmp_path: Path
) -> None:
    """``dynslam eval`` against derived labels: the simulator's movers as detections score."""
    run, truth, _derived = runs["fast-sampling"]
    summary = write_labels(run.log_path, tmp_path)
    assert Path(summary.truth_path) == tmp_path / "fast-sampling.truth.json"
    derived = load_truth(summary.truth_path)
    detections = []
    for t_scan in truth["scans"]:
        for m in counted(t_scan["movers"]):
            x, y = to_laser(m["hit_centroid"], t_scan["pose"])
            detections.append(
                Detection(t_scan["scan"], t_scan["stamp"], (x, y), (x, y, x, y), m["hits"])
            )
    result = score(detections, derived)
    print(result.format_table())
    assert result.precision >= 0.95 and result.recall >= 0.95


def test_summary_matches_the_file(runs: dict, tmp_path: Path) -> None:
    run, _truth, derived = runs["wall-walker"]
    out = tmp_path / "walls.json"
    summary = write_labels(run.log_path, out, margin=0.25)
    written = json.loads(out.read_text())
    assert written["scenario"] == "wall-walker" and written["seed"] == 0
    assert written["labelling"]["parameters"]["margin"] == 0.25
    counts = written["labelling"]["counts"]
    assert summary.scans == 60 and summary.beams == 720 == written["lidar"]["beams"]
    assert summary.counted_mover_scans == counts["counted_mover_scans"] == sum(
        len(counted(s["movers"])) for s in written["scans"]
    )
    assert summary.tracks == len(written["movers"]) == counts["tracks"]
    assert summary.open_beams == 0 and summary.static_beams == 720
    # The simulator's 1 cm range noise, measured back.
    assert summary.noise_median is not None and 0.005 < summary.noise_median < 0.015
    assert "counted" in summary.format_table()
    assert written["lidar"]["scan_interval"] == pytest.approx(0.2)
    assert derived["labelling"]["parameters"]["margin"] == 0.2


def test_a_moving_sensor_is_refused(tmp_path: Path) -> None:
    run = sim.simulate("moving-sensor", tmp_path, seed=1, noise="ideal")
    with pytest.raises(DynslamError, match="the laser moves"):
        label_stationary(run.log_path)
    # Asked to, it labels anyway (in the laser frame, which is then meaningless).
    truth = label_stationary(run.log_path, check_stationary=False)
    assert len(truth["scans"]) == run.scans


def test_background_model_of_synthetic_beams() -> None:
    rng = np.random.default_rng(0)
    n = 200
    ranges = np.full((n, 4), np.inf)
    # Beam 0: a wall at 3 m, occluded at random ranges in 40 % of the scans.
    ranges[:, 0] = 3.0 + rng.normal(0, 0.01, n)
    occluded = rng.random(n) < 0.4
    ranges[occluded, 0] = rng.uniform(0.5, 2.5, occluded.sum())
    # Beam 1: a dark far surface at 5 m that returns in only 45 % of the scans.
    returns = rng.random(n) < 0.45
    ranges[returns, 1] = 5.0 + rng.normal(0, 0.01, returns.sum())
    # Beam 2: open, people passing in 10 % of the scans; beam 3: never a return.
    passing = rng.random(n) < 0.1
    ranges[passing, 2] = rng.uniform(0.5, 4.0, passing.sum())
    valid = np.isfinite(ranges)
    model = background_model(ranges, valid, 5.6)
    assert model.ranges[0] == pytest.approx(3.0, abs=0.01)
    assert model.ranges[1] == pytest.approx(5.0, abs=0.01)
    assert model.open.tolist() == [False, False, True, True]
    assert model.ranges[2] == model.ranges[3] == 5.6
    assert model.spread[0] == pytest.approx(0.01, rel=0.3)
    fg = foreground_mask(ranges, valid, model, 0.2)
    np.testing.assert_array_equal(fg[:, 0], occluded)
    assert not fg[:, 1].any()
    np.testing.assert_array_equal(fg[:, 2], passing)
    assert not fg[:, 3].any()


def test_cluster_points_links_chains_and_splits_gaps() -> None:
    points = np.array([[0.0, 0.0], [0.4, 0.0], [0.8, 0.0], [2.0, 0.0], [2.3, 0.1], [5.0, 5.0]])
    assert cluster_points(points, 0.5).tolist() == [0, 0, 0, 1, 1, 2]
    assert cluster_points(np.zeros((0, 2)), 0.5).tolist() == []


def test_one_walker_past_a_wall_from_scans() -> None:
    """Scans built in code: a wall at 4 m, a 0.3 m object crossing at 2 m and 0.5 m/s."""
    angles = np.linspace(-math.pi / 2, math.pi / 2, 181)
    scans = []
    for k in range(40):
        ranges = 4.0 / np.maximum(np.cos(angles), 0.25)
        y = -1.0 + 0.05 * k  # moving along y at x = 2 m, 10 Hz
        hit = np.abs(2.0 * np.tan(angles) - y) < 0.15
        ranges[hit] = 2.0 / np.cos(angles[hit])
        scans.append(Scan(ranges=ranges, angles=angles, stamp=0.1 * k, range_max=20.0))
    truth = label_stationary(scans, scenario="synthetic")
    assert [m["id"] for m in truth["movers"]] == [0]
    states = [s["movers"][0] for s in truth["scans"]]
    assert all(s["hits"] >= 5 for s in states)
    # Away from the ends of the track the speed is that of the object.
    for s in states[3:-3]:
        assert s["speed"] == pytest.approx(0.5, abs=0.05)
        assert s["velocity"][1] == pytest.approx(0.5, abs=0.05)
        assert s["pose"][2] == pytest.approx(math.pi / 2, abs=0.05)
    assert truth["labelling"]["counts"]["counted_mover_scans"] == 40


@pytest.mark.skipif(not BAG.exists(), reason=f"{BAG} not present")
def test_real_bag_labels_load_and_are_plausible(tmp_path: Path) -> None:
    summary = write_labels(BAG, tmp_path)
    print(summary.format_table())
    truth = load_truth(summary.truth_path)
    raw = json.loads(Path(summary.truth_path).read_text())
    assert truth.scenario == "people-stationary-robot"
    assert len(truth.scans) == 1265 and raw["lidar"]["beams"] == 512
    assert all(s.pose == (0.0, 0.0, 0.0) and len(s.labels) == 512 for s in truth.scans)
    assert raw["lidar"]["rate_hz"] == pytest.approx(10.0, abs=0.2)
    # The background: about 160 beams see a static surface, the rest of the 180° is open.
    # Static returns spread by millimetres, and no static beam is occluded in more than a
    # fifth of the scans, so a median-like background statistic is safe.
    assert 120 <= summary.static_beams <= 200
    assert summary.noise_median is not None and summary.noise_median < 0.015
    assert summary.noise_p95 is not None and summary.noise_p95 < 0.03
    assert summary.occlusion_max is not None and summary.occlusion_max < 0.25
    # People walk past most of the time, two to four at once (measured: 2,790 counted
    # mover-scans in 1,106 scans, 91 tracks of which 41 ever count).
    per_scan = [len(counted([vars(m) for m in s.movers])) for s in truth.scans]
    assert 0.6 * len(truth.scans) <= summary.scans_with_counted <= len(truth.scans)
    assert 1500 <= summary.counted_mover_scans <= 4000
    assert max(per_scan) <= 6
    assert 10 <= summary.moving_tracks <= summary.tracks <= 200
    # The log opens with two people standing (about 6 s): seen, but not counted.
    opening = truth.scans[:50]
    assert all(len(s.movers) >= 1 for s in opening)
    assert all(m.speed <= 0.2 for s in opening for m in s.movers)
    # Movers come and go: ids are listed only in the scans that see them.
    seen_in = {m.id: 0 for m in truth.movers}
    for s in truth.scans:
        for m in s.movers:
            seen_in[m.id] += 1
    assert all(0 < n < len(truth.scans) for n in seen_in.values())
