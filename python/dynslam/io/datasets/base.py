"""The interface every log reader implements: a path, a name, statistics and a stream of scans."""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from dynslam.errors import DynslamError
from dynslam.io.datasets.footprint import Footprint
from dynslam.io.datasets.scan import Scan

__all__ = [
    "DEFAULT_MAX_BEAMS",
    "DEFAULT_MAX_LINE_BYTES",
    "MAX_STAMP",
    "Dataset",
    "ReadLimits",
    "ReadStats",
    "log_name",
    "stamp_problem",
]

# Suffixes dropped from a file name to form a dataset's short name.
_NAME_SUFFIXES = (".zip", ".gz", ".log", ".clf", ".txt", ".bag", ".npz", ".db3", ".mcap")

#: Default of :attr:`ReadLimits.max_beams`. 2D scanners give at most a few thousand beams (an
#: LD-OEM 1000 at its finest 0.0625 degrees: 5,760); 16,384 leaves room and keeps a scan, with
#: its remissions, under 1 MB of numbers.
DEFAULT_MAX_BEAMS = 16_384
#: Default of :attr:`ReadLimits.max_line_bytes` (1 MiB): a ROBOTLASER1 line of 16,384 ranges and
#: 16,384 remissions written at full precision is about 800 KB.
DEFAULT_MAX_LINE_BYTES = 1 << 20
#: Largest magnitude of a scan stamp, in seconds (about 317 years: Unix times and times since
#: the start of a run are far below). Beyond it float64 resolves less than 2 microseconds, so the
#: time between two scans, which SLAM and tracking divide by, would be noise.
MAX_STAMP = 1e10


@dataclass(frozen=True)
class ReadLimits:
    """Bounds on one scan that keep a damaged or hostile log from taking all memory.

    A scan or line beyond a limit raises :class:`~dynslam.errors.LogFormatError` naming the
    place, before the scan is parsed; the command line raises them with ``--max-beams`` and
    ``--max-line-bytes``.
    """

    #: Most beams (and, in CARMEN logs, remissions) of one scan.
    max_beams: int = DEFAULT_MAX_BEAMS
    #: Longest line of a text log, in bytes, newline excluded.
    max_line_bytes: int = DEFAULT_MAX_LINE_BYTES

    def __post_init__(self) -> None:
        for name in ("max_beams", "max_line_bytes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise DynslamError(f"{name} must be an integer >= 1, got {value!r}")


def log_name(path: str | Path) -> str:
    """Short name of the log at ``path``: the file name without its format suffixes
    (``fr079-corrected.log.gz`` -> ``fr079-corrected``); :attr:`Dataset.name`."""
    name = Path(path).name
    for suffix in _NAME_SUFFIXES:
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
    return name


def stamp_problem(stamp: float) -> str | None:
    """Why ``stamp`` (seconds) cannot be a scan's time, or None when it can: it must be finite
    and within :data:`MAX_STAMP` of zero. Readers raise with the message and the place."""
    if not math.isfinite(stamp):
        return f"stamp {stamp!r} is not a finite number"
    if abs(stamp) > MAX_STAMP:
        return f"stamp {stamp!r} is beyond {MAX_STAMP:g} s (not a time in seconds)"
    return None


@dataclass
class ReadStats:
    """What one pass over a log met. Filled in while iterating; complete once iteration ends."""

    #: Laser scans yielded.
    scans: int = 0
    #: Beams in those scans, valid or not.
    beams: int = 0
    #: Beams that are not real returns (see :attr:`Scan.valid`), summed over the scans.
    invalid_returns: int = 0
    #: Non-blank text lines skipped: comments, PARAM, SYNC, NEFF, unknown or unselected messages.
    skipped_lines: int = 0
    #: Odometry messages read (CARMEN ``ODOM`` lines, ROS ``nav_msgs/Odometry`` messages).
    odometry: int = 0
    #: Returns dropped inside the robot's footprint (also counted in ``invalid_returns``).
    footprint_returns: int = 0
    #: Scans dropped for a stamp earlier than the scan yielded before them.
    backward_stamps: int = 0
    #: Scans dropped for the same stamp as the scan yielded before them.
    duplicate_stamps: int = 0


class Dataset(ABC):
    """A laser log read as a stream of :class:`Scan`, in log order.

    Constructing a dataset only checks that the path exists; the file is read while iterating,
    so format errors surface then. Each iteration starts a new pass and resets :attr:`stats`.

    Subclasses implement :meth:`_read`; this class keeps time in order, numbers the scans,
    applies ``use_poses`` and the footprint, and keeps the statistics of the scans:

    - a scan stamped earlier than the scan yielded before it is dropped (real logs have a few)
      and counted in :attr:`ReadStats.backward_stamps`; one with the same stamp is dropped and
      counted in :attr:`ReadStats.duplicate_stamps`. SLAM and the tracker need time to run
      forward (the tracker divides by the time between scans), and every command then sees the
      same scans;
    - at the end of a pass either count, when not zero, is reported by a
      :class:`RuntimeWarning` naming the first such scan;
    - ``index`` numbers the yielded scans 0, 1, 2, ... (``origin`` says where each came from).
    """

    def __init__(
        self, path: str | Path, *, use_poses: bool = True, limits: ReadLimits | None = None
    ) -> None:
        """Open ``path`` for reading.

        ``use_poses=False`` yields every scan with ``pose`` and ``odometry`` set to None, for
        runs that must not see the log's (often already corrected) poses. ``limits`` bounds
        the size of a scan (default :class:`ReadLimits`).
        """
        self.path = Path(path)
        if not self.path.exists():
            raise DynslamError(f"{self.path}: no such file or directory")
        self.use_poses = use_poses
        #: The bounds on one scan (:class:`ReadLimits`).
        self.limits = limits if limits is not None else ReadLimits()
        self.stats = ReadStats()
        #: The robot's footprint (:class:`~dynslam.io.datasets.footprint.Footprint`), or None: its
        #: returns are masked in every scan before anything else sees it.
        self.footprint: Footprint | None = None
        #: How far into the log the pass has read, in bytes of :attr:`size_bytes` (for a gzip
        #: log, compressed bytes): for progress bars with a total and an ETA. Readers that cannot
        #: tell estimate it from the scans read.
        self.bytes_read = 0

    @property
    def size_bytes(self) -> int:
        """Size of the log on disk: the file, or every file of a bag folder."""
        if self.path.is_dir():
            return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())
        return self.path.stat().st_size

    @property
    def name(self) -> str:
        """Short name of the log: the file name without its format suffixes (:func:`log_name`)."""
        return log_name(self.path)

    def __iter__(self) -> Iterator[Scan]:
        self.stats = ReadStats()
        self.bytes_read = 0
        stats = self.stats
        last = -math.inf
        first_backward = first_duplicate = ""
        for scan in self._read():
            if scan.stamp < last:
                stats.backward_stamps += 1
                first_backward = first_backward or scan.origin
                continue
            if scan.stamp == last:
                stats.duplicate_stamps += 1
                first_duplicate = first_duplicate or scan.origin
                continue
            last = scan.stamp
            scan.index = stats.scans
            if not self.use_poses:
                scan.pose = None
                scan.odometry = None
            if self.footprint is not None:
                stats.footprint_returns += self.footprint.apply(scan)
            stats.scans += 1
            stats.beams += len(scan)
            stats.invalid_returns += scan.invalid_count
            yield scan
        if stats.backward_stamps:
            warnings.warn(
                f"{stats.backward_stamps} scans skipped for a stamp earlier than the previous "
                f"one (first: {first_backward})",
                RuntimeWarning,
                stacklevel=2,
            )
        if stats.duplicate_stamps:
            warnings.warn(
                f"{stats.duplicate_stamps} scans skipped for the same stamp as the previous one "
                f"(first: {first_duplicate})",
                RuntimeWarning,
                stacklevel=2,
            )

    @abstractmethod
    def _read(self) -> Iterator[Scan]:
        """Yield the log's scans in order; count skipped lines and odometry in ``self.stats``.

        Each scan's stamp must pass :func:`stamp_problem` and its beams number at most
        ``self.limits.max_beams``; the reader raises :class:`~dynslam.errors.LogFormatError`
        naming the place otherwise.
        """

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r})"
