"""Labels in each scan's sensor frame (hand labels clicked on the scan) score like global ones."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dynslam.cli import main
from dynslam.errors import DynslamError
from dynslam.eval.detections import evaluate, in_frame_of, load_truth


def _to_sensor(truth: dict) -> dict:
    """The truth with every mover state in its scan's laser frame."""
    out = json.loads(json.dumps(truth))
    out["frame"] = "sensor"
    for scan in out["scans"]:
        x, y, th = scan["pose"]
        c, s = math.cos(th), math.sin(th)

        def local(p):
            dx, dy = p[0] - x, p[1] - y
            return [c * dx + s * dy, -s * dx + c * dy]

        for m in scan["movers"]:
            m["pose"] = [*local(m["pose"][:2]), m["pose"][2] - th]
            vx, vy = m["velocity"]
            m["velocity"] = [c * vx + s * vy, -s * vx + c * vy]
            if m.get("hit_centroid") is not None:
                m["hit_centroid"] = local(m["hit_centroid"])
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sensor-frame")
    assert main(["sim", "moving-sensor", "--out", str(folder), "--seed", "2", "--quiet"]) == 0
    log = folder / "moving-sensor.clf"
    assert main(["detect", str(log), "--out", str(folder / "d.jsonl"), "--poses-out", str(folder / "used.poses"), "--quiet"]) == 0
    truth = json.loads((folder / "moving-sensor.truth.json").read_text())
    (folder / "sensor.truth.json").write_text(json.dumps(_to_sensor(truth)))
    return folder


def test_sensor_frame_labels_score_as_the_global_ones(run: Path) -> None:
    global_score = evaluate(run / "d.jsonl", run / "moving-sensor.truth.json")
    sensor_score = evaluate(run / "d.jsonl", run / "sensor.truth.json")
    assert global_score.tp > 0
    assert (sensor_score.tp, sensor_score.fp, sensor_score.fn) == (global_score.tp, global_score.fp, global_score.fn)
    carried = in_frame_of(load_truth(run / "sensor.truth.json"))
    original = load_truth(run / "moving-sensor.truth.json")
    for a, b in zip(carried.scans, original.scans):
        for ma, mb in zip(a.movers, b.movers):
            np.testing.assert_allclose(ma.pose[:2], mb.pose[:2], atol=1e-9)


def test_eval_takes_the_poses_the_detector_used(run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["eval", str(run / "d.jsonl"), str(run / "sensor.truth.json"), "--json"]
    assert main([*args, "--poses", str(run / "used.poses")]) == 0
    with_poses = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert main(args) == 0
    own = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert with_poses["tp"] == own["tp"] > 0
    # Poses from another log do not fit: the error names the file.
    short = run / "short.poses"
    short.write_text("".join(run.joinpath("used.poses").read_text().splitlines(keepends=True)[:5]))
    assert main([*args, "--poses", str(short)]) == 2
    assert "short.poses" in capsys.readouterr().err


def test_a_global_truth_refuses_poses_and_a_bad_frame_is_named(run: Path, tmp_path: Path) -> None:
    with pytest.raises(DynslamError, match="global frame"):
        evaluate(run / "d.jsonl", run / "moving-sensor.truth.json", poses=[[0, 0, 0]] * 16)
    bad = json.loads((run / "sensor.truth.json").read_text())
    bad["frame"] = "laser"
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(DynslamError, match="frame"):
        load_truth(tmp_path / "bad.json")
