"""``dynslam export``: a run as a ROS 2 bag, read back with ``rosbags`` (counts, types, content)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from dynslam.cli import main
from dynslam.cli.export import write_run_bag
from dynslam.errors import DynslamError
from dynslam.io.datasets import Scan, open_dataset
from dynslam.io.mapfiles import crop_map
from dynslam.perception.occupancy import build_map

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
EXE = shutil.which("dynslam") or str(Path(sys.executable).with_name("dynslam"))
TYPES = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/dynslam/detections": "visualization_msgs/msg/MarkerArray",
    "/dynslam/tracks": "visualization_msgs/msg/MarkerArray",
}
ARROW, LINE_STRIP, TEXT, DELETEALL = 0, 4, 9, 3


def run(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([EXE, *argv], capture_output=True, text=True, timeout=300, check=False, cwd=cwd)


def read_bag(path: Path) -> tuple[dict[str, str], list[tuple[str, int, Any]]]:
    """Topic -> type, and every message (topic, bag time, message) in the order read."""
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as bag:
        types = {c.topic: c.msgtype for c in bag.connections}
        messages = [(c.topic, t, bag.deserialize(raw, c.msgtype)) for c, t, raw in bag.messages()]
    return types, messages


def yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


@pytest.fixture(scope="module")
def simrun(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder ``dynslam sim`` wrote: 16 scans of a sensor driving 3.3 m past a walker."""
    folder = tmp_path_factory.mktemp("run")
    done = run("sim", "moving-sensor", "--out", str(folder), "--quiet")
    assert done.returncode == 0, done.stderr
    return folder


def test_export_writes_an_mcap_that_reads_back(simrun: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    done = run("export", str(simrun), "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.splitlines()[-1])
    log = simrun / "moving-sensor.clf"
    scans = list(open_dataset(log))
    assert summary["log"] == str(log) and summary["scans"] == len(scans) == 16
    assert summary["bytes"] == out.stat().st_size

    types, messages = read_bag(out)
    assert types == TYPES
    counts = Counter(topic for topic, _t, _m in messages)
    assert counts == {"/scan": 16, "/tf": 16, "/dynslam/detections": 16, "/dynslam/tracks": 16, "/map": 1}
    assert summary["messages"] == dict(counts)
    times = [t for _topic, t, _m in messages]
    assert times == sorted(times)
    assert not list(tmp_path.glob(".*partial")), "the staging folder is left behind"
    # dynslam reads the lone .mcap back as a log: the same scans.
    again = list(open_dataset(out))
    assert [s.stamp for s in again] == pytest.approx([s.stamp for s in scans], abs=1e-6)
    for a, b in zip(scans, again):
        np.testing.assert_allclose(b.ranges, a.ranges, rtol=1e-6)

    laser = [m for topic, _t, m in messages if topic == "/scan"]
    tf = [m.transforms[0] for topic, _t, m in messages if topic == "/tf"]
    for scan, msg, transform in zip(scans, laser, tf):
        assert msg.header.frame_id == "laser"
        assert msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 == pytest.approx(scan.stamp, abs=1e-6)
        np.testing.assert_allclose(msg.ranges, scan.ranges.astype(np.float32))
        assert msg.angle_min == pytest.approx(scan.angles[0]) and msg.angle_max == pytest.approx(scan.angles[-1])
        # The tf is the scan's laser pose in the map frame.
        assert (transform.header.frame_id, transform.child_frame_id) == ("map", "laser")
        assert scan.pose is not None
        assert transform.transform.translation.x == pytest.approx(scan.pose[0])
        assert transform.transform.translation.y == pytest.approx(scan.pose[1])
        assert yaw(transform.transform.rotation) == pytest.approx(scan.pose[2])

    # The map is that of build_map without the movers, cut to the known cells, rows going up.
    (grid,) = [m for topic, _t, m in messages if topic == "/map"]
    assert (grid.info.height, grid.info.width) == tuple(summary["map_shape"])
    built, _stats = build_map(scans, [s.pose for s in scans])
    expected = crop_map(built)
    np.testing.assert_array_equal(grid.data.reshape(grid.info.height, grid.info.width), expected.classes)
    assert (grid.info.origin.position.x, grid.info.origin.position.y) == pytest.approx(expected.origin[:2])
    assert grid.info.resolution == pytest.approx(0.05)
    assert set(np.unique(grid.data).tolist()) == {-1, 0, 100}

    # Every marker message clears the scan before's first; one box per detected object.
    detections = [m for topic, _t, m in messages if topic == "/dynslam/detections"]
    tracks = [m for topic, _t, m in messages if topic == "/dynslam/tracks"]
    for msg in detections + tracks:
        assert msg.markers[0].action == DELETEALL
        assert all(k.pose.orientation.w == 1.0 for k in msg.markers)
    boxes = [k for m in detections for k in m.markers if k.ns == "boxes"]
    assert len(boxes) == summary["objects"] > 0
    assert all(k.type == LINE_STRIP and len(k.points) == 5 for k in boxes)
    detected = run("detect", str(log), "--out", str(tmp_path / "d.jsonl"), "--quiet")
    assert detected.returncode == 0, detected.stderr
    records = [json.loads(line) for line in (tmp_path / "d.jsonl").read_text().splitlines()]
    assert len(records) == len(boxes)
    first = min(records, key=lambda r: r["scan"])
    box = next(k for m in detections for k in m.markers if k.ns == "boxes")
    assert [box.points[0].x, box.points[0].y, box.points[2].x, box.points[2].y] == pytest.approx(first["bbox"])
    ids = {k.text.rstrip("?") for m in detections for k in m.markers if k.ns == "ids"}
    assert ids == {str(r["track"]) for r in records if r["track"] is not None}
    arrows = [k for m in tracks for k in m.markers if k.ns == "velocities"]
    assert arrows and all(k.type == ARROW and len(k.points) == 2 for k in arrows)
    labels = [k.text for m in tracks for k in m.markers if k.ns == "labels"]
    assert labels and all(text.startswith("track ") for text in labels)
    assert any(text.endswith(" m/s") for text in labels)


def test_export_folder_and_db3_read_back(simrun: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = simrun / "moving-sensor.clf"
    folder = tmp_path / "bag"
    assert main(["export", str(log), "--out", str(folder), "--no-map", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["storage"] == "sqlite3-folder" and summary["map_shape"] is None
    assert (folder / "metadata.yaml").is_file() and (folder / "bag.db3").is_file()
    types, messages = read_bag(folder)
    assert set(types) == set(TYPES) - {"/map"}
    # dynslam reads its own bag back: the same scans.
    original, again = list(open_dataset(log)), list(open_dataset(folder))
    assert [s.stamp for s in again] == pytest.approx([s.stamp for s in original], abs=1e-6)
    for a, b in zip(original, again):
        np.testing.assert_allclose(b.ranges, a.ranges, rtol=1e-6)

    db3 = tmp_path / "run.db3"
    assert main(["export", str(log), "--out", str(db3), "--quiet"]) == 0
    types, messages = read_bag(db3)
    assert types == TYPES and Counter(t for t, _s, _m in messages)["/scan"] == 16
    assert len(list(open_dataset(db3))) == 16, "a lone .db3 reads back too"


def test_export_refuses_before_the_work(simrun: Path, tmp_path: Path) -> None:
    log = simrun / "moving-sensor.clf"
    done = run("export", str(log), "--out", str(tmp_path / "run.bag"))
    assert done.returncode == 2
    assert "usage error" in done.stderr and "run.bag" in done.stderr and ".mcap" in done.stderr

    existing = tmp_path / "bag"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    done = run("export", str(log), "--out", str(existing))
    assert done.returncode == 2 and f"{existing}: exists already" in done.stderr
    assert [p.name for p in existing.iterdir()] == ["keep.txt"]

    mcap = tmp_path / "run.mcap"
    assert run("export", str(log), "--out", str(mcap), "--quiet").returncode == 0
    done = run("export", str(mcap), "--out", str(mcap))
    assert done.returncode == 2 and "refusing to overwrite an input" in done.stderr

    # A failure during the work leaves nothing: no bag, no staging folder.
    poses = tmp_path / "poses.txt"
    poses.write_text("1.0 0 0 0\n")
    done = run("export", str(log), "--poses", str(poses), "--out", str(tmp_path / "new.mcap"))
    assert done.returncode == 2 and f"{poses}: no pose for scan 0" in done.stderr
    assert not (tmp_path / "new.mcap").exists() and not list(tmp_path.glob(".*partial"))

    # Nor into a bag folder that is the input (over its own .db3).
    folder = tmp_path / "folder"
    assert main(["export", str(log), "--out", str(folder), "--no-map", "--quiet"]) == 0
    before = (folder / "folder.db3").read_bytes()
    done = run("export", str(folder), "--out", str(folder / "folder.db3"))
    assert done.returncode == 2 and "is inside the input" in done.stderr
    assert (folder / "folder.db3").read_bytes() == before

    done = run("export", str(tmp_path), "--out", str(tmp_path / "x.mcap"))
    assert done.returncode == 2 and "nor a run of 'dynslam sim'" in done.stderr


def scan(stamp: float, ranges: list[float], angles: list[float] | None = None) -> Scan:
    angles = angles if angles is not None else [0.1 * k for k in range(len(ranges))]
    return Scan(ranges=np.array(ranges), angles=np.array(angles), stamp=stamp, range_max=10.0, pose=np.zeros(3))


def test_write_run_bag_has_no_nan_and_names_bad_scans(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    scans = [scan(1.0, [1.0, float("nan"), 20.0]), scan(1.1, [1.0, 2.0, 3.0])]
    poses = [np.array([1.0, 2.0, 1.0]), np.array([1.5, 2.0, -2.5])]
    counts = write_run_bag(out, scans, poses, [])
    assert counts == {"/scan": 2, "/tf": 2, "/dynslam/detections": 2, "/dynslam/tracks": 2}
    _types, messages = read_bag(out)
    tf = [m.transforms[0].transform for topic, _t, m in messages if topic == "/tf"]
    assert [(t.translation.x, t.translation.y, yaw(t.rotation)) for t in tf] == [
        pytest.approx(tuple(p)) for p in poses
    ]
    first = next(m for topic, _t, m in messages if topic == "/scan")
    # REP 117: an unreadable beam is "no return" (+inf), never NaN; recorded values stay.
    assert first.ranges.tolist() == [1.0, math.inf, 20.0]
    assert first.scan_time == pytest.approx(0.1)

    uneven = [scan(1.0, [1.0, 2.0, 3.0], [0.0, 0.1, 0.3])]
    uneven[0].origin = "log.clf:7"
    with pytest.raises(DynslamError, match="log.clf:7: beams are not evenly spaced"):
        write_run_bag(tmp_path / "u.mcap", uneven, [np.zeros(3)], [])
    with pytest.raises(DynslamError, match="scan 0: pose is not 3 finite numbers"):
        write_run_bag(tmp_path / "p.mcap", scans[:1], [np.array([0.0, math.nan, 0.0])], [])
    with pytest.raises(DynslamError, match="before 1970"):
        write_run_bag(tmp_path / "t.mcap", [scan(-1.0, [1.0, 2.0])], [np.zeros(3)], [])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.mcap"]


@pytest.mark.skipif(not (DATA / "people-stationary-robot.bag").is_file(), reason="no shared data")
def test_export_a_real_bag(tmp_path: Path) -> None:
    out = tmp_path / "people.mcap"
    done = run("export", str(DATA / "people-stationary-robot.bag"), "--poses", "fixed", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.splitlines()[-1])
    _types, messages = read_bag(out)
    counts = Counter(topic for topic, _t, _m in messages)
    assert counts == {"/scan": 1265, "/tf": 1265, "/dynslam/detections": 1265, "/dynslam/tracks": 1265, "/map": 1}
    assert summary["tracks"] > 10
    boxes = sum(1 for topic, _t, m in messages if topic == "/dynslam/detections" for k in m.markers if k.ns == "boxes")
    assert boxes == summary["objects"]
