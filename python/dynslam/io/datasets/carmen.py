"""CARMEN text logs (plain or gzip): reader of FLASER, ROBOTLASER1 and RAWLASER lines, and a writer.

A CARMEN log has one message per line, its first word naming the message. The reader streams the
file line by line and understands:

``FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp``
    The old front-laser message. It has no angle fields; see :func:`flaser_angle_step`.
``ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
remission_mode n r1..rn n_remissions rem1..remk laser_x laser_y laser_theta robot_x robot_y
robot_theta tv rv forward_safety_dist side_safety_dist turn_axis timestamp hostname
logger_timestamp``
    A laser scan with its laser pose and the robot pose.
``RAWLASER1`` .. ``RAWLASER4``
    ``ROBOTLASER1`` without the poses (from ``laser_x`` to ``turn_axis``); read only when asked
    for through ``messages``, because logs that have them usually also hold the same scans as
    ``ROBOTLASER1``.
``ODOM x y theta tv rv accel timestamp hostname logger_timestamp``
    Counted in :attr:`ReadStats.odometry`; a scan without odometry of its own (RAWLASER) gets the
    pose of the most recent ODOM line before it.

Blank lines are ignored; comments (``#``), ``PARAM``, ``SYNC``, ``NEFF``, unknown message names
and laser messages not selected through ``messages`` are skipped and counted in
:attr:`ReadStats.skipped_lines`. A malformed laser or ODOM line raises
:class:`~dynslam.errors.LogFormatError` with the file, the 1-based line number and the field at
fault; so do a line longer than ``max_line_bytes``, a scan of more than ``max_beams`` beams
(:class:`~dynslam.io.datasets.ReadLimits`), an ``angular_resolution`` that is not positive (for
more than one beam) and a stamp that :func:`~dynslam.io.datasets.base.stamp_problem` refuses.
A NaN or infinite *range* is not an error: it is an invalid return.

Lines are read as bytes and the numbers of a scan are parsed by numpy straight from the line,
so memory stays a few bytes a beam whatever the log holds.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import math
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO

import numpy as np

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.datasets.base import Dataset, ReadLimits, stamp_problem
from dynslam.io.datasets.scan import Scan
from dynslam.io.outputs import commit, partial_path

__all__ = ["CarmenDataset", "RobotLaser1Writer", "flaser_angle_step", "write_robotlaser1"]

_GZIP_MAGIC = b"\x1f\x8b"

_FLASER_TAIL = (
    "x", "y", "theta", "odom_x", "odom_y", "odom_theta",
    "ipc_timestamp", "ipc_hostname", "logger_timestamp",
)  # fmt: skip
_LASER_HEAD = (
    "laser_type", "start_angle", "field_of_view", "angular_resolution", "maximum_range",
    "accuracy", "remission_mode",
)  # fmt: skip
_ROBOTLASER1_POSES = (
    "laser_x", "laser_y", "laser_theta", "robot_x", "robot_y", "robot_theta",
    "tv", "rv", "forward_safety_dist", "side_safety_dist", "turn_axis",
)  # fmt: skip
_TIME_TAIL = ("timestamp", "hostname", "logger_timestamp")
_ODOM_FIELDS = ("x", "y", "theta")
# Fields holding a host name rather than a number.
_TEXT_FIELDS = frozenset({"ipc_hostname", "hostname"})
# The bytes of fields: all but ASCII whitespace, which separates them (as bytes.split() and
# numpy's parser see it).
_WORD = np.ones(256, dtype=bool)
_WORD[list(b" \t\n\r\v\f")] = False
# Longest field quoted in an error message; a damaged line can hold one field of megabytes.
_SHOWN = 40

#: Laser messages the reader understands.
LASER_MESSAGES = ("FLASER", "ROBOTLASER1", "RAWLASER1", "RAWLASER2", "RAWLASER3", "RAWLASER4")


def flaser_angle_step(n: int) -> float:
    """Angle between neighbouring beams of an ``n``-beam FLASER scan, in radians.

    FLASER beams start at -90 degrees (right of the laser's heading). As CARMEN's own
    ``carmen_laser_get_angle_increment`` does, 180 and 360 beams are a 1 and 0.5 degree scanner
    that dropped its last beam (step pi/n, the last beam at +89 or +89.5 degrees); any other
    count spans the full 180 degrees inclusive (step pi/(n-1), so 181 and 361 beams end at +90).
    """
    if n in (180, 360):
        return math.pi / n
    return math.pi / (n - 1) if n > 1 else 0.0


def _shown(token: bytes) -> str:
    """``token`` quoted for a message, cut short when long."""
    text = token.decode("utf-8", errors="replace")
    return repr(text if len(text) <= _SHOWN else text[: _SHOWN - 3] + "...")


def _finite(token: bytes, name: str, error: Callable[[str], LogFormatError]) -> float:
    """The finite number ``token`` of field ``name``; ``error`` makes the exception."""
    try:
        value = float(token)
    except ValueError:
        raise error(f"field '{name}': could not parse {_shown(token)}") from None
    if not math.isfinite(value):
        raise error(f"field '{name}': {_shown(token)} is not a finite number")
    return value


class _Line:
    """One log line, its fields located by numpy (two integers a field, no object per field),
    with parse helpers whose errors name the line and field."""

    def __init__(self, path: Path, number: int, raw: bytes, name: str, limits: ReadLimits) -> None:
        self.path = path
        self.number = number
        self.raw = raw
        self.name = name
        self.limits = limits
        word = np.zeros(len(raw) + 2, dtype=bool)
        word[1:-1] = _WORD[np.frombuffer(raw, dtype=np.uint8)]
        # Offsets into raw where a field starts, then ends, alternately (a field is raw[start:end]).
        edges = np.flatnonzero(word[1:] != word[:-1])
        self.starts = edges[0::2]
        self.ends = edges[1::2]

    def __len__(self) -> int:
        """Number of fields, the message name included."""
        return int(self.starts.size)

    def token(self, at: int) -> bytes:
        """Field ``at`` (0 is the message name)."""
        return self.raw[self.starts[at] : self.ends[at]]

    def error(self, message: str) -> LogFormatError:
        return LogFormatError(self.path, self.number, f"{self.name}: {message}")

    def real(self, at: int, name: str) -> float:
        """The finite number in field ``at``."""
        return _finite(self.token(at), name, self.error)

    def stamp(self, at: int, name: str) -> float:
        """The scan time in field ``at``: a finite number that :func:`stamp_problem` accepts."""
        value = self.real(at, name)
        problem = stamp_problem(value)
        if problem is not None:
            raise self.error(f"field '{name}': {problem}")
        return value

    def count(self, at: int, name: str) -> int:
        """The non-negative integer in field ``at``, at most ``max_beams``."""
        if at >= len(self):
            raise self.error(f"line ends before field '{name}'")
        token = self.token(at)
        try:
            value = int(token)
        except ValueError:
            raise self.error(f"field '{name}': could not parse {_shown(token)} as a count") from None
        if value < 0:
            raise self.error(f"field '{name}': negative count {value}")
        if value > self.limits.max_beams:
            raise self.error(
                f"field '{name}': {value} is more than max_beams = {self.limits.max_beams} "
                "(--max-beams raises the limit)"
            )
        return value

    def values(self, at: int, n: int, name: str) -> np.ndarray:
        """The ``n`` numbers of fields ``at`` .. ``at + n - 1`` (the caller checked they exist);
        NaN and infinity are allowed (invalid returns)."""
        if n == 0:
            return np.zeros(0)
        blob = self.raw[self.starts[at] : self.ends[at + n - 1]]
        with warnings.catch_warnings():
            # numpy < 2.3 warns instead of raising on a field it cannot parse.
            warnings.simplefilter("error", DeprecationWarning)
            try:
                values = np.fromstring(blob, dtype=np.float64, sep=" ")
            except (ValueError, DeprecationWarning):
                values = None
        if values is not None and values.size == n:
            return values
        # Field by field, to name the culprit; numpy's parser refuses a few spellings float()
        # takes (digit separators), and those are read as float() reads them.
        values = np.empty(n)
        for k in range(n):
            token = self.token(at + k)
            try:
                values[k] = float(token)
            except ValueError:
                raise self.error(f"field '{name}[{k}]': could not parse {_shown(token)}") from None
        return values

    def fields(self, at: int, names: Sequence[str], after: str) -> dict[str, float]:
        """Named numeric fields from ``at`` on (host names skipped); they must end the line."""
        found = len(self) - at
        if found != len(names):
            raise self.error(
                f"expected {len(names)} fields after the {after} ({' '.join(names)}), found {found}"
            )
        return {
            name: self.real(at + k, name)
            for k, name in enumerate(names)
            if name not in _TEXT_FIELDS
        }

    @property
    def origin(self) -> str:
        return f"{self.path}:{self.number}"


def _parse_flaser(line: _Line, range_max: float) -> Scan:
    n = line.count(1, "num_readings")
    available = len(line) - 2
    if available < n:
        raise line.error(f"expected {n} ranges, found {available}")
    if available < n + len(_FLASER_TAIL):
        # Count the fields first so that a wrong n is reported as such, not as an odd pose.
        raise line.error(
            f"expected {n} ranges and {len(_FLASER_TAIL)} more fields, found {available} fields"
        )
    tail = line.fields(2 + n, _FLASER_TAIL, "ranges")
    stamp = line.stamp(2 + n + _FLASER_TAIL.index("ipc_timestamp"), "ipc_timestamp")
    ranges = line.values(2, n, "ranges")
    return Scan.from_start_step(
        ranges,
        -math.pi / 2.0,
        flaser_angle_step(n),
        stamp=stamp,
        range_max=range_max,
        pose=np.array([tail["x"], tail["y"], tail["theta"]]),
        odometry=np.array([tail["odom_x"], tail["odom_y"], tail["odom_theta"]]),
        origin=line.origin,
    )


def _adds_up(line: _Line, ranges_at: int, n: int, tail: int) -> bool:
    """Whether ``n`` ranges from field ``ranges_at``, the remission count k, k remissions and
    ``tail`` more fields are the whole line (k written as CARMEN writes it)."""
    count_at = ranges_at + n
    return count_at < len(line) and line.token(count_at) == b"%d" % (len(line) - count_at - 1 - tail)


def _fitting_readings(line: _Line, ranges_at: int, tail: int) -> int | None:
    """The number of ranges with which the line adds up (:func:`_adds_up`), fewest remissions
    first, or None; it names num_readings as the culprit when the declared one does not."""
    most = len(line) - ranges_at - 1 - tail
    fewest = max(most - line.limits.max_beams, 0)
    return next((n for n in range(most, fewest - 1, -1) if _adds_up(line, ranges_at, n, tail)), None)


def _parse_laser(line: _Line, with_poses: bool) -> Scan:
    """A ROBOTLASER1 (``with_poses``) or RAWLASER line."""
    if len(line) <= len(_LASER_HEAD):
        raise line.error(f"line ends before field '{_LASER_HEAD[len(line) - 1]}'")
    head = {name: line.real(1 + k, name) for k, name in enumerate(_LASER_HEAD)}
    at = 1 + len(_LASER_HEAD)
    n = line.count(at, "num_readings")
    if n > 1 and not head["angular_resolution"] > 0:
        raise line.error(
            f"field 'angular_resolution': {head['angular_resolution']!r} is not positive "
            "(beam i points at start_angle + i * angular_resolution)"
        )
    names = (_ROBOTLASER1_POSES if with_poses else ()) + _TIME_TAIL
    ranges_at = at + 1
    if not _adds_up(line, ranges_at, n, len(names)):
        # Blame num_readings when another count makes the line add up: the errors below would
        # name the remissions or the poses, which only moved.
        fit = _fitting_readings(line, ranges_at, len(names))
        if fit is not None:
            raise line.error(
                f"field 'num_readings': {n} does not match the values: the line holds {fit} ranges"
            )
    if len(line) - ranges_at < n:
        raise line.error(f"expected {n} ranges, found {len(line) - ranges_at}")
    at = ranges_at + n
    if at < len(line):
        try:
            int(line.token(at))
        except ValueError:
            # What follows the ranges must be the remission count; a range there (or a pose
            # field) means num_readings is not the number of ranges.
            raise line.error(
                f"field 'num_readings': {n} does not match the values: the field after {n} ranges "
                f"is {_shown(line.token(at))}, not a remission count (num_remissions)"
            ) from None
    n_remissions = line.count(at, "num_remissions")
    if len(line) - (at + 1) < n_remissions:
        raise line.error(f"expected {n_remissions} remissions, found {len(line) - (at + 1)}")
    at += 1 + n_remissions
    tail = line.fields(at, names, f"{n} ranges and {n_remissions} remissions")
    stamp = line.stamp(at + names.index("timestamp"), "timestamp")
    line.values(at - n_remissions, n_remissions, "remissions")
    ranges = line.values(ranges_at, n, "ranges")
    pose = odometry = None
    if with_poses:
        pose = np.array([tail["laser_x"], tail["laser_y"], tail["laser_theta"]])
        odometry = np.array([tail["robot_x"], tail["robot_y"], tail["robot_theta"]])
    return Scan.from_start_step(
        ranges,
        head["start_angle"],
        head["angular_resolution"],
        stamp=stamp,
        range_max=head["maximum_range"],
        pose=pose,
        odometry=odometry,
        origin=line.origin,
    )


def _parse_odom(path: Path, number: int, raw: bytes) -> np.ndarray:
    """x y theta of an ODOM line; the rest of the line is not looked at (so not split)."""
    tokens = raw.split(None, len(_ODOM_FIELDS) + 1)

    def error(message: str) -> LogFormatError:
        return LogFormatError(path, number, f"ODOM: {message}")

    if len(tokens) <= len(_ODOM_FIELDS):
        raise error(f"line ends before field '{_ODOM_FIELDS[len(tokens) - 1]}'")
    return np.array([_finite(tokens[1 + k], name, error) for k, name in enumerate(_ODOM_FIELDS)])


_PARSERS: dict[str, Callable[[_Line, float], Scan]] = {
    "FLASER": _parse_flaser,
    "ROBOTLASER1": lambda line, _range_max: _parse_laser(line, with_poses=True),
    **{
        f"RAWLASER{k}": lambda line, _range_max: _parse_laser(line, with_poses=False)
        for k in range(1, 5)
    },
}


def _open_binary(path: Path) -> tuple[gzip.GzipFile | io.BufferedReader, io.BufferedReader]:
    """``path`` as bytes, decompressed if it starts with the gzip magic bytes, and the file on
    disk under it (whose position is the progress through the log)."""
    raw = path.open("rb")
    compressed = raw.read(2) == _GZIP_MAGIC
    raw.seek(0)
    return (gzip.GzipFile(fileobj=raw, mode="rb") if compressed else raw), raw


class CarmenDataset(Dataset):
    """A CARMEN log, plain or gzip (detected by its magic bytes), read line by line.

    Scan fields per message:

    - FLASER: angles ``-pi/2 + i * flaser_angle_step(n)``; ``range_max`` from the reader option
      (FLASER does not record it); ``pose`` = ``x y theta`` (the laser pose), ``odometry`` =
      ``odom_x odom_y odom_theta``, ``stamp`` = ``ipc_timestamp``.
    - ROBOTLASER1: angles ``start_angle + i * angular_resolution``, ``range_max`` =
      ``maximum_range``, ``pose`` = the laser pose, ``odometry`` = the robot pose,
      ``stamp`` = ``timestamp``.
    - RAWLASER1..4: as ROBOTLASER1 without poses; ``odometry`` from the latest ODOM line.

    ``range_min`` is 0 for all of them. Each scan's ``origin`` is ``path:line``.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        range_max: float = 80.0,
        messages: Sequence[str] = ("FLASER", "ROBOTLASER1"),
        use_poses: bool = True,
        limits: ReadLimits | None = None,
    ) -> None:
        """Read the log at ``path``.

        ``range_max`` is the sensor maximum for FLASER scans: a range at or above it is no
        return (80 m suits the SICK logs, which write 81.83 or 81.91 for no return).
        ``messages`` selects the laser messages to yield, from :data:`LASER_MESSAGES`.
        ``limits`` bounds the beams of a scan and the length of a line (:class:`ReadLimits`).
        """
        super().__init__(path, use_poses=use_poses, limits=limits)
        unknown = sorted(set(messages) - set(LASER_MESSAGES))
        if unknown:
            raise DynslamError(
                f"{self.path}: unknown laser message(s) {unknown}; known: {list(LASER_MESSAGES)}"
            )
        self.range_max = float(range_max)
        self.messages = frozenset(messages)

    def _read(self) -> Iterator[Scan]:
        latest_odometry: np.ndarray | None = None
        wanted = {name.encode(): name for name in self.messages}
        limit = self.limits.max_line_bytes
        number = 0
        stream, on_disk = _open_binary(self.path)
        with on_disk, stream:
            try:
                # readline's bound keeps a line without an end (binary garbage, a decompression
                # bomb) from being read whole.
                while raw := stream.readline(limit + 1):
                    number += 1
                    if len(raw) > limit and raw[limit:] != b"\n":
                        raise LogFormatError(
                            self.path,
                            number,
                            f"line longer than max_line_bytes = {limit} bytes "
                            "(--max-line-bytes raises the limit)",
                        )
                    first = raw.split(None, 1)
                    if not first:
                        continue
                    if first[0] == b"ODOM":
                        latest_odometry = _parse_odom(self.path, number, raw)
                        self.stats.odometry += 1
                        continue
                    name = wanted.get(first[0])
                    if name is None:
                        self.stats.skipped_lines += 1
                        continue
                    line = _Line(self.path, number, raw, name, self.limits)
                    scan = _PARSERS[name](line, self.range_max)
                    if scan.odometry is None and latest_odometry is not None:
                        scan.odometry = latest_odometry.copy()
                    self.bytes_read = on_disk.tell()
                    yield scan
            except (OSError, EOFError, zlib.error) as err:
                # A damaged or truncated gzip stream fails while reading the line after the last.
                raise LogFormatError(self.path, number + 1, f"cannot read: {err}") from err


def _format_number(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (Python's repr of floats)."""
    return repr(float(value))


def _start_and_step(scan: Scan) -> tuple[float, float]:
    """First beam angle and uniform step of ``scan``; raises if the spacing is not uniform."""
    angles = scan.angles
    if angles.size == 0:
        return 0.0, 0.0
    if angles.size == 1:
        return float(angles[0]), 0.0
    step = float(angles[-1] - angles[0]) / (angles.size - 1)
    off = float(np.max(np.abs(angles - (angles[0] + step * np.arange(angles.size)))))
    # 1e-9 rad is far below any scanner's resolution but above float64 rounding of start + i*step.
    # Written as "not <=" so that NaN angles fail too.
    if not off <= 1e-9:
        raise DynslamError(
            f"{scan.origin or f'scan {scan.index}'}: beam angles are not uniformly spaced "
            f"(off by up to {off:.3g} rad); ROBOTLASER1 needs start_angle + i * step"
        )
    return float(angles[0]), step


def _robotlaser1_line(scan: Scan, hostname: str) -> str:
    start, step = _start_and_step(scan)
    n = len(scan)
    # Invalid beams of any kind become "no return" so the re-read scan has the same valid mask.
    ranges = np.where(scan.valid, scan.ranges, scan.range_max)
    laser = scan.pose if scan.pose is not None else np.zeros(3)
    robot = scan.odometry if scan.odometry is not None else laser
    # The reader (like CARMEN's) wants finite numbers outside the ranges.
    if not np.all(np.isfinite([scan.stamp, scan.range_max, *laser, *robot])):
        raise DynslamError(
            f"{scan.origin or f'scan {scan.index}'}: ROBOTLASER1 needs a finite stamp, "
            "range_max, pose and odometry"
        )
    stamp = _format_number(scan.stamp)
    fields = [
        "ROBOTLASER1",
        "0",
        _format_number(start),
        _format_number(n * step),
        _format_number(step),
        _format_number(scan.range_max),
        "0.01",
        "0",
        str(n),
        *(_format_number(r) for r in ranges),
        "0",
        *(_format_number(v) for v in laser),
        *(_format_number(v) for v in robot),
        "0 0 0 0 0",
        stamp,
        hostname,
        stamp,
    ]
    return " ".join(fields) + "\n"


def _text_output(raw: IO[bytes], path: Path) -> IO[str]:
    """A text stream onto ``raw``, gzip-compressed when ``path`` (the final name) ends in .gz."""
    binary: IO[bytes] | gzip.GzipFile = raw
    if path.name.endswith(".gz"):
        # The header names the final file, and mtime=0 keeps the bytes reproducible.
        binary = gzip.GzipFile(filename=path.name, mode="wb", fileobj=raw, mtime=0)
    return io.TextIOWrapper(binary, encoding="ascii", newline="\n")


def write_robotlaser1(path: str | Path, scans: Iterable[Scan], hostname: str = "dynslam") -> int:
    """Write ``scans`` as a CARMEN log of ``ROBOTLASER1`` lines; gzip if ``path`` ends in ``.gz``.

    ``scans`` may be any iterable (a :class:`Dataset` too) and is consumed once, streaming. Each
    line has laser_type 0, start_angle = ``angles[0]``, angular_resolution = the beam spacing
    (which must be uniform), field_of_view = n * resolution, maximum_range = ``range_max``,
    accuracy 0.01, remission_mode 0, no remissions, the laser pose (zeros if the scan has none),
    the robot pose (the odometry, else the laser pose), zero velocities, safety distances and
    turn axis, and the stamp as both timestamp and logger_timestamp.

    The stamp, ``range_max``, pose and odometry must be finite (else :class:`DynslamError`).
    Numbers are written with Python's shortest round-trip repr, so they read back exactly.
    Beams that are not valid returns are written as ``range_max`` (read back as no return);
    ``range_min`` is not part of the format and reads back as 0. Reading the file with
    :class:`CarmenDataset` gives the same scans up to those two points.

    The file appears at ``path`` only once complete. Returns the number of scans written.
    """
    with RobotLaser1Writer(path, hostname) as out:
        for scan in scans:
            out.write(scan)
    return out.written


class RobotLaser1Writer:
    """A CARMEN log of ``ROBOTLASER1`` lines written one scan at a time (see
    :func:`write_robotlaser1` for the fields); gzip if ``path`` ends in ``.gz``.

    The lines go to ``path`` + ``.partial`` (:func:`dynslam.io.outputs.partial_path`), synced and
    renamed to ``path`` by :meth:`close` (:func:`dynslam.io.outputs.commit`), so that the previous
    file stays until the new one is complete; a failed :meth:`close` leaves the partial file
    for the caller to keep or :meth:`abort`. Used as a context manager, an exception inside the
    block or from the closing removes the partial file instead. A scan :meth:`write` refuses
    (:class:`DynslamError`) leaves the file as it was; writing errors are :class:`OSError`.
    """

    def __init__(self, path: str | Path, hostname: str = "dynslam") -> None:
        self.path = Path(path)
        if not hostname or any(c.isspace() for c in hostname):
            raise DynslamError(f"{self.path}: hostname must be one non-empty word, got {hostname!r}")
        self.hostname = hostname
        #: Scans written so far.
        self.written = 0
        self.partial = partial_path(self.path)
        raw = self.partial.open("wb")
        try:
            self._out = _text_output(raw, self.path)
            self._out.write("# CARMEN log written by dynslam\n")
            self._out.write(
                "# ROBOTLASER1 laser_type start_angle field_of_view angular_resolution"
                " maximum_range accuracy remission_mode num_readings [ranges] num_remissions"
                " [remissions] laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv"
                " forward_safety_dist side_safety_dist turn_axis timestamp hostname"
                " logger_timestamp\n"
            )
        except BaseException:
            raw.close()
            self.partial.unlink(missing_ok=True)
            raise
        self._raw = raw

    def write(self, scan: Scan) -> None:
        """Append one scan (its line is built first, so a refused scan writes nothing)."""
        self._out.write(_robotlaser1_line(scan, self.hostname))
        self.written += 1

    def flush(self) -> None:
        """Hand what is written to the operating system (all but a gzip file's trailer), so that
        a full disk shows now rather than at :meth:`close`."""
        self._out.flush()

    def close(self) -> None:
        """Finish the file and give it its name."""
        if self._raw.closed:
            return
        try:
            self._out.close()
        finally:
            self._raw.close()
        commit(self.path)

    def abort(self) -> None:
        """Close and remove the partial file; the previous file at ``path`` stays."""
        # Closing flushes, which fails again on a full disk; the file goes all the same.
        with contextlib.suppress(OSError):
            self._out.close()
        with contextlib.suppress(OSError):
            self._raw.close()
        self.partial.unlink(missing_ok=True)

    def __enter__(self) -> RobotLaser1Writer:
        return self

    def __exit__(self, kind: object, error: object, trace: object) -> None:
        if kind is not None:
            self.abort()
            return
        try:
            self.close()
        except BaseException:
            self.abort()
            raise
