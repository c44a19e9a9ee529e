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
fault. A NaN or infinite *range* is not an error: it is an invalid return.
"""

from __future__ import annotations

import gzip
import io
import math
import os
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO

import numpy as np

from dynslam.datasets.base import Dataset
from dynslam.datasets.scan import Scan
from dynslam.errors import DynslamError, LogFormatError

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


class _Line:
    """The fields of one log line, with parse helpers whose errors name the line and field."""

    def __init__(self, path: Path, number: int, tokens: list[str]) -> None:
        self.path = path
        self.number = number
        self.tokens = tokens

    def error(self, message: str) -> LogFormatError:
        return LogFormatError(self.path, self.number, f"{self.tokens[0]}: {message}")

    def real(self, at: int, name: str) -> float:
        """The finite number in field ``at``."""
        token = self.tokens[at]
        try:
            value = float(token)
        except ValueError:
            raise self.error(f"field '{name}': could not parse {token!r}") from None
        if not math.isfinite(value):
            raise self.error(f"field '{name}': {token!r} is not a finite number")
        return value

    def count(self, at: int, name: str) -> int:
        """The non-negative integer in field ``at``."""
        if at >= len(self.tokens):
            raise self.error(f"line ends before field '{name}'")
        token = self.tokens[at]
        try:
            value = int(token)
        except ValueError:
            raise self.error(f"field '{name}': could not parse {token!r} as a count") from None
        if value < 0:
            raise self.error(f"field '{name}': negative count {value}")
        return value

    def ranges(self, at: int, n: int, name: str) -> np.ndarray:
        """``n`` numbers from field ``at`` on; NaN and infinity are allowed (invalid returns)."""
        available = len(self.tokens) - at
        if available < n:
            raise self.error(f"expected {n} {name}, found {max(available, 0)}")
        tokens = self.tokens[at : at + n]
        try:
            return np.array(tokens, dtype=np.float64)
        except ValueError:
            pass
        # Slow path, taken only to name the culprit.
        values = np.empty(n)
        for k, token in enumerate(tokens):
            try:
                values[k] = float(token)
            except ValueError:
                raise self.error(f"field '{name}[{k}]': could not parse {token!r}") from None
        return values

    def fields(self, at: int, names: Sequence[str]) -> dict[str, float]:
        """Named numeric fields from ``at`` on (host names skipped); they must end the line."""
        found = len(self.tokens) - at
        if found != len(names):
            raise self.error(
                f"expected {len(names)} fields after the ranges ({' '.join(names)}), found {found}"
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
    available = len(line.tokens) - 2
    if n <= available < n + len(_FLASER_TAIL):
        # Count the fields first so that a wrong n is reported as such, not as an odd pose.
        raise line.error(
            f"expected {n} ranges and {len(_FLASER_TAIL)} more fields, found {available} fields"
        )
    ranges = line.ranges(2, n, "ranges")
    tail = line.fields(2 + n, _FLASER_TAIL)
    return Scan.from_start_step(
        ranges,
        -math.pi / 2.0,
        flaser_angle_step(n),
        stamp=tail["ipc_timestamp"],
        range_max=range_max,
        pose=np.array([tail["x"], tail["y"], tail["theta"]]),
        odometry=np.array([tail["odom_x"], tail["odom_y"], tail["odom_theta"]]),
        origin=line.origin,
    )


def _parse_laser(line: _Line, with_poses: bool) -> Scan:
    """A ROBOTLASER1 (``with_poses``) or RAWLASER line."""
    if len(line.tokens) <= len(_LASER_HEAD):
        raise line.error(f"line ends before field '{_LASER_HEAD[len(line.tokens) - 1]}'")
    head = {name: line.real(1 + k, name) for k, name in enumerate(_LASER_HEAD)}
    at = 1 + len(_LASER_HEAD)
    n = line.count(at, "num_readings")
    ranges = line.ranges(at + 1, n, "ranges")
    at += 1 + n
    n_remissions = line.count(at, "num_remissions")
    line.ranges(at + 1, n_remissions, "remissions")
    at += 1 + n_remissions
    tail = line.fields(at, (_ROBOTLASER1_POSES if with_poses else ()) + _TIME_TAIL)
    pose = odometry = None
    if with_poses:
        pose = np.array([tail["laser_x"], tail["laser_y"], tail["laser_theta"]])
        odometry = np.array([tail["robot_x"], tail["robot_y"], tail["robot_theta"]])
    return Scan.from_start_step(
        ranges,
        head["start_angle"],
        head["angular_resolution"],
        stamp=tail["timestamp"],
        range_max=head["maximum_range"],
        pose=pose,
        odometry=odometry,
        origin=line.origin,
    )


def _parse_odom(line: _Line) -> np.ndarray:
    if len(line.tokens) <= len(_ODOM_FIELDS):
        raise line.error(f"line ends before field '{_ODOM_FIELDS[len(line.tokens) - 1]}'")
    return np.array([line.real(1 + k, name) for k, name in enumerate(_ODOM_FIELDS)])


_PARSERS: dict[str, Callable[[_Line, float], Scan]] = {
    "FLASER": _parse_flaser,
    "ROBOTLASER1": lambda line, _range_max: _parse_laser(line, with_poses=True),
    **{
        f"RAWLASER{k}": lambda line, _range_max: _parse_laser(line, with_poses=False)
        for k in range(1, 5)
    },
}


def _open_text(path: Path) -> IO[str]:
    """``path`` as text, decompressed if it starts with the gzip magic bytes."""
    with path.open("rb") as probe:
        compressed = probe.read(2) == _GZIP_MAGIC
    # Host names are the only free text; replacing odd bytes keeps them from stopping a read.
    if compressed:
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8", errors="replace")
    return path.open(encoding="utf-8", errors="replace")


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
    ) -> None:
        """Read the log at ``path``.

        ``range_max`` is the sensor maximum for FLASER scans: a range at or above it is no
        return (80 m suits the SICK logs, which write 81.83 or 81.91 for no return).
        ``messages`` selects the laser messages to yield, from :data:`LASER_MESSAGES`.
        """
        super().__init__(path, use_poses=use_poses)
        unknown = sorted(set(messages) - set(LASER_MESSAGES))
        if unknown:
            raise DynslamError(
                f"{self.path}: unknown laser message(s) {unknown}; known: {list(LASER_MESSAGES)}"
            )
        self.range_max = float(range_max)
        self.messages = frozenset(messages)

    def _read(self) -> Iterator[Scan]:
        latest_odometry: np.ndarray | None = None
        number = 0
        with _open_text(self.path) as text:
            try:
                for number, raw in enumerate(text, start=1):
                    tokens = raw.split()
                    if not tokens:
                        continue
                    name = tokens[0]
                    if name == "ODOM":
                        latest_odometry = _parse_odom(_Line(self.path, number, tokens))
                        self.stats.odometry += 1
                        continue
                    if name not in self.messages:
                        self.stats.skipped_lines += 1
                        continue
                    scan = _PARSERS[name](_Line(self.path, number, tokens), self.range_max)
                    if scan.odometry is None and latest_odometry is not None:
                        scan.odometry = latest_odometry.copy()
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
    binary: IO[bytes] = raw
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

    The lines go to ``path`` + ``.partial``, renamed to ``path`` by :meth:`close`. Used as a
    context manager, an exception inside the block removes the partial file instead. A scan
    :meth:`write` refuses (:class:`DynslamError`) leaves the file as it was.
    """

    def __init__(self, path: str | Path, hostname: str = "dynslam") -> None:
        self.path = Path(path)
        if not hostname or any(c.isspace() for c in hostname):
            raise DynslamError(f"{self.path}: hostname must be one non-empty word, got {hostname!r}")
        self.hostname = hostname
        #: Scans written so far.
        self.written = 0
        self.partial = self.path.with_name(self.path.name + ".partial")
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

    def close(self) -> None:
        """Finish the file and give it its name."""
        if self._raw.closed:
            return
        self._out.close()
        self._raw.close()
        os.replace(self.partial, self.path)

    def abort(self) -> None:
        """Close and remove the partial file."""
        if not self._raw.closed:
            try:
                self._out.close()
            finally:
                self._raw.close()
        self.partial.unlink(missing_ok=True)

    def __enter__(self) -> RobotLaser1Writer:
        return self

    def __exit__(self, kind: object, error: object, trace: object) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()
