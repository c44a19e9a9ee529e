"""Tests of the detection scoring harness (dynslam.eval.detections)."""

from __future__ import annotations

import copy
import json
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynslam.errors import LogFormatError
from dynslam.eval.detections import (
    Detection,
    Score,
    evaluate,
    load_detections,
    load_truth,
    score,
    write_detections,
)

# --- builders -----------------------------------------------------------------------------------


def mover(
    mover_id: int,
    x: float,
    y: float,
    *,
    speed: float = 1.0,
    hits: int = 10,
    centroid: tuple[float, float] | None | str = "pose",
) -> dict:
    """A mover state of one truth scan; by default moving, well seen, centroid at its pose."""
    return {
        "id": mover_id,
        "pose": [x, y, 0.0],
        "velocity": [speed, 0.0],
        "speed": speed,
        "hits": hits,
        "hit_centroid": [x, y] if centroid == "pose" else centroid,
    }


def truth_dict(scans: list[list[dict]], mover_ids: tuple[int, ...] = (0, 1, 2)) -> dict:
    """A truth document with one scan per entry of ``scans`` (each a list of mover states)."""
    return {
        "format": "dynslam-truth/1",
        "scenario": "unit",
        "seed": 7,
        "lidar": {"beams": 4, "fov": 6.283},
        "movers": [{"id": i, "kind": "person", "name": f"p{i}"} for i in mover_ids],
        "scans": [
            {
                "scan": k,
                "stamp": 0.1 * k,
                "pose": [0.0, 0.0, 0.0],
                "labels": [-2, -1, -3, states[0]["id"]] if states else [-2, -1, -1, -3],
                "movers": states,
            }
            for k, states in enumerate(scans)
        ],
    }


def write_truth(directory: Path, data: dict, name: str = "truth.json") -> Path:
    path = directory / name
    path.write_text(json.dumps(data))
    return path


def det(scan: int, x: float, y: float, **extra: object) -> dict:
    """A detection record centred on (x, y) with a 0.4 m box."""
    record = {
        "scan": scan,
        "stamp": 0.1 * scan,
        "center": [x, y],
        "bbox": [x - 0.2, y - 0.2, x + 0.2, y + 0.2],
        "points": 8,
        "track": None,
        "velocity": None,
    }
    record.update(extra)
    return record


def run(tmp_path: Path, scans: list[list[dict]], detections: list[dict], **kw: object) -> Score:
    """Write truth and detections to files and evaluate them, as a user would."""
    truth_path = write_truth(tmp_path, truth_dict(scans))
    det_path = tmp_path / "detections.jsonl"
    write_detections(det_path, detections)
    return evaluate(det_path, truth_path, **kw)


def counts(s: Score) -> tuple[int, int, int, int]:
    return (s.tp, s.fp, s.fn, s.ignored)


# --- the rule -----------------------------------------------------------------------------------


def test_perfect_detector_scores_one(tmp_path: Path) -> None:
    scans = [[mover(0, 1.0 + 0.1 * k, 2.0)] for k in range(5)]
    detections = [det(k, 1.0 + 0.1 * k, 2.0) for k in range(5)]
    s = run(tmp_path, scans, detections)
    # Scans 0 and 1 are not judged for recall, so their matches are ignored.
    assert counts(s) == (3, 0, 0, 2)
    assert (s.precision, s.recall, s.f1) == (1.0, 1.0, 1.0)
    assert (s.scans, s.scans_judged, s.fp_per_100_scans) == (5, 3, 0.0)
    assert [(r.scan, r.tp, r.fp, r.fn, r.ignored) for r in s.per_scan] == [
        (0, 0, 0, 0, 1),
        (1, 0, 0, 0, 1),
        (2, 1, 0, 0, 0),
        (3, 1, 0, 0, 0),
        (4, 1, 0, 0, 0),
    ]


def test_detection_on_nothing_is_false_positive(tmp_path: Path) -> None:
    scans = [[mover(0, 0.0, 0.0)] for _ in range(4)]
    detections = [det(k, 0.0, 0.0) for k in range(2, 4)] + [det(3, 5.0, 5.0)]
    s = run(tmp_path, scans, detections)
    assert counts(s) == (2, 1, 0, 0)
    assert s.precision == pytest.approx(2 / 3)
    assert s.recall == 1.0
    assert s.f1 == pytest.approx(0.8)
    assert s.fp_per_100_scans == pytest.approx(25.0)
    assert s.per_scan[3].fp == 1


def test_detection_on_standing_person_is_false_positive(tmp_path: Path) -> None:
    standing = mover(0, 1.0, 1.0, speed=0.1, hits=30)
    s = run(tmp_path, [[standing]] * 3, [det(2, 1.0, 1.0)])
    assert counts(s) == (0, 1, 0, 0)
    assert s.precision == 0.0
    # No counted mover: nothing could be missed.
    assert s.recall == 1.0
    assert s.f1 == 0.0


def test_speed_at_threshold_is_standing(tmp_path: Path) -> None:
    s = run(tmp_path, [[mover(0, 1.0, 1.0, speed=0.2)]] * 3, [det(2, 1.0, 1.0)])
    assert counts(s) == (0, 1, 0, 0)


def test_detection_on_barely_visible_mover_is_ignored(tmp_path: Path) -> None:
    faint = mover(0, 1.0, 1.0, hits=3, centroid=(1.1, 1.0))
    s = run(tmp_path, [[faint]] * 3, [det(2, 1.3, 1.0)])
    assert counts(s) == (0, 0, 0, 1)
    # Nothing judged at all: both figures fall back to 1.0.
    assert (s.precision, s.recall, s.f1) == (1.0, 1.0, 1.0)


def test_five_hits_are_counted_four_are_not(tmp_path: Path) -> None:
    scans = [[mover(0, 0.0, 0.0, hits=5), mover(1, 3.0, 0.0, hits=4)]] * 3
    s = run(tmp_path, scans, [det(2, 3.0, 0.0)])
    # The 5-hit mover is missed; the detection of the 4-hit one is ignored.
    assert counts(s) == (0, 0, 1, 1)


def test_detection_near_pose_of_unseen_mover_is_ignored(tmp_path: Path) -> None:
    hidden = mover(0, 1.0, 1.0, hits=0, centroid=None)
    s = run(tmp_path, [[hidden]] * 3, [det(2, 1.4, 1.0), det(2, 1.6, 1.0)])
    # 0.4 m from the pose is ignored, 0.6 m is on nothing.
    assert counts(s) == (0, 1, 0, 1)


def test_split_object_is_one_true_and_one_false_positive(tmp_path: Path) -> None:
    s = run(tmp_path, [[mover(0, 0.0, 0.0)]] * 3, [det(2, 0.3, 0.0), det(2, -0.1, 0.0)])
    assert counts(s) == (1, 1, 0, 0)
    assert s.precision == 0.5
    assert s.recall == 1.0


def test_match_radius_is_inclusive_and_configurable(tmp_path: Path) -> None:
    scans = [[mover(0, 0.0, 0.0)]] * 3
    assert counts(run(tmp_path, scans, [det(2, 0.5, 0.0)])) == (1, 0, 0, 0)
    assert counts(run(tmp_path, scans, [det(2, 0.5, 0.0)], match_radius=0.4)) == (0, 1, 1, 0)


def test_matching_is_nearest_first_over_the_scan(tmp_path: Path) -> None:
    # A at (0, 0) and B at (0.6, 0). Detection d1 (first in the file) is 0.25 m from A and
    # 0.35 m from B; d2 is 0.1 m from A and out of reach of B. Taking detections in file order,
    # each to its nearest mover, would give d1 -> A, leave d2 unmatched (a split, FP) and miss B.
    # Nearest first over all pairs takes d2 -> A (0.1 m), then d1 -> B (0.35 m).
    scans = [[mover(0, 0.0, 0.0), mover(1, 0.6, 0.0)]] * 3
    s = run(tmp_path, scans, [det(2, 0.25, 0.0), det(2, -0.1, 0.0)])
    assert counts(s) == (2, 0, 0, 0)
    assert (s.precision, s.recall) == (1.0, 1.0)


def test_scans_0_and_1_are_not_judged_for_recall(tmp_path: Path) -> None:
    scans = [[mover(0, 0.0, 0.0)] for _ in range(3)]
    # Mover missed in scan 0, detected in scan 1, plus a detection on nothing in scan 1;
    # missed again in scan 2.
    s = run(tmp_path, scans, [det(1, 0.0, 0.0), det(1, 4.0, 4.0)])
    assert counts(s) == (0, 1, 1, 1)
    assert [(r.tp, r.fp, r.fn, r.ignored) for r in s.per_scan] == [
        (0, 0, 0, 0),
        (0, 1, 0, 1),
        (0, 0, 1, 0),
    ]
    assert s.scans_judged == 1
    # With first_judged_scan=0 every scan counts.
    s = run(tmp_path, scans, [det(1, 0.0, 0.0)], first_judged_scan=0)
    assert counts(s) == (1, 0, 2, 0)
    assert s.scans_judged == 3


def test_no_detections_and_no_movers_is_perfect(tmp_path: Path) -> None:
    s = run(tmp_path, [[]] * 4, [])
    assert counts(s) == (0, 0, 0, 0)
    assert (s.precision, s.recall, s.f1, s.fp_per_100_scans) == (1.0, 1.0, 1.0, 0.0)


def test_no_detections_with_movers_has_zero_recall(tmp_path: Path) -> None:
    s = run(tmp_path, [[mover(0, 0.0, 0.0)]] * 4, [])
    assert counts(s) == (0, 0, 2, 0)
    assert (s.precision, s.recall, s.f1) == (1.0, 0.0, 0.0)


def test_score_accepts_detections_built_in_code(tmp_path: Path) -> None:
    truth = load_truth(write_truth(tmp_path, truth_dict([[mover(0, 0.0, 0.0)]] * 3)))
    built = Detection(scan=2, stamp=0.2, center=(0.0, 0.1), bbox=(0, 0, 0, 0), points=5)
    assert counts(score([built], truth)) == (1, 0, 0, 0)
    with pytest.raises(LogFormatError, match=r"^<detections>: scan 3 is not in truth \(0\.\.2\)"):
        score([Detection(scan=3, stamp=0.0, center=(0, 0), bbox=(0, 0, 0, 0), points=0)], truth)


def test_score_rejects_bad_parameters(tmp_path: Path) -> None:
    truth = load_truth(write_truth(tmp_path, truth_dict([[]])))
    for kw in ({"match_radius": 0.0}, {"min_speed": math.nan}, {"min_hits": -1}):
        with pytest.raises(ValueError):
            score([], truth, **kw)


# --- reports ------------------------------------------------------------------------------------


def test_to_dict_and_table(tmp_path: Path) -> None:
    s = run(tmp_path, [[mover(0, 0.0, 0.0)]] * 4, [det(2, 0.0, 0.0), det(3, 3.0, 3.0)])
    data = json.loads(json.dumps(s.to_dict()))
    assert data["tp"] == 1 and data["fp"] == 1 and data["fn"] == 1
    assert data["precision"] == 0.5 and data["recall"] == 0.5
    assert data["per_scan"][3] == {"scan": 3, "tp": 0, "fp": 1, "fn": 1, "ignored": 0, "matches": []}
    assert data["per_scan"][2]["matches"] == [[0, 0]]
    table = s.format_table()
    assert table.splitlines() == [
        "precision  0.500  (tp 1, fp 1)",
        "recall     0.500  (tp 1, fn 1)",
        "F1         0.500",
        "ignored    0 detections",
        "scans      4 (2 judged for recall), 25.00 FP per 100 scans",
    ]


# --- detections files ---------------------------------------------------------------------------


def test_empty_and_blank_files_hold_no_detections(tmp_path: Path) -> None:
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    assert load_detections(empty) == []
    blank = tmp_path / "blank.jsonl"
    blank.write_text("\n   \n\n")
    assert load_detections(blank) == []


def test_load_detections_reads_fields_and_lines(tmp_path: Path) -> None:
    path = tmp_path / "d.jsonl"
    path.write_text(
        "\n"
        + json.dumps(det(0, 1.0, 2.0, track=4, velocity=[0.5, -0.25], confidence=0.9))
        + "\n\n"
        + json.dumps(det(3, 1, 2))
        + "\n"
    )
    first, second = load_detections(path)
    assert first == Detection(
        scan=0,
        stamp=0.0,
        center=(1.0, 2.0),
        bbox=(0.8, 1.8, 1.2, 2.2),
        points=8,
        track=4,
        velocity=(0.5, -0.25),
    )
    assert (first.line, first.source) == (2, str(path))
    assert second.line == 4 and second.track is None and second.velocity is None
    assert isinstance(second.center[0], float)


def test_write_detections_round_trips_unrounded(tmp_path: Path) -> None:
    path = tmp_path / "d.jsonl"
    x = 0.1 + 0.2  # 0.30000000000000004: must survive unrounded
    built = Detection(scan=1, stamp=12.5, center=(x, -x), bbox=(0, -1, x, 0), points=3, track=2)
    write_detections(path, [built, det(2, 1.0, 1.0)])
    back = load_detections(path)
    assert back[0] == built and back[0].center[0] == x
    assert back[1].line == 2
    assert path.read_text().count("\n") == 2


@pytest.mark.parametrize(
    ("record", "expected"),
    [
        ({**det(0, 0, 0), "center": [math.nan, 0.0]}, "field center[0]: not a finite number"),
        ({**det(0, 0, 0), "centre": [0, 0]}, "field centre: not a detection field"),
        (det(0, 0, 0, points=-1), "field points: must be >= 0"),
    ],
)
def test_write_detections_validates_before_writing(
    tmp_path: Path, record: dict, expected: str
) -> None:
    path = tmp_path / "d.jsonl"
    with pytest.raises(LogFormatError) as info:
        write_detections(path, [det(0, 0, 0), record])
    assert str(info.value).startswith(f"{path}:2: {expected}")
    assert not path.exists()


GOOD = json.dumps(det(0, 0.0, 0.0))
NO_STAMP = {k: v for k, v in det(0, 0, 0).items() if k != "stamp"}


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ('{"scan": 0,', "not JSON"),
        ("[1, 2]", "expected an object, got array"),
        (json.dumps(NO_STAMP), "field stamp: missing"),
        (json.dumps(det(0, 0, 0, points="8")), "field points: expected an integer, got string"),
        (json.dumps(det(0, 0, 0, points=8.0)), "field points: expected an integer, got number"),
        (json.dumps(det(True, 0, 0)), "field scan: expected an integer, got boolean"),
        (json.dumps(det(-1, 0, 0)), "field scan: must be >= 0, got -1"),
        (json.dumps(det(0, 0, 0, center=[1.0])), "field center: expected 2 numbers, got 1"),
        (json.dumps(det(0, 0, 0, velocity="up")), "field velocity: expected an array, got string"),
        (json.dumps(det(0, 0, 0, track=1.5)), "field track: expected an integer, got number"),
        (json.dumps(det(0, 0, 0, stamp=math.inf)), "field stamp: not a finite number (inf)"),
        (json.dumps(det(0, 0, 0, velocity=[0, math.nan])), "field velocity[1]: not a finite"),
        (json.dumps(det(0, 0, 0, bbox=[1.0, 0.0, 0.5, 1.0])), "field bbox: xmin 1.0 > xmax 0.5"),
        (json.dumps(det(0, 0, 0, bbox=[0.0, 2.0, 1.0, 1.0])), "field bbox: ymin 2.0 > ymax 1.0"),
        (json.dumps(det(0, 0, 0, points=-3)), "field points: must be >= 0, got -3"),
    ],
)
def test_malformed_detection_line_names_file_line_and_field(
    tmp_path: Path, line: str, expected: str
) -> None:
    path = tmp_path / "bad.jsonl"
    # The bad record is on line 3, after a good line and a blank one.
    path.write_text(f"{GOOD}\n\n{line}\n{GOOD}\n")
    with pytest.raises(LogFormatError) as info:
        load_detections(path)
    assert str(info.value).startswith(f"{path}:3: {expected}")
    assert info.value.line == 3 and info.value.path == str(path)


def test_detection_line_that_is_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_bytes(GOOD.encode() + b"\n\xff\xfe\n")
    with pytest.raises(LogFormatError, match=r":2: not UTF-8"):
        load_detections(path)


def test_detection_scan_not_in_truth_names_detections_file_and_line(tmp_path: Path) -> None:
    truth_path = write_truth(tmp_path, truth_dict([[]] * 50))
    det_path = tmp_path / "d.jsonl"
    write_detections(det_path, [det(3, 0, 0), det(57, 0, 0)])
    with pytest.raises(LogFormatError) as info:
        evaluate(det_path, truth_path)
    assert str(info.value) == f"{det_path}:2: scan 57 is not in truth (0..49)"


# --- truth files --------------------------------------------------------------------------------


def five_scan_truth() -> dict:
    return truth_dict([[mover(0, 0.0, 0.0), mover(1, 2.0, 0.0)] for _ in range(5)])


def test_load_truth_keeps_everything(tmp_path: Path) -> None:
    truth = load_truth(write_truth(tmp_path, five_scan_truth()))
    assert (truth.scenario, truth.seed, truth.lidar) == ("unit", 7, {"beams": 4, "fov": 6.283})
    assert [m.name for m in truth.movers] == ["p0", "p1", "p2"]
    assert len(truth.scans) == 5
    scan = truth.scans[3]
    assert (scan.scan, scan.stamp, scan.labels) == (3, pytest.approx(0.3), (-2, -1, -3, 0))
    assert scan.movers[1].hit_centroid == (2.0, 0.0) and scan.movers[1].hits == 10


MISSING = object()


def changed(data: dict, path: tuple, value: object) -> dict:
    """A deep copy of ``data`` with the item at ``path`` set to ``value`` (or deleted: MISSING)."""
    data = copy.deepcopy(data)
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is MISSING:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        (("scans", 3, "movers", 0, "speed"), MISSING, "field scans[3].movers[0].speed: missing"),
        (("scans", 1, "labels"), MISSING, "field scans[1].labels: missing"),
        (("lidar",), MISSING, "field lidar: missing"),
        (("movers", 2, "kind"), MISSING, "field movers[2].kind: missing"),
        (("format",), MISSING, "field format: missing"),
        (
            ("format",),
            "dynslam-truth/2",
            "field format: expected 'dynslam-truth/1', got 'dynslam-truth/2'",
        ),
        (("seed",), "7", "field seed: expected an integer, got string"),
        (
            ("movers", 1, "kind"),
            "dog",
            "field movers[1].kind: expected 'person' or 'cart', got 'dog'",
        ),
        (
            ("scans", 2, "movers", 1, "hit_centroid"),
            [1.0, math.nan],
            "field scans[2].movers[1].hit_centroid[1]: not a finite number",
        ),
        (
            ("scans", 2, "movers", 1, "hits"),
            -1,
            "field scans[2].movers[1].hits: must be >= 0, got -1",
        ),
        (
            ("scans", 2, "movers", 1, "id"),
            9,
            "field scans[2].movers[1].id: 9 is not in the movers table",
        ),
        (
            ("scans", 2, "movers", 1, "id"),
            0,
            "field scans[2].movers[1].id: mover 0 appears twice",
        ),
        (
            ("scans", 4, "labels", 2),
            -4,
            "field scans[4].labels[2]: -4 is neither -3, -2, -1 nor a mover id",
        ),
        (
            ("scans", 4, "labels", 1),
            1.0,
            "field scans[4].labels[1]: expected an integer, got number",
        ),
        (
            ("scans", 4, "scan"),
            5,
            "field scans[4].scan: expected 4 (scans in order from 0), got 5",
        ),
        (
            ("scans", 0, "movers"),
            {},
            "field scans[0].movers: expected an array, got object",
        ),
    ],
)
def test_malformed_truth_names_the_field(
    tmp_path: Path, path: tuple, value: object, expected: str
) -> None:
    truth_path = write_truth(tmp_path, changed(five_scan_truth(), path, value))
    with pytest.raises(LogFormatError) as info:
        load_truth(truth_path)
    assert str(info.value).startswith(f"{truth_path}: {expected}")
    assert info.value.line is None


def test_truth_that_is_not_json_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "truth.json"
    path.write_text('{\n  "format": "dynslam-truth/1",\n  "scans": [,]\n}\n')
    with pytest.raises(LogFormatError, match=r"truth\.json:3: not JSON"):
        load_truth(path)


def test_truth_top_level_must_be_an_object(tmp_path: Path) -> None:
    path = tmp_path / "truth.json"
    path.write_text("[]")
    with pytest.raises(LogFormatError, match=r"truth\.json: expected an object, got array$"):
        load_truth(path)


# --- properties ---------------------------------------------------------------------------------

coordinate = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)
mover_state = st.fixed_dictionaries(
    {
        "x": coordinate,
        "y": coordinate,
        "speed": st.sampled_from([0.0, 0.1, 0.2, 0.21, 0.5, 1.5]),
        "hits": st.integers(min_value=0, max_value=9),
        "centroid": st.one_of(st.none(), st.tuples(coordinate, coordinate)),
    }
)
scene = st.lists(
    st.lists(mover_state, max_size=4),  # one list of mover states per scan
    min_size=1,
    max_size=6,
)


@settings(max_examples=150, deadline=None)
@given(scans=scene, data=st.data())
def test_score_properties(scans: list[list[dict]], data: st.DataObject) -> None:
    states = [
        [
            mover(i, m["x"], m["y"], speed=m["speed"], hits=m["hits"], centroid=m["centroid"])
            for i, m in enumerate(movers)
        ]
        for movers in scans
    ]
    detections = data.draw(
        st.lists(
            st.builds(
                lambda k, x, y: Detection(
                    scan=k, stamp=0.0, center=(x, y), bbox=(x, y, x, y), points=1
                ),
                st.integers(min_value=0, max_value=len(scans) - 1),
                coordinate,
                coordinate,
            ),
            max_size=12,
        )
    )
    with tempfile.TemporaryDirectory() as directory:
        truth = load_truth(write_truth(Path(directory), truth_dict(states, (0, 1, 2, 3))))
    s = score(detections, truth)

    for value in (s.precision, s.recall, s.f1):
        assert not math.isnan(value) and 0.0 <= value <= 1.0
    counted = sum(
        1
        for k, movers in enumerate(states)
        if k >= 2
        for m in movers
        if m["speed"] > 0.2 and m["hits"] >= 5 and m["hit_centroid"] is not None
    )
    assert s.tp + s.fn == counted
    # Every detection gets exactly one verdict.
    assert s.tp + s.fp + s.ignored == len(detections)
    assert s.tp <= len(detections)
    assert (s.tp, s.fp, s.fn, s.ignored) == tuple(
        sum(getattr(r, name) for r in s.per_scan) for name in ("tp", "fp", "fn", "ignored")
    )
    assert s.fp_per_100_scans == pytest.approx(100.0 * s.fp / len(states))


# --- tracking figures ---------------------------------------------------------------------------


def test_tracking_score_judges_each_track_against_the_walker_it_follows(tmp_path: Path) -> None:
    from dynslam.eval.detections import tracking_score

    # Two walkers at 1.0 m/s, 3 m apart. Track 1 follows walker 0 with speed 1.05 (5 % off) and
    # takes walker 1 for one scan (a swap); track 2 follows walker 1 at 1.3 m/s (30 % off).
    scans = [[mover(0, 1.0 + 0.1 * k, 0.0), mover(1, 1.0 + 0.1 * k, 3.0)] for k in range(8)]
    detections = []
    for k in range(8):
        detections.append(det(k, 1.0 + 0.1 * k, 0.0, track=1, velocity=[1.05, 0.0]))
        swapped = k == 5
        detections.append(det(k, 1.0 + 0.1 * k, 3.0, track=1 if swapped else 2,
                              velocity=[1.05 if swapped else 1.3, 0.0]))
    truth_path = write_truth(tmp_path, truth_dict(scans))
    truth = load_truth(truth_path)
    loaded = [Detection(scan=d["scan"], stamp=d["stamp"], center=tuple(d["center"]),
                        bbox=tuple(d["bbox"]), points=d["points"], track=d["track"],
                        velocity=tuple(d["velocity"])) for d in detections]
    t = tracking_score(loaded, truth, score(loaded, truth))
    assert t.tracks_with_speed == 2
    assert t.tracks_within_10_percent == 1
    assert t.worst_mean_speed_error == pytest.approx(0.3)
    # Walker 1: track 2, then 1 at scan 5, then 2 again; judged scans are 2..7.
    assert t.id_switches == 2
    assert t.swapped_samples == 1
