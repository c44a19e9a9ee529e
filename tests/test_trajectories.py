"""Trajectory files for evo (TUM, KITTI) and the base's poses (dynslam.eval.trajectories), and
``dynslam slam --format/--frame`` on a log that gives the laser's offset."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dynslam.cli import main
from dynslam.errors import DynslamError, LogFormatError
from dynslam.eval.trajectories import (
    base_poses,
    laser_offset,
    read_trajectory,
    write_trajectory,
)
from dynslam.geometry import between, compose
from dynslam.io.datasets import CarmenDataset, write_robotlaser1


def _random_trajectory(n: int = 50, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    stamps = 1_211.5 + np.cumsum(rng.uniform(0.05, 0.3, n))
    poses = np.column_stack([rng.normal(0, 20, n), rng.normal(0, 20, n), rng.uniform(-math.pi, math.pi, n)])
    return stamps, poses


def _evo_tum(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What evo's ``read_tum_trajectory_file`` does: '#' lines skipped, 8 columns split on
    spaces, quaternions xyzw rolled to wxyz."""
    rows = [l.split(" ") for l in path.read_text().splitlines() if l and not l.startswith("#")]
    mat = np.array(rows).astype(float)
    assert mat.shape[1] == 8
    return mat[:, 0], mat[:, 1:4], np.roll(mat[:, 4:], 1, axis=1)


def _evo_kitti(path: Path) -> np.ndarray:
    """What evo's ``read_kitti_poses_file`` does: 12 columns, each row the top of a 4x4 SE(3)."""
    mat = np.array([l.split(" ") for l in path.read_text().splitlines() if l]).astype(float)
    assert mat.shape[1] == 12
    return np.array([np.vstack([r.reshape(3, 4), [0, 0, 0, 1]]) for r in mat])


def test_tum_is_what_evo_reads(tmp_path: Path) -> None:
    stamps, poses = _random_trajectory()
    path = tmp_path / "t.tum"
    write_trajectory(path, stamps, poses, "tum")
    lines = path.read_text().splitlines()
    assert lines[0] == "# stamp x y z qx qy qz qw" and len(lines) == 1 + len(stamps)
    t, xyz, wxyz = _evo_tum(path)
    np.testing.assert_array_equal(t, stamps)
    np.testing.assert_array_equal(xyz[:, :2], poses[:, :2])
    assert (xyz[:, 2] == 0).all()
    np.testing.assert_allclose(np.linalg.norm(wxyz, axis=1), 1.0, atol=1e-12)
    # A rotation about +z by theta: w = cos(theta/2), z = sin(theta/2).
    yaw = 2 * np.arctan2(wxyz[:, 3], wxyz[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - poses[:, 2]))), 0.0, atol=1e-12)
    assert (wxyz[:, 1:3] == 0).all()
    back_t, back = read_trajectory(path, "tum")
    np.testing.assert_array_equal(back_t, stamps)
    np.testing.assert_allclose(back, poses, atol=1e-12)


def test_kitti_is_what_evo_reads(tmp_path: Path) -> None:
    stamps, poses = _random_trajectory()
    path = tmp_path / "t.kitti"
    write_trajectory(path, stamps, poses, "kitti")
    se3 = _evo_kitti(path)
    assert se3.shape == (len(poses), 4, 4)
    for m, (x, y, theta) in zip(se3, poses):
        r = m[:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(m[:3, 3], [x, y, 0.0])
        # The point 1 m ahead of the pose is where the planar pose puts it.
        ahead = m @ [1.0, 0.0, 0.0, 1.0]
        np.testing.assert_allclose(ahead[:2], [x + math.cos(theta), y + math.sin(theta)], atol=1e-9)
    back_t, back = read_trajectory(path, "kitti")
    np.testing.assert_array_equal(back_t, np.arange(len(poses)))
    np.testing.assert_allclose(back, poses, atol=1e-12)


def test_poses_format_and_streams(tmp_path: Path) -> None:
    from dynslam.eval.slam import read_poses

    stamps, poses = _random_trajectory(5)
    write_trajectory(tmp_path / "p.txt", stamps, poses, "poses")
    t, p = read_poses(tmp_path / "p.txt")  # dynslam's own reader takes it
    np.testing.assert_array_equal(t, stamps)
    np.testing.assert_array_equal(p, poses)
    buf = io.StringIO()
    write_trajectory(buf, stamps, poses, "tum")
    assert buf.getvalue() == _tum_text(tmp_path, stamps, poses)
    with pytest.raises(DynslamError, match="trajectory format 'g2o' is not one of poses, tum, kitti"):
        write_trajectory(buf, stamps, poses, "g2o")
    with pytest.raises(DynslamError, match="finite"):
        write_trajectory(buf, stamps, np.full_like(poses, np.nan), "tum")
    (tmp_path / "bad.tum").write_text("1 2 3\n")
    with pytest.raises(LogFormatError, match=r"bad\.tum:1: expected 8 numbers \(tum\), got 3"):
        read_trajectory(tmp_path / "bad.tum", "tum")
    (tmp_path / "tilted.tum").write_text("1 0 0 0 0.5 0 0 0.866\n")
    with pytest.raises(LogFormatError, match=r"tilted\.tum:1: not a planar pose"):
        read_trajectory(tmp_path / "tilted.tum", "tum")


def _tum_text(tmp_path: Path, stamps: np.ndarray, poses: np.ndarray) -> str:
    write_trajectory(tmp_path / "ref.tum", stamps, poses, "tum")
    return (tmp_path / "ref.tum").read_text()


class _S:
    def __init__(self, pose, odometry, origin: str = "") -> None:
        self.pose, self.odometry, self.origin = pose, odometry, origin


def test_laser_offset_and_base_poses() -> None:
    _, bases = _random_trajectory(30, seed=3)
    mount = np.array([0.85, 0.235, 0.7348])  # the moving bag's base_link -> left_laser
    lasers = np.array([compose(b, mount) for b in bases])
    found = laser_offset(_S(l, b) for l, b in zip(lasers, bases))
    np.testing.assert_allclose(found, mount, atol=1e-12)
    np.testing.assert_allclose(base_poses(lasers, found), bases, atol=1e-9)
    np.testing.assert_allclose(compose(mount, between(mount, np.zeros(3))), 0.0, atol=1e-15)
    # Scans without both poses are passed over; none with both is an error.
    assert laser_offset([_S(None, bases[0]), _S(lasers[1], bases[1])]) == pytest.approx(mount)
    with pytest.raises(DynslamError, match="gives no laser offset"):
        laser_offset([_S(lasers[0], None)])
    # Raw odometry beside corrected poses (FLASER logs) gives no fixed offset.
    drifting = [_S(l, b + [0.1 * k, 0.0, 0.0], f"log:{k}") for k, (l, b) in enumerate(zip(lasers, bases))]
    with pytest.raises(DynslamError, match=r"log:1: the laser's offset from the robot is .* but .* at log:0"):
        laser_offset(drifting)


@pytest.fixture(scope="module")
def offset_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray, np.ndarray]:
    """A simulated ROBOTLASER1 log whose robot poses sit 0.3 m behind and 0.1 m right of the
    laser, turned by -10 degrees; with the true laser poses and the scans' stamps."""
    folder = tmp_path_factory.mktemp("offset")
    assert main(["sim", "moving-sensor", "--out", str(folder), "--quiet"]) == 0
    mount = np.array([0.3, 0.1, math.radians(10.0)])
    scans = list(CarmenDataset(folder / "moving-sensor.clf"))
    lasers = np.array([s.pose for s in scans])
    for s in scans:
        s.odometry = compose(s.pose, between(mount, np.zeros(3)))
    log = folder / "offset.log"
    write_robotlaser1(log, scans)
    return log, mount, lasers


def _slam(*argv: str) -> tuple[int, dict, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(["slam", *argv, "--quiet"])
    lines = (out.getvalue() or err.getvalue()).strip().splitlines()
    summary = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}
    return status, summary, err.getvalue()


def test_slam_writes_the_base_in_tum(offset_log, tmp_path: Path) -> None:
    log, mount, lasers = offset_log
    out = tmp_path / "base.tum"
    status, summary, err = _slam(str(log), "--no-log-poses", "--format", "tum", "--frame", "base", "--out", str(out))
    assert status == 0, err
    assert summary["format"] == "tum" and summary["frame"] == "base"
    np.testing.assert_allclose(summary["laser_offset"], mount, atol=1e-6)
    stamps, xyz, wxyz = _evo_tum(out)
    assert len(stamps) == len(lasers)
    yaw = 2 * np.arctan2(wxyz[:, 3], wxyz[:, 0])
    expected = base_poses(lasers, mount)
    # SLAM's error on this log is about a centimetre; the base is 0.32 m from the laser.
    assert np.abs(xyz[:, :2] - expected[:, :2]).max() < 0.05
    assert np.abs(np.angle(np.exp(1j * (yaw - expected[:, 2])))).max() < math.radians(1.0)
    assert np.hypot(*(xyz[0, :2] - lasers[0, :2])) == pytest.approx(math.hypot(0.3, 0.1), abs=1e-6)
    # The laser frame (the default) in KITTI rows.
    status, summary, err = _slam(str(log), "--no-log-poses", "--format", "kitti", "--out", str(tmp_path / "l.kitti"))
    assert status == 0, err
    se3 = _evo_kitti(tmp_path / "l.kitti")
    assert np.abs(se3[:, :2, 3] - lasers[:, :2]).max() < 0.05
    # With the log's poses SLAM's own scans give the offset.
    status, summary, err = _slam(str(log), "--frame", "base", "--out", str(tmp_path / "b.txt"))
    assert status == 0, err
    np.testing.assert_allclose(summary["laser_offset"], mount, atol=1e-6)


def test_frame_base_needs_an_offset(tmp_path: Path) -> None:
    assert main(["sim", "stationary-walker", "--out", str(tmp_path), "--quiet"]) == 0
    log = tmp_path / "stationary-walker.clf"
    # A simulated log's robot pose is its laser pose: offset zero, poses unchanged.
    status, summary, err = _slam(str(log), "--frame", "base", "--out", str(tmp_path / "b.txt"))
    assert status == 0, err
    assert summary["laser_offset"] == [0.0, 0.0, 0.0]
    status, summary, err = _slam(
        str(log), "--frame", "base", "--laser-offset", "0.2,0,90", "--out", str(tmp_path / "c.txt")
    )
    assert status == 0, err
    np.testing.assert_allclose(summary["laser_offset"], [0.2, 0.0, math.pi / 2], atol=1e-6)
    status, _, err = _slam(str(log), "--laser-offset", "0.2,0,90", "--out", str(tmp_path / "d.txt"))
    assert status == 2 and "usage error: --laser-offset: only with --frame base" in err


DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.mark.skipif(not (DATA / "people-stationary-robot.bag").is_file(), reason="no shared data")
def test_frame_base_on_a_log_without_odometry_fails_before_the_work(tmp_path: Path) -> None:
    bag = DATA / "people-stationary-robot.bag"
    status, _, err = _slam(str(bag), "--frame", "base", "--out", str(tmp_path / "b.tum"))
    assert status == 2
    assert f"dynslam: error: {bag}: --frame base: the log gives no laser offset" in err
    assert "--laser-offset X,Y,YAW" in err
    assert not (tmp_path / "b.tum").exists()
