"""``dynslam slam`` and ``dynslam detect --poses slam`` on simulated and hand-made logs.

Measured figures (seed 0, ``--no-log-poses``, ATE aligned on the first pose):

- moving-sensor (16 scans): ATE rmse 0.0036 m, max 0.0069 m;
- busy-hall (150 scans, five walkers, a cart and a standing person): ATE rmse 0.0022 m,
  max 0.0044 m;
- ``detect --poses slam`` on busy-hall, detections moved into the world frame: precision 1.000,
  recall 0.982 (tp 277, fp 0, fn 5) — the same as with the exact log poses.

The bounds below are 0.02 m rmse / 0.05 m max: more than 5x the measured error (room for
platform differences in floating point), yet well under one 0.05 m map cell, so a broken matcher
or an ignored motion model (errors of decimetres) fails them.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dynslam.cli import main
from dynslam.eval.detections import evaluate
from dynslam.eval.slam import absolute_trajectory_error, read_poses
from dynslam.io.mapfiles import read_ieee1873, read_ros_map


@pytest.fixture(scope="module")
def simdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    for name in ("moving-sensor", "busy-hall"):
        assert main(["sim", name, "--out", str(out), "--quiet"]) == 0
    return out


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict | None, str]:
    capsys.readouterr()
    status = main(list(args))
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    summary = json.loads(lines[-1]) if status == 0 and lines else None
    return status, summary, captured.err


def _truth_poses(path: Path) -> np.ndarray:
    truth = json.loads(path.read_text())
    return np.array([s["pose"] for s in truth["scans"]], dtype=np.float64)


@pytest.fixture(scope="module")
def slam_runs(simdir: Path) -> dict[str, tuple[int, dict, Path]]:
    """``dynslam slam`` on both scenarios with a map; (status, summary, output folder)."""
    runs = {}
    for name in ("moving-sensor", "busy-hall"):
        out = simdir / f"slam-{name}"
        out.mkdir()
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            status = main([
                "slam", str(simdir / f"{name}.clf"), "--out", str(out / "poses.txt"),
                "--no-log-poses", "--map", str(out / "map"), "--map-formats", "ros,png,ieee1873", "--quiet",
            ])
        runs[name] = (status, json.loads(buf.getvalue().strip().splitlines()[-1]), out)
    return runs


@pytest.mark.parametrize("name,scans", [("moving-sensor", 16), ("busy-hall", 150)])
def test_slam_poses_and_ate(simdir: Path, slam_runs: dict, name: str, scans: int) -> None:
    status, summary, out = slam_runs[name]
    assert status == 0
    assert summary["scans"] == scans and summary["skipped"] == 0
    assert 1 <= summary["keyframes"] <= scans and summary["loop_closures"] >= 0
    assert summary["seconds"] > 0 and summary["realtime_factor"] > 1.0
    stamps, poses = read_poses(out / "poses.txt")
    lines = [l for l in (out / "poses.txt").read_text().splitlines() if not l.startswith("#")]
    assert len(lines) == len(stamps) == scans
    truth = _truth_poses(simdir / f"{name}.truth.json")
    # Anchored at the log's first pose (the simulated log's is the true one).
    np.testing.assert_allclose(poses[0], truth[0], atol=1e-9)
    ate = absolute_trajectory_error(poses, truth, align="first")
    print(f"{name}: ATE rmse {ate.rmse:.4f} m, max {ate.max:.4f} m, heading {ate.rotational_rmse_deg:.3f} deg")
    assert ate.rmse < 0.02 and ate.max < 0.05
    assert ate.rotational_rmse_deg < 0.5


@pytest.mark.parametrize("name", ["moving-sensor", "busy-hall"])
def test_slam_map_files(slam_runs: dict, name: str) -> None:
    status, summary, out = slam_runs[name]
    assert status == 0
    for suffix in (".pgm", ".yaml", ".xml", ".png"):
        assert (out / f"map{suffix}").is_file()
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ros = read_ros_map(out / "map.yaml")
    ieee = read_ieee1873(out / "map.xml")
    assert list(ros.classes.shape) == summary["map"]["shape"]
    assert ieee.as_arrays().classes.shape == ros.classes.shape
    assert (ros.classes == 100).sum() > 100 and (ros.classes == 0).sum() > 1000
    assert summary["map"]["excluded_beams"] > 0  # the walker(s) were left out


def test_slam_with_log_odometry(simdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, summary, err = _run(
        capsys, "slam", str(simdir / "moving-sensor.clf"), "--out", str(tmp_path / "p.txt"), "--quiet"
    )
    assert status == 0, err
    assert err == ""  # --quiet: no progress bar, no warning
    _, poses = read_poses(tmp_path / "p.txt")
    truth = _truth_poses(simdir / "moving-sensor.truth.json")
    assert absolute_trajectory_error(poses, truth, align="first").rmse < 0.02


def test_detect_on_slam_poses(simdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    det = tmp_path / "det.jsonl"
    status, summary, err = _run(
        capsys, "detect", str(simdir / "busy-hall.clf"), "--poses", "slam", "--no-log-poses",
        "--out", str(det), "--quiet",
    )
    assert status == 0, err
    assert summary["scans"] == 150 and summary["objects"] > 0
    # SLAM's frame is anchored at the log's first pose: the detections are in the truth's frame.
    result = evaluate(det, simdir / "busy-hall.truth.json")
    print(f"busy-hall detect --poses slam: precision {result.precision:.3f} recall {result.recall:.3f}")
    assert result.precision >= 0.95 and result.recall >= 0.9


# ------------------------------------------------------------------------------------------
# Hand-made logs

def _laser_lines(simdir: Path, n: int) -> list[str]:
    lines = [l for l in (simdir / "moving-sensor.clf").read_text().splitlines() if l.startswith("ROBOTLASER1")]
    return lines[:n]


def _set_stamp(line: str, stamp: float) -> str:
    fields = line.split()
    fields[-3] = repr(stamp)  # ... timestamp hostname logger_timestamp
    fields[-1] = repr(stamp)
    return " ".join(fields)


def test_malformed_log_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "bad.clf"
    log.write_text("ROBOTLASER1 0 -1.5 3.0 0.5 30 0.01 0 7 1 1 oops 1 1 1 1 0\n")
    status, _, err = _run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--quiet")
    assert status == 2
    assert f"{log}:1" in err
    assert not (tmp_path / "p.txt").exists()


def test_time_jump_backwards_skipped_with_warning(
    simdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = _laser_lines(simdir, 6)
    stamps = [float(l.split()[-3]) for l in lines]
    lines[3] = _set_stamp(lines[3], stamps[1] - 0.5)  # scan 3 jumps back before scan 1
    log = tmp_path / "back.clf"
    log.write_text("\n".join(lines) + "\n")
    status, summary, err = _run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--no-log-poses", "--quiet")
    assert status == 0, err
    assert "warning: 1 scans skipped" in err and f"{log}:" in err
    assert summary["scans"] == 5 and summary["skipped"] == 1
    got, _ = read_poses(tmp_path / "p.txt")
    assert got.tolist() == [s for i, s in enumerate(stamps) if i != 3]


def test_zero_beam_scan_is_an_error(simdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = _laser_lines(simdir, 3)
    f = lines[1].split()
    n = int(f[8])
    # num_readings 0, no ranges; the remissions and the rest unchanged.
    lines[1] = " ".join(f[:8] + ["0"] + f[9 + n:])
    log = tmp_path / "zero.clf"
    log.write_text("\n".join(lines) + "\n")
    status, _, err = _run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--no-log-poses", "--quiet")
    assert status == 2
    assert f"{log}:2" in err
    assert not (tmp_path / "p.txt").exists()


@pytest.mark.parametrize("no_log_poses", [False, True])
def test_nan_pose_is_an_error(
    simdir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], no_log_poses: bool
) -> None:
    lines = _laser_lines(simdir, 3)
    f = lines[2].split()
    n = int(f[8])
    k = 9 + n  # num_remissions
    m = int(f[k])
    f[k + 1 + m] = "nan"  # laser_x
    lines[2] = " ".join(f)
    log = tmp_path / "nan.clf"
    log.write_text("\n".join(lines) + "\n")
    args = ["slam", str(log), "--out", str(tmp_path / "p.txt"), "--quiet"]
    status, _, err = _run(capsys, *(args + (["--no-log-poses"] if no_log_poses else [])))
    assert status == 2
    assert f"{log}:3" in err and "finite" in err
