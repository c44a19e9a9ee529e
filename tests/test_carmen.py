"""CARMEN logs: the shared real logs, malformed input, skipped lines, gzip and the writer."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.datasets import (
    CarmenDataset,
    ReadStats,
    RobotLaser1Writer,
    Scan,
    flaser_angle_step,
    open_dataset,
    write_robotlaser1,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

# A well-formed FLASER line with 4 beams and the fields after them.
FLASER_OK = "FLASER 4 1.0 2.0 3.0 4.0 0.1 0.2 0.3 0.4 0.5 0.6 10.0 host 10.5"
# The same a second later (the reader warns about scans that repeat a stamp).
FLASER_LATER = FLASER_OK.replace(" 10.0 host 10.5", " 11.5 host 11.5")
ROBOTLASER1_OK = (
    "ROBOTLASER1 0 -1.5 3.0 1.0 20.0 0.01 0 3 1.0 2.0 3.0 2 7 8 "
    "1.0 2.0 0.5 1.1 2.1 0.6 0 0 0 0 0 12.25 host 12.5"
)


def shared(name: str) -> Path:
    """A file of the shared real data; the test is skipped when the data is absent."""
    path = DATA / name
    if not path.exists():
        pytest.skip(f"shared data file {path} is absent")
    return path


def write_log(path: Path, *lines: str) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


# --- the shared real logs ----------------------------------------------------------------------


def test_fr079_reads_4791_flaser_scans_of_360_beams() -> None:
    ds = open_dataset(shared("fr079-corrected.log.gz"))
    assert isinstance(ds, CarmenDataset)
    assert ds.name == "fr079-corrected"
    scans = list(ds)
    assert len(scans) == 4791
    assert {len(s) for s in scans} == {360}
    assert [s.index for s in scans] == list(range(4791))
    # 360 FLASER beams: 0.5 degree steps from -90 to +89.5 degrees.
    np.testing.assert_allclose(scans[0].angles[[0, 1, -1]], np.radians([-90.0, -89.5, 89.5]))
    poses = np.array([s.pose for s in scans])
    assert np.isfinite(poses).all()
    stamps = np.array([s.stamp for s in scans])
    assert np.all(np.diff(stamps) >= 0)
    assert np.median(np.diff(stamps)) == pytest.approx(0.235, abs=0.01)
    # 81.91 marks "no return" in this log; no range is NaN or <= 0.
    assert ds.stats == ReadStats(
        scans=4791, beams=4791 * 360, invalid_returns=36004, skipped_lines=4980, odometry=9725
    )
    first = scans[0]
    assert first.origin.endswith("fr079-corrected.log.gz:192")
    assert first.ranges[:3].tolist() == [1.65, 1.66, 1.63]
    assert first.pose.tolist() == [0.00123601, -0.00106807, 2.85e-05]
    assert first.odometry.tolist() == [0.00123601, -0.00106807, 2.85e-05]
    assert first.stamp == 0.227623
    assert first.range_max == 80.0


def test_intel_reads_910_flaser_scans_of_180_beams_and_skips_the_4_stamped_back() -> None:
    # The data README says 911 keyframes; the file holds 910 FLASER lines (the 911th "FLASER"
    # is a word in the header comment). The keyframe stamps step back four times, each by under
    # a second (the log is like that): those four scans are dropped, with one warning.
    ds = open_dataset(shared("intel-corrected.log.gz"))
    with pytest.warns(RuntimeWarning, match=r"4 scans skipped for a stamp earlier .*first: .*intel-corrected\.log\.gz:\d+"):
        scans = list(ds)
    assert len(scans) == 906
    assert [s.index for s in scans] == list(range(906))
    assert {len(s) for s in scans} == {180}
    np.testing.assert_allclose(scans[0].angles[[0, 1, -1]], np.radians([-90.0, -89.0, 89.0]))
    assert np.isfinite(np.array([s.pose for s in scans])).all()
    assert ds.stats == ReadStats(
        scans=906, beams=906 * 180, invalid_returns=4168, skipped_lines=914, odometry=14541,
        backward_stamps=4,
    )
    assert np.all(np.diff([s.stamp for s in scans]) > 0)


def test_csail_reads_686_robotlaser1_scans_of_361_beams() -> None:
    ds = open_dataset(shared("csail-robotlaser1.log"))
    scans = list(ds)
    assert len(scans) == 686
    assert {len(s) for s in scans} == {361}
    assert {s.range_max for s in scans} == {80.0}
    first = scans[0]
    np.testing.assert_allclose(first.angles[[0, -1]], [-1.570796, -1.570796 + 360 * 0.008727])
    assert math.degrees(first.angles[-1] - first.angles[0]) == pytest.approx(180.0, abs=0.05)
    poses = np.array([s.pose for s in scans])
    assert np.isfinite(poses).all()
    # The first scan has an all-zero pose; the second has laser and robot pose 0.319678 ...
    assert first.pose.tolist() == [0.0, 0.0, 0.0]
    assert scans[1].pose.tolist() == [0.319678, 0.110037, 0.994330]
    assert scans[1].odometry.tolist() == [0.319678, 0.110037, 0.994330]
    assert scans[1].stamp == 1134864643.764189
    stamps = np.array([s.stamp for s in scans])
    assert np.all(np.diff(stamps) > 0)
    assert np.median(np.diff(stamps)) == pytest.approx(0.64, abs=0.01)
    assert ds.stats == ReadStats(
        scans=686, beams=686 * 361, invalid_returns=6097, skipped_lines=0, odometry=0
    )


def test_use_poses_false_hides_poses_and_odometry() -> None:
    scans = list(CarmenDataset(shared("csail-robotlaser1.log"), use_poses=False))
    assert len(scans) == 686
    assert all(s.pose is None and s.odometry is None for s in scans)


def test_stats_restart_on_each_pass(tmp_path: Path) -> None:
    ds = CarmenDataset(write_log(tmp_path / "a.log", FLASER_OK, FLASER_LATER))
    assert len(list(ds)) == 2
    assert len(list(ds)) == 2
    assert ds.stats.scans == 2


# --- FLASER geometry ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "step"),
    [
        (180, math.pi / 180),
        (181, math.pi / 180),
        (360, math.pi / 360),
        (361, math.pi / 360),
        (91, math.pi / 90),
        (1, 0.0),
    ],
)
def test_flaser_angle_step(n: int, step: float) -> None:
    assert flaser_angle_step(n) == pytest.approx(step, rel=1e-12)


def test_flaser_fields_and_range_max_option(tmp_path: Path) -> None:
    line = "FLASER 181 " + " ".join(["5.0"] * 180 + ["30.0"]) + " 1 2 3 4 5 6 7.5 h 8.5"
    (scan,) = CarmenDataset(write_log(tmp_path / "a.log", line), range_max=20.0)
    assert scan.angles[0] == -math.pi / 2
    assert scan.angles[-1] == pytest.approx(math.pi / 2, abs=1e-12)
    assert scan.range_max == 20.0
    assert scan.invalid_count == 1  # 30 m is at or above the 20 m maximum
    assert scan.pose.tolist() == [1.0, 2.0, 3.0]
    assert scan.odometry.tolist() == [4.0, 5.0, 6.0]
    assert scan.stamp == 7.5
    assert scan.range_min == 0.0


def test_robotlaser1_fields(tmp_path: Path) -> None:
    (scan,) = CarmenDataset(write_log(tmp_path / "a.log", ROBOTLASER1_OK))
    assert scan.angles.tolist() == [-1.5, -0.5, 0.5]
    assert scan.ranges.tolist() == [1.0, 2.0, 3.0]
    assert scan.range_max == 20.0
    assert scan.pose.tolist() == [1.0, 2.0, 0.5]
    assert scan.odometry.tolist() == [1.1, 2.1, 0.6]
    assert scan.stamp == 12.25


def test_nan_and_inf_ranges_are_invalid_returns_not_errors(tmp_path: Path) -> None:
    line = "FLASER 4 nan 2.0 inf 0 0 0 0 0 0 0 1.0 h 1.0"
    ds = CarmenDataset(write_log(tmp_path / "a.log", line))
    (scan,) = ds
    assert np.isnan(scan.ranges[0]) and np.isinf(scan.ranges[2])
    assert scan.valid.tolist() == [False, True, False, False]
    assert ds.stats.invalid_returns == 3


# --- skipped lines, ODOM and RAWLASER ----------------------------------------------------------


def test_comments_param_sync_neff_and_unknown_messages_are_skipped(tmp_path: Path) -> None:
    path = write_log(
        tmp_path / "a.log",
        "# message formats defined: PARAM SYNC ODOM FLASER",
        "#no space after the hash",
        "",
        "   ",
        "PARAM robot_use_laser on 1.0 host 1.0",
        "SYNC 1 2 3",
        "NEFF 14.8",
        "TRUEPOS 1 2 3 4 5 6 1.0 host 1.0",
        "RLASER 2 1 1 0 0 0 0 0 0 1.0 host 1.0",
        FLASER_OK,
        "ODOM 1 2 3 0 0 0 11.0 host 11.0",
        FLASER_LATER,
    )
    ds = CarmenDataset(path)
    scans = list(ds)
    assert [s.index for s in scans] == [0, 1]
    assert [s.origin for s in scans] == [f"{path}:10", f"{path}:12"]
    # Blank lines are not counted; the 7 other non-laser, non-ODOM lines are.
    assert ds.stats.skipped_lines == 7
    assert ds.stats.odometry == 1
    # FLASER carries its own odometry, which an ODOM line does not replace.
    assert scans[1].odometry.tolist() == [0.4, 0.5, 0.6]


def test_rawlaser_is_read_on_request_and_takes_the_latest_odom(tmp_path: Path) -> None:
    raw = "RAWLASER1 0 -1.0 2.0 1.0 10.0 0.01 0 3 1.0 2.0 3.0 0 5.0 host 5.0"
    path = write_log(
        tmp_path / "a.log",
        raw.replace(" 5.0 host 5.0", " 3.0 host 3.0"),
        "ODOM 1 2 3 0 0 0 4.0 host 4.0",
        "ODOM 4 5 6 0 0 0 4.5 host 4.5",
        raw,
        ROBOTLASER1_OK,
    )
    default = CarmenDataset(path)
    assert [len(s) for s in default] == [3]  # only the ROBOTLASER1 line
    assert default.stats.skipped_lines == 2
    first, second, third = CarmenDataset(path, messages=["RAWLASER1", "ROBOTLASER1"])
    assert first.pose is None and first.odometry is None
    assert second.pose is None and second.odometry.tolist() == [4.0, 5.0, 6.0]
    assert second.angles.tolist() == [-1.0, 0.0, 1.0]
    assert second.stamp == 5.0
    assert third.odometry.tolist() == [1.1, 2.1, 0.6]


def test_unknown_message_option_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(DynslamError, match="unknown laser message.*'FOO'"):
        CarmenDataset(write_log(tmp_path / "a.log", FLASER_OK), messages=["FOO"])


# --- malformed lines ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("FLASER 360 1 2 3 4 5 6 7 8 9 10 11 12", "FLASER: expected 360 ranges, found 12"),
        (
            "FLASER 5 1.0 2.0 3.0 4.0 0.1 0.2 0.3 0.4 0.5 0.6 10.0 host 10.5",
            "FLASER: expected 5 ranges and 9 more fields, found 13 fields",
        ),
        (
            "FLASER 3 1.0 2.0 3.0 4.0 0.1 0.2 0.3 0.4 0.5 0.6 10.0 host 10.5",
            "FLASER: expected 9 fields after the ranges (x y theta odom_x odom_y odom_theta "
            "ipc_timestamp ipc_hostname logger_timestamp), found 10",
        ),
        (
            "FLASER 4 1.0 2.0 3.0 4.0 0.1 0.2 0.3 0.4 0.5 0.6",
            "FLASER: expected 4 ranges and 9 more fields, found 10 fields",
        ),
        (
            "FLASER 4 1.0 2.0 abc 4.0 0.1 0.2 0.3 0.4 0.5 0.6 10.0 host 10.5",
            "field 'ranges[2]': could not parse 'abc'",
        ),
        (
            "FLASER 4 1.0 2.0 3.0 4.0 0.1 0.2 0.3 0.4 0.5 0.6 1O.0 host 10.5",
            "field 'ipc_timestamp': could not parse '1O.0'",
        ),
        (
            "FLASER 4 1.0 2.0 3.0 4.0 nan 0.2 0.3 0.4 0.5 0.6 10.0 host 10.5",
            "field 'x': 'nan' is not a finite number",
        ),
        (
            "FLASER 4 1.0 2.0 3.0 4.0 0.1 0.2 inf 0.4 0.5 0.6 10.0 host 10.5",
            "field 'theta': 'inf' is not a finite number",
        ),
        ("FLASER four 1.0", "field 'num_readings': could not parse 'four' as a count"),
        ("FLASER -1", "field 'num_readings': negative count -1"),
        ("FLASER", "line ends before field 'num_readings'"),
        ("ROBOTLASER1 0 -1.5 3.0", "ROBOTLASER1: line ends before field 'angular_resolution'"),
        ("ROBOTLASER1 0 -1.5 3.0 1.0 20.0 0.01 0 3 1.0 2.0", "expected 3 ranges, found 2"),
        (
            "ROBOTLASER1 0 -1.5 3.0 1.0 20.0 0.01 0 3 1.0 2.0 3.0",
            "line ends before field 'num_remissions'",
        ),
        (
            "ROBOTLASER1 0 -1.5 3.0 1.0 20.0 0.01 0 3 1.0 2.0 3.0 2 7",
            "expected 2 remissions, found 1",
        ),
        (
            ROBOTLASER1_OK.replace(" 1.0 2.0 0.5 ", " abc 2.0 0.5 "),
            "field 'laser_x': could not parse 'abc'",
        ),
        (ROBOTLASER1_OK.replace(" 0.6 ", " nan "), "field 'robot_theta': 'nan' is not a finite"),
        (ROBOTLASER1_OK.replace(" 12.25 ", " "), "ROBOTLASER1: expected 14 fields after"),
        (ROBOTLASER1_OK.replace("-1.5", "x"), "field 'start_angle': could not parse 'x'"),
        ("ODOM 1.0", "ODOM: line ends before field 'y'"),
        ("ODOM 1.0 nan 0 0 0 0 1.0 host 1.0", "ODOM: field 'y': 'nan' is not a finite number"),
    ],
)
def test_malformed_line_names_file_and_line(tmp_path: Path, line: str, message: str) -> None:
    path = write_log(tmp_path / "bad.log", "# header", FLASER_OK, line, FLASER_OK)
    with pytest.raises(LogFormatError) as caught:
        list(CarmenDataset(path))
    text = str(caught.value)
    assert text.startswith(f"{path}:3: ")
    assert message in text
    assert caught.value.line == 3
    assert caught.value.path == str(path)


def test_scans_before_a_malformed_line_are_yielded(tmp_path: Path) -> None:
    path = write_log(tmp_path / "bad.log", FLASER_OK, "FLASER 4 1 2")
    scans = iter(CarmenDataset(path))
    assert len(next(scans)) == 4
    with pytest.raises(LogFormatError, match=r"bad\.log:2: "):
        next(scans)


# --- gzip --------------------------------------------------------------------------------------


def test_gzip_is_detected_by_magic_bytes_not_extension(tmp_path: Path) -> None:
    text = f"# c\n{FLASER_OK}\n{FLASER_LATER}\n"
    zipped = tmp_path / "zipped.log"  # gzip content, no .gz suffix
    zipped.write_bytes(gzip.compress(text.encode()))
    plain = tmp_path / "plain.log.gz"  # plain text despite the suffix
    plain.write_text(text)
    for path in (zipped, plain):
        ds = open_dataset(path)
        assert isinstance(ds, CarmenDataset)
        assert [s.ranges.tolist() for s in ds] == [[1.0, 2.0, 3.0, 4.0]] * 2
        assert ds.stats.skipped_lines == 1


def test_truncated_gzip_is_a_log_format_error(tmp_path: Path) -> None:
    payload = gzip.compress(("\n".join([FLASER_OK] * 2000) + "\n").encode())
    path = tmp_path / "cut.log.gz"
    path.write_bytes(payload[: len(payload) // 2])
    with pytest.raises(LogFormatError, match=r"cut\.log\.gz:\d+: cannot read"):
        list(CarmenDataset(path))


# --- open_dataset ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["a.log", "a.clf", "a.txt", "a.log.gz", "noext"])
def test_open_dataset_picks_carmen_for_text_logs(tmp_path: Path, name: str) -> None:
    ds = open_dataset(write_log(tmp_path / name, FLASER_OK), range_max=3.5)
    assert isinstance(ds, CarmenDataset)
    (scan,) = ds
    assert scan.range_max == 3.5


def test_open_dataset_missing_path_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.log"
    with pytest.raises(DynslamError, match=f"{missing}: no such file"):
        open_dataset(missing)
    with pytest.raises(DynslamError, match="no such file"):
        CarmenDataset(missing)


# --- writer ------------------------------------------------------------------------------------


def assert_same_scans(written: list[Scan], read: list[Scan], tol: float = 1e-6) -> None:
    """``read`` is ``written`` as the ROBOTLASER1 round trip promises."""
    assert len(read) == len(written)
    for a, b in zip(written, read):
        assert len(a) == len(b)
        assert b.valid.tolist() == a.valid.tolist()
        np.testing.assert_allclose(b.ranges[b.valid], a.ranges[a.valid], rtol=0, atol=tol)
        np.testing.assert_allclose(b.angles, a.angles, rtol=0, atol=tol)
        assert b.stamp == pytest.approx(a.stamp, abs=tol)
        assert b.range_max == pytest.approx(a.range_max, abs=tol)
        pose = a.pose if a.pose is not None else np.zeros(3)
        odometry = a.odometry if a.odometry is not None else pose
        np.testing.assert_allclose(b.pose, pose, rtol=0, atol=tol)
        np.testing.assert_allclose(b.odometry, odometry, rtol=0, atol=tol)


def test_writer_round_trips_the_csail_log(tmp_path: Path) -> None:
    scans = list(CarmenDataset(shared("csail-robotlaser1.log")))
    out = tmp_path / "csail-copy.log"
    assert write_robotlaser1(out, scans) == 686
    again = list(CarmenDataset(out))
    assert_same_scans(scans, again)
    # repr formatting writes the exact doubles back; the 81.91 "no return" becomes 80.0.
    assert all(np.array_equal(a.ranges[a.valid], b.ranges[b.valid]) for a, b in zip(scans, again))
    assert {float(r) for b in again for r in b.ranges[~b.valid]} == {80.0}
    assert all(np.array_equal(a.pose, b.pose) for a, b in zip(scans, again))
    assert out.read_text().startswith("# ")


def test_writer_round_trips_fr079_flaser_scans_as_gzip(tmp_path: Path) -> None:
    # Streams: the writer takes the dataset itself, an iterable consumed once.
    source = CarmenDataset(shared("fr079-corrected.log.gz"))
    out = tmp_path / "fr079.log.gz"
    assert write_robotlaser1(out, source, hostname="test") == 4791
    assert out.read_bytes()[:2] == b"\x1f\x8b"
    assert_same_scans(list(source), list(CarmenDataset(out)))
    assert not list(tmp_path.glob("*.partial"))


def test_writer_output_is_reproducible(tmp_path: Path) -> None:
    scans = [Scan.from_start_step([1.0, 2.0], -0.5, 0.25, stamp=3.0, range_max=9.0)]
    for run in ("a", "b"):
        (tmp_path / run).mkdir()
        write_robotlaser1(tmp_path / run / "scans.log.gz", scans)
    assert (tmp_path / "a/scans.log.gz").read_bytes() == (tmp_path / "b/scans.log.gz").read_bytes()


def test_writer_writes_invalid_beams_as_max_range(tmp_path: Path) -> None:
    scan = Scan.from_start_step(
        [np.nan, np.inf, -1.0, 0.0, 0.05, 2.5, 12.0],
        -1.0,
        0.1,
        stamp=1.5,
        range_min=0.1,
        range_max=10.0,
        pose=[1.0, 2.0, 3.0],
    )
    out = tmp_path / "a.log"
    write_robotlaser1(out, [scan])
    (back,) = CarmenDataset(out)
    assert back.ranges.tolist() == [10.0] * 5 + [2.5, 10.0]
    assert back.valid.tolist() == scan.valid.tolist()
    # Without odometry the robot pose written is the laser pose.
    assert back.odometry.tolist() == [1.0, 2.0, 3.0]


def test_writer_writes_zero_pose_for_scans_without_one(tmp_path: Path) -> None:
    scan = Scan.from_start_step([1.0], 0.0, 0.0, stamp=0.0, range_max=5.0)
    write_robotlaser1(tmp_path / "a.log", [scan])
    (back,) = CarmenDataset(tmp_path / "a.log")
    assert back.pose.tolist() == [0.0, 0.0, 0.0]
    assert back.angles.tolist() == [0.0]


def test_writer_rejects_uneven_angles_and_leaves_no_file(tmp_path: Path) -> None:
    good = Scan.from_start_step([1.0, 2.0, 3.0], 0.0, 0.1, stamp=0.0, range_max=5.0)
    uneven = Scan(ranges=[1.0, 2.0, 3.0], angles=[0.0, 0.1, 0.3], stamp=1.0, range_max=5.0)
    out = tmp_path / "a.log"
    with pytest.raises(DynslamError, match="not uniformly spaced"):
        write_robotlaser1(out, [good, uneven])
    assert list(tmp_path.iterdir()) == []
    nan_angle = Scan(ranges=[1.0, 2.0], angles=[0.0, math.nan], stamp=1.0, range_max=5.0)
    with pytest.raises(DynslamError, match="not uniformly spaced"):
        write_robotlaser1(out, [nan_angle])


@pytest.mark.parametrize(
    "scan",
    [
        Scan.from_start_step([1.0], 0.0, 0.1, stamp=0.0),  # range_max defaults to inf
        Scan.from_start_step([1.0], 0.0, 0.1, stamp=math.nan, range_max=5.0),
        Scan.from_start_step([1.0], 0.0, 0.1, stamp=0.0, range_max=5.0, pose=[0, math.inf, 0]),
    ],
)
def test_writer_rejects_non_finite_fields(tmp_path: Path, scan: Scan) -> None:
    with pytest.raises(DynslamError, match="finite"):
        write_robotlaser1(tmp_path / "a.log", [scan])


def test_streaming_writer_skips_a_refused_scan_and_names_the_file_only_when_closed(tmp_path: Path) -> None:
    good = Scan.from_start_step([1.0, 2.0, 3.0], 0.0, 0.1, stamp=0.0, range_max=5.0)
    later = Scan.from_start_step([1.5, 2.5, 3.5], 0.0, 0.1, stamp=2.0, range_max=5.0)
    uneven = Scan(ranges=[1.0, 2.0, 3.0], angles=[0.0, 0.1, 0.3], stamp=1.0, range_max=5.0)
    out = tmp_path / "a.log.gz"
    w = RobotLaser1Writer(out)
    w.write(good)
    with pytest.raises(DynslamError, match="not uniformly spaced"):
        w.write(uneven)
    w.write(later)
    assert not out.exists() and w.partial.exists()
    w.close()
    w.close()  # a second close does nothing
    assert w.written == 2 and not w.partial.exists()
    assert [s.stamp for s in CarmenDataset(out)] == [0.0, 2.0]
    # An exception inside the block, or abort(): no file, no partial file.
    with pytest.raises(RuntimeError), RobotLaser1Writer(tmp_path / "b.log") as w2:
        w2.write(good)
        raise RuntimeError("the run failed")
    aborted = RobotLaser1Writer(tmp_path / "c.log")
    aborted.write(good)
    aborted.abort()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.log.gz"]


def test_writer_rejects_hostname_with_spaces(tmp_path: Path) -> None:
    with pytest.raises(DynslamError, match="hostname"):
        write_robotlaser1(tmp_path / "a.log", [], hostname="my host")


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@st.composite
def writable_scans(draw: st.DrawFn) -> Scan:
    n = draw(st.integers(min_value=0, max_value=40))
    range_max = draw(st.floats(min_value=0.5, max_value=100.0))
    ranges = draw(
        st.lists(
            st.one_of(st.floats(min_value=0.0, max_value=120.0), st.sampled_from([np.nan, np.inf])),
            min_size=n,
            max_size=n,
        )
    )
    pose = draw(st.none() | st.lists(finite, min_size=3, max_size=3))
    odometry = draw(st.none() | st.lists(finite, min_size=3, max_size=3))
    return Scan.from_start_step(
        ranges,
        draw(st.floats(min_value=-math.pi, max_value=math.pi)),
        draw(st.floats(min_value=1e-4, max_value=0.1)),
        stamp=draw(st.floats(min_value=0.0, max_value=2e9)),
        range_max=range_max,
        pose=pose,
        odometry=odometry,
    )


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(scans=st.lists(writable_scans(), max_size=5, unique_by=lambda s: s.stamp))
def test_writer_round_trip_property(tmp_path: Path, scans: list[Scan]) -> None:
    # In time order: the reader drops a scan stamped at or before the one it yielded last.
    for scan, stamp in zip(scans, sorted(s.stamp for s in scans)):
        scan.stamp = stamp
    out = tmp_path / "prop.log"
    assert write_robotlaser1(out, scans) == len(scans)
    assert_same_scans(scans, list(CarmenDataset(out)))
