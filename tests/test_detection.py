"""Dynamic-object detection and tracking through the Python API (dynslam.perception.detection)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynslam import _core, sim
from dynslam.errors import DynslamError
from dynslam.eval.detections import Detection, load_truth, score
from dynslam.io.datasets import Scan, open_dataset
from dynslam.perception.detection import (
    DetectionRun,
    Detector,
    DetectorConfig,
    DynamicObject,
    TrackerConfig,
    detect_log,
)

# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


def test_python_defaults_equal_the_rust_defaults() -> None:
    rust = json.loads(_core.default_detector_config())
    python = DetectorConfig().to_dict()
    # Compare the nested tracking table on its own first, so that a drift there is named.
    assert python["tracking"] == rust["tracking"], (
        f"tracking: only in Rust {sorted(set(rust['tracking']) - set(python['tracking']))}, "
        f"only in Python {sorted(set(python['tracking']) - set(rust['tracking']))}"
    )
    assert python == rust
    # Exactly equal, types included (an int default must not be a float, nor the reverse).
    for key, value in rust.items():
        if key != "tracking":
            assert type(python[key]) is type(value), key
    for key, value in rust["tracking"].items():
        assert type(python["tracking"][key]) is type(value), f"tracking.{key}"
    # The JSON Python hands to the core reads back as the same configuration.
    assert json.loads(_core.Detector(DetectorConfig().to_json()).config_json()) == rust


def test_from_toml_reads_overrides_and_a_tracking_table(tmp_path: Path) -> None:
    path = tmp_path / "det.toml"
    path.write_text(
        'mode = "literal"\n'
        "free_margin = 0.2\n"
        "min_object_points = 5\n"
        "comparison_ages = [0.2, 0.5]\n"
        "no_return_is_free = false\n"
        "\n[tracking]\n"
        "confirm_hits = 2\n"
        "max_coast = 1.25\n",
        encoding="utf-8",
    )
    config = DetectorConfig.from_toml(path)
    assert config.mode == "literal"
    assert config.free_margin == 0.2
    assert config.min_object_points == 5
    assert config.comparison_ages == [0.2, 0.5]
    assert config.no_return_is_free is False
    assert isinstance(config.tracking, TrackerConfig)
    assert config.tracking.confirm_hits == 2
    assert config.tracking.max_coast == 1.25
    # Everything not named keeps its default.
    defaults = DetectorConfig()
    assert config.cluster_tolerance == defaults.cluster_tolerance
    assert config.tracking.gate == defaults.tracking.gate
    # The core accepts it and sees the same values.
    core = json.loads(_core.Detector(config.to_json()).config_json())
    assert core["mode"] == "literal" and core["tracking"]["confirm_hits"] == 2
    # An empty file is the defaults.
    empty = tmp_path / "empty.toml"
    empty.write_text("", encoding="utf-8")
    assert DetectorConfig.from_toml(empty) == defaults


def test_from_toml_unknown_key_names_the_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text("free_margn = 0.2\n", encoding="utf-8")
    with pytest.raises(DynslamError) as info:
        DetectorConfig.from_toml(path)
    assert str(path) in str(info.value) and "free_margn" in str(info.value)

    nested = tmp_path / "nested.toml"
    nested.write_text("[tracking]\nconfirm_hitz = 3\n", encoding="utf-8")
    with pytest.raises(DynslamError) as info:
        DetectorConfig.from_toml(nested)
    assert str(nested) in str(info.value) and "confirm_hitz" in str(info.value)

    not_table = tmp_path / "scalar.toml"
    not_table.write_text("tracking = 3\n", encoding="utf-8")
    with pytest.raises(DynslamError) as info:
        DetectorConfig.from_toml(not_table)
    assert str(not_table) in str(info.value) and "tracking" in str(info.value)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("free_margin = -1\n", "free_margin"),
        ("cluster_tolerance = 0.0\n", "cluster_tolerance"),
        ("min_fill = 1.5\n", "min_fill"),
        ("min_run = 0\n", "min_run"),
        ("comparison_ages = []\n", "comparison_ages"),
        ("blind_after = -1.0\n", "blind_after"),
        ("[tracking]\nmeasurement_std = -0.1\n", "measurement_std"),
    ],
)
def test_from_toml_bad_value_names_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DynslamError, match=field):
        DetectorConfig.from_toml(path)


def test_from_toml_wrong_type_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "types.toml"
    path.write_text('mode = "fancy"\n', encoding="utf-8")
    with pytest.raises(DynslamError) as info:
        DetectorConfig.from_toml(path)
    assert str(path) in str(info.value)


def test_from_toml_broken_toml_and_missing_file_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("free_margin = = 0.2\n[tracking\n", encoding="utf-8")
    with pytest.raises(DynslamError) as info:
        DetectorConfig.from_toml(path)
    assert str(path) in str(info.value)
    missing = tmp_path / "missing.toml"
    with pytest.raises(DynslamError) as info:
        DetectorConfig.from_toml(missing)
    assert str(missing) in str(info.value)


def test_detector_rejects_a_bad_config_object() -> None:
    with pytest.raises(DynslamError, match="free_margin"):
        Detector(DetectorConfig(free_margin=-1.0))
    with pytest.raises(DynslamError, match="min_points"):
        Detector(DetectorConfig(min_points=10, max_points=5))


# --------------------------------------------------------------------------------------------
# Detection on simulated scenarios
# --------------------------------------------------------------------------------------------


def _run_sim(name: str, seed: int, config: DetectorConfig | None = None):
    simulator = sim.load_simulator(name, seed)
    detector = Detector(config)
    runs, objects = [], []
    for scan, truth in sim.iter_scans(simulator):
        runs.append((scan, truth))
        objects.extend(detector.update(scan))
    objects.extend(detector.finish())
    # With the detector's lag objects come after their scan: pair them by the scan they are of.
    results = [(scan, truth, [o for o in objects if o.scan_index == scan.index]) for scan, truth in runs]
    return detector, results


@pytest.fixture(scope="module")
def walker_run():
    return _run_sim("stationary-walker", 0)


def test_stationary_walker_is_detected_and_tracked(walker_run) -> None:
    _detector, results = walker_run
    assert len(results) == 16
    found = 0
    walker_tracks = []
    false_objects = 0
    for i, (scan, truth, objects) in enumerate(results):
        mover = truth.movers[0]
        centroid = mover["hit_centroid"]
        near = [
            o for o in objects
            if centroid is not None and math.dist(o.center, centroid) < 0.5
        ]
        assert len(near) <= 1, f"scan {scan.index}: walker split into {len(near)} objects"
        false_objects += len(objects) - len(near)
        if near and i >= len(results) - 12:
            found += 1
            walker_tracks.append(near[0].track)
    assert found >= 10, f"walker found in {found} of the last 12 scans"
    assert false_objects <= 1
    # One stable track id for the walker.
    assert walker_tracks and None not in walker_tracks
    assert len(set(walker_tracks)) == 1, walker_tracks


def test_object_fields_are_consistent(walker_run) -> None:
    _detector, results = walker_run
    seen = 0
    with_velocity = 0
    speed_errors: list[float] = []
    for scan, truth, objects in results:
        for o in objects:
            seen += 1
            assert isinstance(o, DynamicObject)
            assert isinstance(o.points, np.ndarray)
            assert o.points.dtype == np.float64
            assert o.points.ndim == 2 and o.points.shape[1] == 2
            assert o.points.shape[0] >= DetectorConfig().min_object_points
            assert np.all(np.isfinite(o.points))
            xmin, ymin, xmax, ymax = o.bbox
            assert xmin <= xmax and ymin <= ymax
            # The box is the points' bounds exactly.
            assert xmin == o.points[:, 0].min() and xmax == o.points[:, 0].max()
            assert ymin == o.points[:, 1].min() and ymax == o.points[:, 1].max()
            cx, cy = o.center
            assert xmin <= cx <= xmax and ymin <= cy <= ymax
            assert cx == pytest.approx((xmin + xmax) / 2, abs=1e-12)
            assert cy == pytest.approx((ymin + ymax) / 2, abs=1e-12)
            assert o.scan_index == scan.index == truth.index
            assert o.stamp == scan.stamp
            assert isinstance(o.track, int)
            # The core gives a velocity exactly for confirmed tracks.
            assert (o.velocity is not None) == o.confirmed
            if o.velocity is None:
                assert o.speed is None and o.speed_kmh is None
            else:
                with_velocity += 1
                assert all(math.isfinite(v) for v in o.velocity)
                assert o.speed == pytest.approx(math.hypot(*o.velocity))
                assert o.speed_kmh == pytest.approx(3.6 * o.speed)
                true_speed = truth.movers[0]["speed"]
                speed_errors.append(abs(o.speed - true_speed) / true_speed)
            record = o.to_record()
            assert record["scan"] == scan.index and record["points"] == len(o.points)
            assert record["center"] == list(o.center) and record["bbox"] == list(o.bbox)
    assert seen >= 10
    assert with_velocity >= 5
    # A young track's speed is rough; once it has settled it is close to the truth.
    assert max(speed_errors) < 0.6, speed_errors
    assert max(speed_errors[-4:]) < 0.15, speed_errors


def test_tracks_and_predictions_after_a_run(walker_run) -> None:
    detector, _results = walker_run
    tracks = detector.tracks()
    assert tracks, "no live track at the end of the walk"
    for t in tracks:
        assert set(t) >= {"id", "confirmed", "position", "velocity", "speed", "speed_kmh", "hits"}
        assert isinstance(t["id"], int) and isinstance(t["confirmed"], bool)
        assert len(t["position"]) == 2 and len(t["velocity"]) == 2
        assert all(math.isfinite(v) for v in [*t["position"], *t["velocity"]])
        assert t["speed"] == pytest.approx(math.hypot(*t["velocity"]))
        assert t["speed_kmh"] == pytest.approx(3.6 * t["speed"])
        assert t["hits"] >= 1
    confirmed = {t["id"]: t for t in tracks if t["confirmed"]}
    assert confirmed
    for horizon, step, count in [(1.0, 0.3, 3), (0.5, 0.25, 2), (2.0, 0.1, 20), (0.0, 0.1, 0)]:
        preds = detector.predictions(horizon, step)
        assert {tid for tid, _ in preds} == set(confirmed), (horizon, step)
        for tid, pts in preds:
            assert isinstance(pts, np.ndarray)
            assert pts.shape == (count, 2), (horizon, step, pts.shape)
            assert np.all(np.isfinite(pts))
            # Constant velocity from the track's state.
            t = confirmed[tid]
            for k, p in enumerate(pts, start=1):
                expect = np.asarray(t["position"]) + k * step * np.asarray(t["velocity"])
                assert np.allclose(p, expect, atol=1e-9), (k, p, expect)
    with pytest.raises(DynslamError, match="step"):
        detector.predictions(1.0, 0.0)
    with pytest.raises(DynslamError, match="horizon"):
        detector.predictions(-1.0, 0.1)


def _score_run(log_path: Path, truth_path: Path, config: DetectorConfig):
    detections: list[Detection] = []

    def collect(_scan: Scan, objects: list[DynamicObject]) -> None:
        for o in objects:
            r = o.to_record()
            detections.append(
                Detection(
                    scan=r["scan"], stamp=r["stamp"], center=tuple(r["center"]),
                    bbox=tuple(r["bbox"]), points=r["points"], track=r["track"],
                    velocity=None if r["velocity"] is None else tuple(r["velocity"]),
                )
            )

    run = detect_log(open_dataset(log_path), config, on_objects=collect)
    return run, detections, score(detections, load_truth(truth_path))


@pytest.fixture(scope="module")
def wall_walker(tmp_path_factory: pytest.TempPathFactory) -> sim.SimRun:
    return sim.simulate("wall-walker", tmp_path_factory.mktemp("wall"), seed=1)


def test_literal_mode_misses_people_by_a_wall(wall_walker: sim.SimRun) -> None:
    run, detections, default = _score_run(
        wall_walker.log_path, wall_walker.truth_path, DetectorConfig()
    )
    assert isinstance(run, DetectionRun)
    assert run.scans == run.cycles == wall_walker.scans
    assert run.objects == len(detections)
    assert run.ms_per_cycle > 0
    assert run.summary()["objects"] == len(detections)
    assert default.recall >= 0.9, default.format_table()
    assert default.precision >= 0.9, default.format_table()
    _run, _dets, literal = _score_run(
        wall_walker.log_path, wall_walker.truth_path, DetectorConfig(mode="literal")
    )
    # The paper's method merges a person into the wall's segment: far lower recall.
    assert literal.recall < 0.5, literal.format_table()
    assert literal.recall <= default.recall - 0.4


# --------------------------------------------------------------------------------------------
# Bad and degenerate input
# --------------------------------------------------------------------------------------------

ANGLES = np.linspace(-0.5, 0.5, 11)


def _scan(stamp: float, ranges=None, pose=(0.0, 0.0, 0.0), index: int = 0, angles=ANGLES) -> Scan:
    ranges = np.full(len(angles), 2.0) if ranges is None else ranges
    return Scan(
        ranges=np.asarray(ranges, dtype=np.float64), angles=np.asarray(angles, dtype=np.float64),
        stamp=stamp, range_min=0.05, range_max=30.0,
        pose=None if pose is None else np.asarray(pose, dtype=np.float64), index=index,
    )


@pytest.mark.parametrize("mode", ["default", "literal"])
def test_bad_input_raises_dynslam_error(mode: str) -> None:
    d = Detector(DetectorConfig(mode=mode))
    with pytest.raises(DynslamError, match="pose"):
        d.update(_scan(1.0), np.array([math.nan, 0.0, 0.0]))
    with pytest.raises(DynslamError, match="pose"):
        d.update(_scan(1.0, pose=(0.0, math.inf, 0.0)))
    with pytest.raises(DynslamError, match="pose"):
        d.update(_scan(1.0), np.array([0.0, 0.0]))
    # The failed scans did not count: stamp 1.0 is still accepted.
    assert d.update(_scan(1.0, index=1)) == []
    with pytest.raises(DynslamError, match="earlier"):
        d.update(_scan(0.5, index=2))
    with pytest.raises(DynslamError, match="stamp"):
        d.update(_scan(math.nan, index=2))
    with pytest.raises(DynslamError):
        d.update(_scan(2.0, angles=[0.0, 0.01, 0.5, 0.51, 0.52, 0.53, 0.54, 0.55, 0.56, 0.57, 0.58]))
    # A scan without a pose and no pose passed.
    with pytest.raises(DynslamError, match="pose"):
        d.update(_scan(3.0, pose=None))
    # A pose passed explicitly is used for a scan without one.
    assert d.update(_scan(3.0, pose=None, index=3), np.zeros(3)) == []
    # All-invalid and empty scans give no object and no error.
    invalid = [math.nan, math.inf, -math.inf, 0.0, -1.0, 0.01, 30.0, 45.0, math.nan, 0.0, -0.0]
    assert d.update(_scan(4.0, ranges=invalid, index=4)) == []
    assert d.update(_scan(5.0, ranges=[], angles=[], index=5)) == []
    # Equal stamps are not "earlier".
    assert d.update(_scan(5.0, index=6)) == []
    assert d.cycles >= 5


# --------------------------------------------------------------------------------------------
# Property test: random scans never break the detector
# --------------------------------------------------------------------------------------------

_range = st.one_of(
    st.floats(min_value=0.06, max_value=12.0),
    st.just(math.nan),
    st.just(math.inf),
    st.just(-math.inf),
    st.just(0.0),
    st.floats(min_value=-5.0, max_value=-1e-9),
    st.just(2.0),
    st.floats(min_value=25.0, max_value=1e6),
)


DTS = [0.0, 0.001, 0.1, 0.25, 1.0, 7.0]


@st.composite
def _scan_sequences(draw):
    n = draw(st.integers(min_value=10, max_value=200))
    start = draw(st.floats(min_value=-math.pi, max_value=0.0))
    # Up to a little more than a full turn, so that the first and last beams can coincide.
    span = draw(st.floats(min_value=1e-3, max_value=2 * math.pi + 0.2))
    step = span / (n - 1)
    angles = start + step * np.arange(n, dtype=np.float64)
    scans = []
    stamp = draw(st.floats(min_value=0.0, max_value=1e6))
    pose = np.array(
        [draw(st.floats(-50, 50)), draw(st.floats(-50, 50)), draw(st.floats(-10, 10))]
    )
    count = draw(st.integers(min_value=1, max_value=8))
    # Either noise, or a wall with a blob moving across it (so that objects and tracks form),
    # in both cases with invalid returns sprinkled in.
    structured = draw(st.booleans())
    wall = draw(st.floats(min_value=2.0, max_value=10.0))
    blob = draw(st.integers(min_value=0, max_value=n - 1))
    blob_step = draw(st.integers(min_value=-4, max_value=4))
    half = draw(st.integers(min_value=1, max_value=8))
    blob_range = draw(st.floats(min_value=0.3, max_value=wall - 0.5))
    # Mostly a steady rate and motion, with odd gaps (zero, tiny, long) now and then.
    dt = draw(st.sampled_from(DTS))
    motion = np.array(draw(st.sampled_from([(0, 0, 0), (0.05, 0.0, 0.01), (1.0, -0.5, 0.3)])))
    previous = None
    for k in range(count):
        if previous is not None and draw(st.booleans()):
            ranges = previous.copy()  # a repeated scan: duplicate points
        elif structured:
            ranges = np.full(n, wall)
            centre = blob + k * blob_step
            ranges[max(centre - half, 0) : max(centre + half + 1, 0)] = blob_range
            for i, value in draw(st.lists(st.tuples(st.integers(0, n - 1), _range), max_size=n // 4)):
                ranges[i] = value
        else:
            ranges = np.array(draw(st.lists(_range, min_size=n, max_size=n)), dtype=np.float64)
        previous = ranges
        stamp += dt if draw(st.integers(0, 4)) else draw(st.sampled_from(DTS))
        pose = pose + motion
        scans.append(
            Scan(ranges=ranges, angles=angles, stamp=stamp, range_min=draw(st.sampled_from([0.0, 0.05])),
                 range_max=draw(st.sampled_from([30.0, math.inf])), pose=pose.copy(), index=k)
        )
    return scans


def _assert_finite_objects(objects: list[DynamicObject]) -> None:
    for o in objects:
        assert o.points.ndim == 2 and o.points.shape[1] == 2 and len(o.points) >= 1
        assert np.all(np.isfinite(o.points))
        assert all(math.isfinite(v) for v in o.bbox)
        assert all(math.isfinite(v) for v in o.center)
        assert math.isfinite(o.stamp)
        if o.velocity is not None:
            assert all(math.isfinite(v) for v in o.velocity)
            assert math.isfinite(o.speed) and math.isfinite(o.speed_kmh)
        xmin, ymin, xmax, ymax = o.bbox
        assert np.all(o.points[:, 0] >= xmin) and np.all(o.points[:, 0] <= xmax)
        assert np.all(o.points[:, 1] >= ymin) and np.all(o.points[:, 1] <= ymax)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scans=_scan_sequences(), literal=st.booleans())
def test_random_valid_scans_never_raise_and_give_finite_output(scans, literal) -> None:
    d = Detector(DetectorConfig(mode="literal" if literal else "default"))
    for scan in scans:
        _assert_finite_objects(d.update(scan))
    for t in d.tracks():
        assert all(math.isfinite(v) for v in [*t["position"], *t["velocity"], t["speed"], t["speed_kmh"]])
    for _tid, pts in d.predictions(1.0, 0.25):
        assert pts.shape == (4, 2) and np.all(np.isfinite(pts))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    scans=_scan_sequences(),
    literal=st.booleans(),
    corruption=st.sampled_from(["pose", "stamp-back", "stamp-nan", "angles", "pose-length"]),
    where=st.integers(min_value=0, max_value=5),
)
def test_random_bad_scans_raise_only_dynslam_error(scans, literal, corruption, where) -> None:
    d = Detector(DetectorConfig(mode="literal" if literal else "default"))
    where = min(where, len(scans) - 1)
    for k, scan in enumerate(scans):
        pose = None
        if k == where:
            if corruption == "pose":
                pose = np.array([0.0, math.nan, 0.0])
            elif corruption == "pose-length":
                pose = np.zeros(4)
            elif corruption == "stamp-back":
                scan.stamp = scan.stamp - 10.0 if k else scan.stamp
                if k == 0:
                    continue  # nothing before it to go back from
            elif corruption == "stamp-nan":
                scan.stamp = math.nan
            elif corruption == "angles" and len(scan.angles) > 2:
                angles = scan.angles.copy()
                angles[1] += 10.0
                scan = Scan(ranges=scan.ranges, angles=angles, stamp=scan.stamp,
                            range_min=scan.range_min, range_max=scan.range_max,
                            pose=scan.pose, index=scan.index)
            with pytest.raises(DynslamError):
                d.update(scan, pose)
            continue
        # A refused scan leaves the detector as it was: the rest go through.
        _assert_finite_objects(d.update(scan, pose))


@pytest.mark.parametrize("field", ["lag", "continue_speed"])
def test_a_nan_parameter_is_an_error_naming_it(field):
    import math

    from dynslam import Detector, DetectorConfig, DynslamError

    with pytest.raises(DynslamError, match=rf"{field} = nan is not a finite number"):
        Detector(DetectorConfig(**{field: math.nan}))
    with pytest.raises(DynslamError, match=r"tracking\.gate = inf"):
        Detector(DetectorConfig(tracking=dataclasses.replace(DetectorConfig().tracking, gate=math.inf)))
