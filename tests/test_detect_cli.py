"""``dynslam detect``: running the detector over logs from the command line."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dynslam.cli import main
from dynslam.eval.detections import load_detections
from dynslam.io.datasets import open_dataset, write_recording

SUMMARY_KEYS = {"scans", "cycles", "objects", "tracks", "ms_per_cycle", "pose_breaks", "skipped", "duplicate_stamps"}


@pytest.fixture(scope="module")
def fast_sampling(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated fast-sampling run (seed 2): the folder with its log and truth."""
    out = tmp_path_factory.mktemp("sim")
    assert main(["sim", "fast-sampling", "--out", str(out), "--seed", "2", "--noise", "ideal", "--quiet"]) == 0
    assert (out / "fast-sampling.clf").is_file() and (out / "fast-sampling.truth.json").is_file()
    return out


def _detect(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict | None, str]:
    """Runs ``dynslam detect ARGS``; returns the status, the summary (or None) and stderr."""
    capsys.readouterr()
    status = main(["detect", *args])
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    summary = json.loads(lines[-1]) if status == 0 and lines else None
    return status, summary, captured.err


def _centers(path: Path) -> list[tuple[int, tuple[float, float]]]:
    return [(d.scan, d.center) for d in load_detections(path)]


def test_detect_then_eval(
    fast_sampling: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    det = tmp_path / "det.jsonl"
    status, summary, err = _detect(
        capsys, str(fast_sampling / "fast-sampling.clf"), "--out", str(det), "--quiet"
    )
    assert status == 0, err
    assert summary is not None and set(summary) == SUMMARY_KEYS
    detections = load_detections(det)
    assert summary["scans"] == 80 and summary["cycles"] == 80
    assert summary["pose_breaks"] == 0  # the simulator's poses are sound
    assert summary["objects"] == len(detections) == len(det.read_text().splitlines())
    assert summary["ms_per_cycle"] > 0
    assert summary["tracks"] >= 2  # two walkers
    assert all(0 <= d.scan < 80 for d in detections)
    assert err == ""  # --quiet: no progress bar

    capsys.readouterr()
    assert main(["eval", str(det), str(fast_sampling / "fast-sampling.truth.json"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["precision"] >= 0.95, result["precision"]
    assert result["recall"] >= 0.9, result["recall"]


def test_literal_and_config(
    fast_sampling: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = str(fast_sampling / "fast-sampling.clf")
    literal = tmp_path / "literal.jsonl"
    status, summary, err = _detect(capsys, log, "--literal", "--out", str(literal), "--quiet")
    assert status == 0, err
    assert literal.is_file()
    assert summary is not None and summary["scans"] == 80
    assert summary["objects"] == len(load_detections(literal))

    # A config that no object can satisfy: honoured, so nothing is found.
    config = tmp_path / "strict.toml"
    config.write_text("min_object_points = 100000\n", encoding="utf-8")
    none = tmp_path / "none.jsonl"
    status, summary, err = _detect(capsys, log, "--config", str(config), "--out", str(none), "--quiet")
    assert status == 0, err
    assert summary is not None and summary["objects"] == 0 and summary["tracks"] == 0
    assert summary["scans"] == 80
    assert load_detections(none) == []

    # A config selecting the literal mode gives the --literal result.
    literal_config = tmp_path / "literal.toml"
    literal_config.write_text('mode = "literal"\n', encoding="utf-8")
    via_config = tmp_path / "via_config.jsonl"
    status, _summary, err = _detect(
        capsys, log, "--config", str(literal_config), "--out", str(via_config), "--quiet"
    )
    assert status == 0, err
    assert load_detections(via_config) == load_detections(literal)

    # A bad config is exit 2 with the field named.
    bad = tmp_path / "bad.toml"
    bad.write_text("free_margin = -1\n", encoding="utf-8")
    status, _summary, err = _detect(capsys, log, "--config", str(bad), "--out", str(tmp_path / "x.jsonl"))
    assert status == 2 and "free_margin" in err
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("bogus_key = 1\n", encoding="utf-8")
    status, _summary, err = _detect(capsys, log, "--config", str(unknown), "--out", str(tmp_path / "x.jsonl"))
    assert status == 2 and "bogus_key" in err and "unknown.toml" in err
    assert not (tmp_path / "x.jsonl").exists()


def test_poses_fixed_and_poses_file(
    fast_sampling: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = str(fast_sampling / "fast-sampling.clf")
    truth = json.loads((fast_sampling / "fast-sampling.truth.json").read_text())
    base = tmp_path / "log.jsonl"
    assert _detect(capsys, log, "--out", str(base), "--quiet")[0] == 0
    from_log = load_detections(base)

    # A file of the truth's poses gives exactly the --poses log result.
    poses = tmp_path / "poses.txt"
    poses.write_text(
        "# stamp x y theta\n\n"
        + "".join(f"{s['stamp']!r} {' '.join(repr(v) for v in s['pose'])}\n" for s in truth["scans"]),
        encoding="utf-8",
    )
    from_file = tmp_path / "file.jsonl"
    status, summary, err = _detect(capsys, log, "--poses", str(poses), "--out", str(from_file), "--quiet")
    assert status == 0, err
    assert load_detections(from_file) == from_log
    assert summary is not None and summary["scans"] == 80

    # --poses fixed puts the sensor at [0 0 0]: the sensor of this scenario stands still, so
    # the same objects are found, shifted by the difference of the poses.
    (pose,) = {tuple(s["pose"]) for s in truth["scans"]}
    assert pose[2] == 0.0
    fixed = tmp_path / "fixed.jsonl"
    status, summary, err = _detect(capsys, log, "--poses", "fixed", "--out", str(fixed), "--quiet")
    assert status == 0, err
    shifted = load_detections(fixed)
    assert summary is not None and summary["objects"] == len(shifted) == len(from_log)
    for a, b in zip(from_log, shifted):
        assert a.scan == b.scan and a.track == b.track and a.points == b.points
        assert np.allclose(np.subtract(b.center, a.center), [-pose[0], -pose[1]], atol=1e-9)


def test_bad_poses_file_names_file_and_line(
    fast_sampling: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = str(fast_sampling / "fast-sampling.clf")
    for content, line in [
        ("0.0 0 -1 0\n0.1 0 -1\n", 2),
        ("# comment\n0.0 0 -1 zero\n", 2),
        ("0.0 0 -1 0\n0.1 0 -1 0\n0.2 nan -1 0\n", 3),
    ]:
        poses = tmp_path / "poses.txt"
        poses.write_text(content, encoding="utf-8")
        status, _summary, err = _detect(capsys, log, "--poses", str(poses), "--out", str(tmp_path / "o.jsonl"))
        assert status == 2
        assert err.startswith("dynslam: error: ") and f"{poses}:{line}" in err, err
    # A file that lacks a scan's stamp names the file and the scan.
    poses.write_text("0.0 0 -1 0\n", encoding="utf-8")
    status, _summary, err = _detect(capsys, log, "--poses", str(poses), "--out", str(tmp_path / "o.jsonl"))
    assert status == 2 and str(poses) in err and "scan 1" in err
    # A missing file.
    status, _summary, err = _detect(
        capsys, log, "--poses", str(tmp_path / "absent.txt"), "--out", str(tmp_path / "o.jsonl")
    )
    assert status == 2 and "absent.txt" in err
    assert not (tmp_path / "o.jsonl").exists()


def test_log_without_poses_needs_poses_fixed(
    fast_sampling: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scans = list(open_dataset(fast_sampling / "fast-sampling.clf"))
    for scan in scans:
        scan.pose = None
    recording = tmp_path / "noposes.npz"
    assert write_recording(recording, scans) == 80
    out = tmp_path / "o.jsonl"
    status, _summary, err = _detect(capsys, str(recording), "--out", str(out), "--quiet")
    assert status == 2
    assert "--poses fixed" in err and "noposes.npz" in err
    assert not out.exists()
    # With --poses fixed it runs, and matches --poses fixed on the original log.
    status, summary, err = _detect(capsys, str(recording), "--poses", "fixed", "--out", str(out), "--quiet")
    assert status == 0, err
    assert summary is not None and summary["scans"] == 80
    reference = tmp_path / "ref.jsonl"
    assert _detect(
        capsys, str(fast_sampling / "fast-sampling.clf"), "--poses", "fixed", "--out", str(reference), "--quiet"
    )[0] == 0
    assert load_detections(out) == load_detections(reference)


def test_malformed_log_line_is_exit_2_with_file_and_line(
    fast_sampling: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = (fast_sampling / "fast-sampling.clf").read_text().splitlines(keepends=True)
    index = next(i for i, line in enumerate(lines) if line.startswith("ROBOTLASER1")) + 5
    fields = lines[index].split(" ")
    fields[12] = "not-a-number"  # one of the ranges
    lines[index] = " ".join(fields)
    broken = tmp_path / "broken.clf"
    broken.write_text("".join(lines), encoding="utf-8")
    out = tmp_path / "o.jsonl"
    status, _summary, err = _detect(capsys, str(broken), "--out", str(out), "--quiet")
    assert status == 2
    assert err.startswith("dynslam: error: ") and f"{broken}:{index + 1}" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()
    # A missing log is exit 2 as well.
    status, _summary, err = _detect(capsys, str(tmp_path / "absent.clf"), "--out", str(out))
    assert status == 2 and "absent.clf" in err


def test_console_script_detect(fast_sampling: Path, tmp_path: Path) -> None:
    exe = shutil.which("dynslam") or str(Path(sys.executable).with_name("dynslam"))
    out = tmp_path / "det.jsonl"
    done = subprocess.run(
        [exe, "detect", str(fast_sampling / "fast-sampling.clf"), "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(summary) == SUMMARY_KEYS
    assert summary["scans"] == 80 and summary["objects"] == len(load_detections(out))
    done = subprocess.run(
        [exe, "detect", str(tmp_path / "absent.clf"), "--out", str(out)],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert done.returncode == 2 and "absent.clf" in done.stderr
