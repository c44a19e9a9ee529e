"""The interface every log reader implements: a path, a name, statistics and a stream of scans."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from dynslam.datasets.scan import Scan
from dynslam.errors import DynslamError

__all__ = ["Dataset", "ReadStats"]

# Suffixes dropped from a file name to form a dataset's short name.
_NAME_SUFFIXES = (".zip", ".gz", ".log", ".clf", ".txt", ".bag", ".npz", ".db3", ".mcap")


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


class Dataset(ABC):
    """A laser log read as a stream of :class:`Scan`, in log order.

    Constructing a dataset only checks that the path exists; the file is read while iterating,
    so format errors surface then. Each iteration starts a new pass and resets :attr:`stats`.

    Subclasses implement :meth:`_read`; this class numbers the scans (``index`` 0, 1, 2, ...),
    applies ``use_poses`` and keeps the statistics of the scans.
    """

    def __init__(self, path: str | Path, *, use_poses: bool = True) -> None:
        """Open ``path`` for reading.

        ``use_poses=False`` yields every scan with ``pose`` and ``odometry`` set to None, for
        runs that must not see the log's (often already corrected) poses.
        """
        self.path = Path(path)
        if not self.path.exists():
            raise DynslamError(f"{self.path}: no such file or directory")
        self.use_poses = use_poses
        self.stats = ReadStats()
        #: The robot's footprint (:class:`~dynslam.datasets.footprint.Footprint`), or None: its
        #: returns are masked in every scan before anything else sees it.
        self.footprint = None

    @property
    def name(self) -> str:
        """Short name of the log: the file name without its format suffixes."""
        name = self.path.name
        for suffix in _NAME_SUFFIXES:
            if name.endswith(suffix) and len(name) > len(suffix):
                name = name[: -len(suffix)]
        return name

    def __iter__(self) -> Iterator[Scan]:
        self.stats = ReadStats()
        for index, scan in enumerate(self._read()):
            scan.index = index
            if not self.use_poses:
                scan.pose = None
                scan.odometry = None
            if self.footprint is not None:
                self.stats.footprint_returns += self.footprint.apply(scan)
            self.stats.scans += 1
            self.stats.beams += len(scan)
            self.stats.invalid_returns += scan.invalid_count
            yield scan

    @abstractmethod
    def _read(self) -> Iterator[Scan]:
        """Yield the log's scans in order; count skipped lines and odometry in ``self.stats``."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r})"
