"""The robot's footprint: returns from the robot's own body dropped before detection and SLAM."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dynslam.cli import main
from dynslam.errors import DynslamError
from dynslam.eval.detections import load_detections
from dynslam.io.datasets import Footprint, Scan, open_dataset

# A corridor driven at 0.6 m/s by a robot whose mast stands 0.15-0.25 m behind the laser.
WORLD = """
name = "mast"
scans = 40
scan_interval = 0.1
[sensor]
path = [[-3.0, 0.0], [3.0, 0.0]]
speed = 0.6
body = [[-0.25, -0.05], [-0.15, -0.05], [-0.15, 0.05], [-0.25, 0.05]]
[[walls]]
points = [[-8.0, -1.5], [8.0, -1.5], [8.0, 1.5], [-8.0, 1.5]]
closed = true
"""
MAST = "-0.3,-0.1;-0.1,-0.1;-0.1,0.1;-0.3,0.1"


@pytest.fixture(scope="module")
def mast_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("mast")
    world = folder / "mast.toml"
    world.write_text(WORLD, encoding="utf-8")
    assert main(["sim", str(world), "--out", str(folder), "--quiet"]) == 0
    return next(folder.glob("mast*.clf"))



def test_the_mast_is_seen_and_the_footprint_drops_it(mast_log: Path) -> None:
    plain = list(open_dataset(mast_log))
    body = [int(np.count_nonzero(np.hypot(*s.points_local().T) < 0.3)) for s in plain]
    assert min(body) >= 3, "the simulated lidar sees its mast in every scan"
    dataset = open_dataset(mast_log, footprint=Footprint.parse(MAST))
    masked = list(dataset)
    assert all(np.count_nonzero(np.hypot(*s.points_local().T) < 0.3) == 0 for s in masked)
    assert dataset.stats.footprint_returns == sum(body)
    assert dataset.stats.invalid_returns == sum(s.invalid_count for s in plain) + sum(body)
    assert all(s.ranges.size == p.ranges.size for s, p in zip(masked, plain)), "beam indices kept"


def test_detect_and_slam_take_a_footprint(mast_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d.jsonl"
    assert main(["detect", str(mast_log), f"--footprint={MAST}", "--out", str(out), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["footprint_returns"] > 0
    assert main(["slam", str(mast_log), f"--footprint={MAST}", "--out", str(tmp_path / "p.txt"), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["footprint_returns"] > 0
    toml = tmp_path / "robot.toml"
    toml.write_text("[footprint]\npolygon = [[-0.3, -0.1], [-0.1, -0.1], [-0.1, 0.1], [-0.3, 0.1]]\n")
    assert main(["detect", str(mast_log), "--footprint", str(toml), "--out", str(out), "--quiet"]) == 0
    for d in load_detections(out):
        assert np.hypot(d.center[0] + 3.0 - 0.6 * 0.1 * d.scan, d.center[1]) > 0.4, d


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1,2;3,4", "at least 3 corners"),
        ("0,0;1,x;1,1", "corner 1 '1,x' is not 'x,y'"),
        ("0,0;1,1;2,2", "no area"),
        ("0,0;1,nan;1,1", "not finite"),
    ],
)
def test_bad_footprints_say_what_is_wrong(text: str, message: str) -> None:
    with pytest.raises(DynslamError, match=message):
        Footprint.parse(text)


def test_a_footprint_file_without_a_polygon_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[footprint]\ncorners = []\n")
    with pytest.raises(DynslamError, match="robot.toml: missing required field 'polygon'"):
        Footprint.parse(str(path))


def test_contains_is_the_even_odd_rule() -> None:
    fp = Footprint([[0, 0], [2, 0], [2, 2], [1, 1], [0, 2]])  # a notch at the top
    inside = fp.contains(np.array([[0.5, 0.5], [1.0, 1.5], [1.5, 1.2], [3.0, 0.5], [-0.1, 1.0]]))
    assert inside.tolist() == [True, False, True, False, False]
