"""Detection on real recordings: the key figures of benches/detection_real.py, bounded so that
they cannot get worse unnoticed (the figures themselves are in benches/README.md)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.datasets import open_dataset, read_person_labels, unpacked_bag
from dynslam.perception.persistence import PosedPoints, persistent_places, structure_cells, structure_coverage

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
MOVING = DATA / "people-moving-robot.bag.zip"
FR079 = DATA / "fr079-corrected.log.gz"

needs_data = pytest.mark.skipif(not MOVING.exists() or not FR079.exists(), reason="real logs not beside the repo")


def _bench():
    spec = importlib.util.spec_from_file_location("detection_real", ROOT / "benches" / "detection_real.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules["detection_real"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


# Objects on static structure per 100 scans and recall, with the log's poses: before the
# noise-aware free-space test 201 and 0.73; at 52a7bfa 18.6 and 0.77; with the 3 s lag 1.7 and
# 0.76; with blind beams and the near face holding a place 0.7 and 0.76. With SLAM's poses: 3.7
# (recall 0.75) before the blocked sectors' beams were taken for blind and the near face of what
# stays held its place; 1.7 (recall 0.75) after.
@needs_data
@pytest.mark.parametrize(("poses", "most_static_per_100", "least_recall"), [("log", 1.2, 0.74), ("slam", 2.0, 0.73)])
def test_moving_robot_bag_few_objects_on_structure_and_people_found(tmp_path, poses, most_static_per_100, least_recall):
    row = _bench().run_detection(MOVING.name, poses, [], tmp_path, [])
    assert row.scans == 873
    assert 100 * row.static / row.scans <= most_static_per_100, row
    assert row.recall is not None and row.recall >= least_recall, row


@needs_data
def test_the_moving_bags_blocked_sectors_are_blind():
    from dynslam.perception.detection import Detector, DetectorConfig

    detector = Detector(DetectorConfig(lag=0.0))
    blind = []
    for scan in open_dataset(MOVING):
        detector.update(scan)
        blind.append(detector.blind_beams)
    # Beams 0-51, 587-666 and 765-767 of 768 read 0, inf or NaN in all 873 scans (the
    # wheelchair's body); none is blind before the 30 s watch (225 scans at 7.5 Hz) is over, and
    # after it a beam is blind until its first return.
    assert blind[-1] == 135
    assert blind[200] == 0 and 135 <= blind[240] <= 140
    assert all(a >= b for a, b in zip(blind[240:], blind[241:]))


STATIONARY = DATA / "people-stationary-robot.bag"


@pytest.mark.skipif(not STATIONARY.exists(), reason="real logs not beside the repo")
def test_stationary_robot_bag_against_its_background_truth(tmp_path):
    row = _bench().run_detection(STATIONARY.name, "fixed", [], tmp_path, [])
    # 0.71 before a walker's own earlier steps stopped vetoing open-space evidence; 0.90 at 52a7bfa,
    # 0.89 with the 3 s lag (static 1.7 -> 0.8).
    assert row.f1 is not None and row.f1 >= 0.92, row
    assert 100 * row.static / row.scans <= 2, row


@needs_data
def test_fr079_with_its_poses_reports_little_structure(tmp_path):
    row = _bench().run_detection(FR079.name, "log", [], tmp_path, [])
    # Before: 47.6 per 100 scans; nobody walks in FR079 often, so most objects there are false.
    # 3.9 at 52a7bfa, 1.9 with the 3 s lag.
    assert 100 * row.static / row.scans <= 3, row


CSAIL = DATA / "csail-robotlaser1.log"


@pytest.mark.skipif(not CSAIL.exists(), reason="real logs not beside the repo")
def test_csail_with_slam_poses_gives_pose_breaks_not_objects(tmp_path):
    # Without odometry SLAM loses CSAIL's 0.64 s gaps in a fifth of its scans; each wrong match
    # showed walls as movers: 72.4 objects per 100 scans, 5.5 on structure (log poses: 7.0, 0.3).
    # Scans that disagree with the one before on the pose now report nothing: 6.9 and 0.6.
    row = _bench().run_detection(CSAIL.name, "slam", ["--no-log-poses"], tmp_path, [])
    assert row.scans == 686
    assert 100 * row.static / row.scans <= 2, row
    assert 100 * row.objects / row.scans <= 15, row


@needs_data
def test_person_labels_of_the_moving_bag_lie_on_returns():
    labels = read_person_labels(MOVING)
    assert len(labels) == 153
    assert all(np.isfinite([lab.x, lab.y]).all() for lab in labels)
    assert [lab.stamp for lab in labels] == sorted(lab.stamp for lab in labels)
    scans = list(open_dataset(MOVING))
    assert len(scans) == 873 and scans[0].pose is not None


def test_a_zip_that_is_not_a_bag_is_an_error_naming_it(tmp_path, monkeypatch):
    monkeypatch.setenv("DYNSLAM_CACHE", str(tmp_path / "cache"))
    bad = tmp_path / "broken.bag.zip"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(LogFormatError, match="broken.bag.zip"):
        unpacked_bag(bad)
    empty = tmp_path / "empty.bag.zip"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("readme.txt", "no bag here")
    with pytest.raises(LogFormatError, match="expected one .bag in the zip, found none"):
        open_dataset(empty).__iter__().__next__()
    assert not (tmp_path / "cache").exists() or not list((tmp_path / "cache").rglob("*.part"))


def test_a_zipped_bag_unpacks_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DYNSLAM_CACHE", str(tmp_path / "cache"))
    archive = tmp_path / "one.bag.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("folder/one.bag", b"#ROSBAG V2.0\n" + b"\0" * 100)
    first = unpacked_bag(archive)
    assert first.name == "one.bag" and first.read_bytes().startswith(b"#ROSBAG")
    mtime = first.stat().st_mtime_ns
    assert unpacked_bag(archive) == first and first.stat().st_mtime_ns == mtime
    with pytest.raises(DynslamError):
        list(open_dataset(archive))  # a bag header and nothing else: the reader says so


class _Scan:
    def __init__(self, stamp: float, points: np.ndarray) -> None:
        self.stamp = stamp
        self._points = points

    def points_global(self, pose: np.ndarray) -> np.ndarray:
        c, s = np.cos(pose[2]), np.sin(pose[2])
        return self._points @ np.array([[c, s], [-s, c]]) + pose[:2]


def _log(n: int = 100, dt: float = 0.1):
    """A wall along y = 2 seen every scan and a walker crossing x = 0..10 at 1 m/s along y = 0."""
    rng = np.random.default_rng(0)
    scans = []
    for k in range(n):
        wall = np.c_[np.linspace(-1, 11, 120), 2.0 + rng.normal(0, 0.02, 120)]
        walker = np.array([[k * dt * 1.0, 0.0], [k * dt * 1.0 + 0.1, 0.05]])
        scans.append(_Scan(k * dt, np.vstack([wall, walker])))
    return scans, [np.zeros(3)] * n


def test_persistence_tells_a_wall_from_a_walker():
    scans, poses = _log()
    log = PosedPoints.from_scans(scans, poses)
    places = np.array([[5.0, 2.0], [5.0, 0.0], [20.0, 20.0]])
    stamps = np.array([5.0, 5.0, 5.0])
    assert persistent_places(log, places, stamps).tolist() == [True, False, False]
    with pytest.raises(ValueError):
        persistent_places(log, places, stamps[:2])


def test_structure_cells_and_their_coverage():
    scans, poses = _log()
    log = PosedPoints.from_scans(scans, poses)
    cells = structure_cells(log, 0.1, min_scans=10)
    assert cells and all(cy in (19, 20) for _cx, cy in cells), "the wall, not the walker's trail"
    origin = (-2.0, -1.0)
    grid = np.zeros((40, 150), dtype=bool)
    assert structure_coverage(cells, grid, origin, 0.1) == 0.0
    grid[30, :] = True  # row 30 is y in [2.0, 2.1)
    assert structure_coverage(cells, grid, origin, 0.1) == 1.0
    grid[30, :70] = False
    assert 0.3 < structure_coverage(cells, grid, origin, 0.1) < 0.7


def test_detect_writes_the_poses_it_used(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "dynslam.cli", "sim", "static-scene", "--out", str(tmp_path), "--quiet"],
        capture_output=True, text=True, check=True,
    )
    log = next(tmp_path.glob("static-scene*.clf"))
    poses = tmp_path / "used.poses"
    subprocess.run(
        [sys.executable, "-m", "dynslam.cli", "detect", str(log), "--out", str(tmp_path / "d.jsonl"),
         "--poses-out", str(poses), "--quiet"],
        capture_output=True, text=True, check=True,
    )
    lines = [line for line in poses.read_text().splitlines() if not line.startswith("#")]
    scans = list(open_dataset(log))
    assert len(lines) == len(scans)
    first = [float(v) for v in lines[0].split()]
    assert first[0] == scans[0].stamp and np.allclose(first[1:], scans[0].pose)
    assert out.returncode == 0
