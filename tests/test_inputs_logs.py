"""Logs that cost more than they are worth (issue 15, section 4): bounded memory, empty and garbage
logs, miscounted beams, impossible angle steps and stamps, stamps out of order.

Every refusal is one line naming the file, the line and the field, with exit status 2.
"""

from __future__ import annotations

import gzip
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from dynslam.cli import main
from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.datasets import (
    DEFAULT_MAX_BEAMS,
    DEFAULT_MAX_LINE_BYTES,
    CarmenDataset,
    ReadLimits,
    RecordingDataset,
    Scan,
    write_recording,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
# A ROBOTLASER1 line of 3 beams, no remissions, stamp 12.25 (fields as the module docstring).
ROBOTLASER1 = (
    "ROBOTLASER1 0 -1.5 3.0 {res} 20.0 0.01 0 {n} 1.0 2.0 3.0 0 "
    "1.0 2.0 0.5 1.1 2.1 0.6 0 0 0 0 0 {stamp} host {stamp}"
)


def robotlaser1(stamp: float = 12.25, res: str = "1.0", n: int = 3) -> str:
    return ROBOTLASER1.format(stamp=stamp, res=res, n=n)


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict | None, str]:
    """``dynslam ARGS``: the status, the JSON summary (or None) and stderr."""
    capsys.readouterr()
    status = main(list(args))
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    summary = json.loads(lines[-1]) if status == 0 and lines else None
    return status, summary, captured.err


def one_error_line(err: str) -> str:
    """The single ``dynslam: error:`` line of ``err``."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dynslam: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def walker_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated 16-scan log (moving-sensor, seed 0)."""
    out = tmp_path_factory.mktemp("sim")
    assert main(["sim", "moving-sensor", "--out", str(out), "--quiet"]) == 0
    return out / "moving-sensor.clf"


def laser_lines(log: Path) -> list[str]:
    return [line for line in log.read_text().splitlines() if line.startswith("ROBOTLASER1")]


# --- memory: long lines and many beams -----------------------------------------------------------


def _peak_rss_kb(script: str) -> tuple[int, str]:
    """Runs ``script`` in a fresh interpreter; its peak RSS (KB) and its stdout.

    The peak is the kernel's VmHWM, not getrusage's ru_maxrss, which a child started by fork
    and exec inherits from its parent (pytest, hundreds of MB into a full run).
    """
    code = script + (
        "\nprint('RSS', next(line.split()[1] for line in open('/proc/self/status') "
        "if line.startswith('VmHWM:')))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    *out, rss = done.stdout.strip().splitlines()
    return int(rss.split()[1]), "\n".join(out)


@pytest.fixture(scope="module")
def bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """About 10 KB of gzip that expands to one 10 MB FLASER line of 2.5 million beams."""
    n = 2_500_000
    line = b"FLASER %d " % n + b"1.0 " * n + b"0 0 0 0 0 0 1.0 h 1.0\n"
    path = tmp_path_factory.mktemp("bomb") / "bomb.log.gz"
    path.write_bytes(gzip.compress(line, 9))
    assert path.stat().st_size < 20_000
    return path


def test_a_line_beyond_max_line_bytes_is_refused_without_reading_it_whole(bomb: Path) -> None:
    with pytest.raises(LogFormatError) as caught:
        list(CarmenDataset(bomb))
    assert str(caught.value) == (
        f"{bomb}:1: line longer than max_line_bytes = {DEFAULT_MAX_LINE_BYTES} bytes "
        "(--max-line-bytes raises the limit)"
    )
    # The old reader held the whole line and a Python object a beam: 275 MB for this file.
    rss, _ = _peak_rss_kb(
        "from dynslam.io.datasets import CarmenDataset\n"
        "try:\n"
        f"    list(CarmenDataset({str(bomb)!r}))\n"
        "except Exception as e:\n"
        "    print(type(e).__name__)\n"
    )
    assert rss < 120_000, rss


def test_raised_limits_read_the_line_in_a_few_dozen_bytes_a_beam(bomb: Path) -> None:
    rss, out = _peak_rss_kb(
        "from dynslam.io.datasets import CarmenDataset, ReadLimits\n"
        f"(scan,) = CarmenDataset({str(bomb)!r}, limits=ReadLimits(3_000_000, 11_000_000))\n"
        "print(len(scan))\n"
    )
    assert out == "2500000"
    # Interpreter and numpy take about 45 MB, the line about 110 MB more (44 bytes a beam); the
    # reader of a Python object a field took 275 MB.
    assert rss < 200_000, rss


def test_a_scan_beyond_max_beams_names_the_field(tmp_path: Path) -> None:
    n = DEFAULT_MAX_BEAMS + 1
    log = tmp_path / "wide.log"
    log.write_text(f"FLASER {n} " + "1.0 " * n + "0 0 0 0 0 0 1.0 h 1.0\n")
    with pytest.raises(LogFormatError, match=rf"wide\.log:1: FLASER: field 'num_readings': {n} is more "
                       rf"than max_beams = {DEFAULT_MAX_BEAMS} \(--max-beams raises the limit\)"):
        list(CarmenDataset(log))
    (scan,) = CarmenDataset(log, limits=ReadLimits(max_beams=n))
    assert len(scan) == n


def test_max_beams_bounds_remissions_and_recordings(tmp_path: Path) -> None:
    log = tmp_path / "rem.log"
    log.write_text(robotlaser1().replace(" 3.0 0 1.0 2.0 0.5", " 3.0 5 1 1 1 1 1 1.0 2.0 0.5") + "\n")
    with pytest.raises(LogFormatError, match="field 'num_remissions': 5 is more than max_beams = 4"):
        list(CarmenDataset(log, limits=ReadLimits(max_beams=4)))
    recording = tmp_path / "r.npz"
    write_recording(recording, [Scan(ranges=np.ones(5), angles=np.zeros(5), stamp=1.0)])
    with pytest.raises(LogFormatError, match=r"r\.npz: key 'offsets': scan 0 has 5 beams, more than max_beams = 4"):
        list(RecordingDataset(recording, limits=ReadLimits(max_beams=4)))


def test_cli_limits_are_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str], bomb: Path) -> None:
    status, _, err = run(capsys, "detect", str(bomb), "--out", str(tmp_path / "d.jsonl"), "--quiet")
    assert status == 2 and f"{bomb}:1: line longer than max_line_bytes" in one_error_line(err)
    n = 20_000
    log = tmp_path / "wide.log"
    log.write_text(f"FLASER {n} " + "1.0 " * n + "0 0 0 0 0 0 1.0 h 1.0\n")
    status, _, err = run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--quiet")
    assert status == 2 and "--max-beams raises the limit" in one_error_line(err)
    status, summary, err = run(
        capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--quiet", "--max-beams", str(n)
    )
    assert status == 0, err
    assert summary is not None and summary["scans"] == 1
    status, _, err = run(capsys, "detect", str(log), "--out", str(tmp_path / "d.jsonl"), "--max-beams", "0")
    assert status == 2 and "max_beams must be an integer >= 1" in one_error_line(err)


# --- logs without scans --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "content",
    [b"", b"\n\n   \n", bytes(range(256)) * 8, gzip.compress(b"# only a comment\nPARAM a b\n")],
    ids=["empty", "blank", "binary", "gzip-without-scans"],
)
def test_detect_and_slam_refuse_a_log_without_scans(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes
) -> None:
    log = tmp_path / "nothing.log"
    log.write_bytes(content)
    for command in ("detect", "slam"):
        out = tmp_path / f"{command}.out"
        status, _, err = run(capsys, command, str(log), "--out", str(out), "--quiet")
        assert status == 2, (command, err)
        assert one_error_line(err).startswith(f"dynslam: error: {log}: no scans"), err
        assert not out.exists()


# --- fields at fault -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "message"),
    [
        # One beam fewer than the ranges: the last range sits where num_remissions belongs.
        (robotlaser1(n=2), "field 'num_readings': 2 does not match the values: the line holds 3 ranges"),
        # One more: num_remissions is taken for a range, and laser_x for num_remissions.
        (robotlaser1(n=4), "field 'num_readings': 4 does not match the values: the line holds 3 ranges"),
        # Whole-number ranges: the last range, 5, would be read as 5 remissions.
        (robotlaser1(n=2).replace(" 1.0 2.0 3.0 0 ", " 1 2 5 0 "),
         "field 'num_readings': 2 does not match the values: the line holds 3 ranges"),
        # No count makes the line add up (a pose field is missing too): the field after the
        # declared ranges is named.
        (robotlaser1(n=2).replace(" 0.5 1.1 ", " 1.1 "), "field 'num_readings': 2 does not match "
         "the values: the field after 2 ranges is '3.0', not a remission count (num_remissions)"),
        (robotlaser1().replace(" 0.5 1.1 ", " 1.1 "), "expected 14 fields after the 3 ranges and "
         "0 remissions (laser_x laser_y laser_theta robot_x"),
        (robotlaser1(res="0"), "field 'angular_resolution': 0.0 is not positive"),
        (robotlaser1(res="-0.01"), "field 'angular_resolution': -0.01 is not positive"),
        (robotlaser1(stamp=1e300), "field 'timestamp': stamp 1e+300 is beyond 1e+10 s"),
        (robotlaser1(stamp=-2e10), "field 'timestamp': stamp -20000000000.0 is beyond 1e+10 s"),
        ("FLASER 2 1 1 0 0 0 0 0 0 1e300 h 1", "FLASER: field 'ipc_timestamp': stamp 1e+300 is beyond"),
    ],
)
def test_the_reader_names_the_field_at_fault(tmp_path: Path, line: str, message: str) -> None:
    log = tmp_path / "bad.log"
    log.write_text(robotlaser1(stamp=1.0) + "\n" + line + "\n")
    with pytest.raises(LogFormatError) as caught:
        list(CarmenDataset(log))
    assert str(caught.value).startswith(f"{log}:2: ")
    assert message in str(caught.value)


def test_one_beam_scans_need_no_angle_step(tmp_path: Path) -> None:
    # The writer gives 0- and 1-beam scans angular_resolution 0: they have no step to take.
    log = tmp_path / "one.log"
    log.write_text(robotlaser1(res="0", n=1).replace(" 1.0 2.0 3.0 0 ", " 1.0 0 ") + "\n")
    (scan,) = CarmenDataset(log)
    assert len(scan) == 1


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        (4, "0", "field 'angular_resolution': 0.0 is not positive"),
        (4, "-0.00872", "field 'angular_resolution': -0.00872 is not positive"),
        (-3, "1e300", "field 'timestamp': stamp 1e+300 is beyond"),
    ],
)
def test_detect_and_slam_refuse_the_same_field_alike(
    walker_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], field: int, value: str, message: str
) -> None:
    lines = laser_lines(walker_log)[:4]
    fields = lines[2].split()
    fields[field] = value
    lines[2] = " ".join(fields)
    log = tmp_path / "bad.clf"
    log.write_text("\n".join(lines) + "\n")
    for command in ("detect", "slam"):
        out = tmp_path / f"{command}.out"
        status, _, err = run(capsys, command, str(log), "--out", str(out), "--quiet", "--no-log-poses")
        assert status == 2, (command, err)
        assert one_error_line(err).startswith(f"dynslam: error: {log}:3: ROBOTLASER1: {message}"), err
        assert not out.exists()


def test_recording_stamps_are_checked_by_the_reader(tmp_path: Path) -> None:
    path = tmp_path / "r.npz"
    with pytest.raises(DynslamError, match=r"stamp 1e\+300 is beyond"):
        write_recording(path, [Scan(ranges=[1.0], angles=[0.0], stamp=1e300)])
    assert not path.exists()
    write_recording(path, [Scan(ranges=[1.0], angles=[0.0], stamp=1.0)] * 2)
    with np.load(path) as npz:
        arrays = {key: npz[key] for key in npz.files}
    arrays["stamps"] = np.array([1.0, 1e300])
    np.savez(path, **arrays)
    with pytest.raises(LogFormatError, match=r"r\.npz: key 'stamps': scan 1: stamp 1e\+300 is beyond"):
        list(RecordingDataset(path))


# --- stamps out of order -------------------------------------------------------------------------


def test_repeated_and_backward_stamps_are_skipped_warned_and_counted(tmp_path: Path) -> None:
    log = tmp_path / "dup.log"
    stamps = [1.0, 2.0, 2.0, 2.0, 1.5, 3.0, 3.0]
    log.write_text("\n".join(robotlaser1(t) for t in stamps) + "\n")
    ds = CarmenDataset(log)
    with pytest.warns(RuntimeWarning) as caught:
        scans = list(ds)
    assert [str(w.message) for w in caught] == [
        f"1 scans skipped for a stamp earlier than the previous one (first: {log}:5)",
        f"3 scans skipped for the same stamp as the previous one (first: {log}:3)",
    ]
    assert [s.stamp for s in scans] == [1.0, 2.0, 3.0]
    assert [s.index for s in scans] == [0, 1, 2]
    assert [s.origin for s in scans] == [f"{log}:1", f"{log}:2", f"{log}:6"]
    assert ds.stats.duplicate_stamps == 3 and ds.stats.backward_stamps == 1 and ds.stats.scans == 3


def test_detect_and_slam_both_skip_a_stamp_going_back_or_repeating(
    walker_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = laser_lines(walker_log)[:8]
    fields = lines[4].split()
    fields[-3] = fields[-1] = repr(float(lines[2].split()[-3]) - 0.1)
    lines[4] = " ".join(fields)
    lines.insert(6, lines[5])  # and one duplicate stamp
    log = tmp_path / "back.clf"
    log.write_text("\n".join(lines) + "\n")
    summaries = {}
    for command in ("detect", "slam"):
        status, summary, err = run(
            capsys, command, str(log), "--out", str(tmp_path / f"{command}.out"), "--quiet", "--no-log-poses"
        )
        assert status == 0, (command, err)
        assert f"dynslam: warning: 1 scans skipped for a stamp earlier than the previous one (first: {log}:5)" in err
        assert f"dynslam: warning: 1 scans skipped for the same stamp as the previous one (first: {log}:7)" in err
        summaries[command] = summary
    assert summaries["detect"]["scans"] == summaries["slam"]["scans"] == 7
    for summary in summaries.values():
        assert summary["skipped"] == 1 and summary["duplicate_stamps"] == 1


def test_intel_stamp_going_back_is_skipped_by_detect_and_slam_alike(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    intel = DATA / "intel-corrected.log.gz"
    if not intel.exists():
        pytest.skip(f"shared data file {intel} is absent")
    # Scan 295 (line 5647) is stamped earlier than the one before it: detect used to stop there,
    # SLAM skipped it. Both read the log through one reader now, which skips it and three more.
    status, whole, err = run(capsys, "detect", str(intel), "--out", str(tmp_path / "d.jsonl"), "--quiet")
    assert status == 0, err
    assert err == f"dynslam: warning: 4 scans skipped for a stamp earlier than the previous one (first: {intel}:5647)\n"
    assert whole is not None and whole["scans"] == 906 and whole["skipped"] == 4
    # SLAM over the whole log takes 15 s; lines 5400-5700 hold scan 295.
    with gzip.open(intel, "rt") as text:
        part = [line for k, line in enumerate(text, start=1) if 5400 <= k <= 5700]
    log = tmp_path / "intel-part.log"
    log.write_text("".join(part))
    status, detect, err = run(capsys, "detect", str(log), "--out", str(tmp_path / "d.jsonl"), "--quiet")
    assert status == 0, err
    assert "1 scans skipped for a stamp earlier than the previous one" in err and f"{log}:248" in err
    status, slam, err = run(capsys, "slam", str(log), "--out", str(tmp_path / "p.txt"), "--quiet", "--no-log-poses")
    assert status == 0, err
    assert f"{log}:248" in err
    assert detect["scans"] == slam["scans"] and detect["skipped"] == slam["skipped"] == 1


# --- fuzz (small; benches/fuzz_logs.py runs 100,000 inputs) -------------------------------------

_FUZZ_PATH = Path(__file__).resolve().parents[1] / "benches" / "fuzz_logs.py"
_spec = importlib.util.spec_from_file_location("fuzz_logs", _FUZZ_PATH)
assert _spec is not None and _spec.loader is not None
fuzz_logs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz_logs)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # stamps out of order, warned once a pass
@settings(max_examples=300, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(fuzz_logs.fuzz_inputs())
def test_fuzz_log_readers(tmp_path: Path, case: tuple[str, object]) -> None:
    # Nothing but LogFormatError, and every scan within the limits and in time order.
    fuzz_logs.fuzz_one(tmp_path, case)
