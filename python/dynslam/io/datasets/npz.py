"""dynslam's own recording format: all scans of a run in one compressed ``.npz``, exactly.

Keys (``n`` scans, ``m`` beams in all):

=================  ==============  ========================================================
key                dtype, shape    meaning
=================  ==============  ========================================================
``format``         str, ()         ``"dynslam-recording/1"``
``offsets``        int64, (n+1,)   scan i holds beams ``offsets[i]:offsets[i+1]``
``ranges``         float64, (m,)   all ranges, concatenated, NaN and inf kept
``angles``         float64, (m,)   all beam angles, concatenated
``stamps``         float64, (n,)   scan times
``range_min``      float64, (n,)   per scan
``range_max``      float64, (n,)   per scan
``poses``          float64, (n, 3) laser poses; rows without a pose are zero
``has_pose``       bool, (n,)      which scans have a pose
``odometry``       float64, (n, 3) odometry; rows without odometry are zero
``has_odometry``   bool, (n,)      which scans have odometry
``origins``        str, (n,)       optional: where each scan came from
=================  ==============  ========================================================

Everything round-trips bit for bit (``index`` is renumbered 0, 1, 2, ... as for every reader).
"""

from __future__ import annotations

import math
import os
import struct
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.datasets.base import MAX_STAMP, Dataset, stamp_problem
from dynslam.io.datasets.scan import Scan

__all__ = ["FORMAT_TAG", "RecordingDataset", "write_recording"]

# What a damaged archive raises from zipfile, zlib and numpy's .npy header parser (ValueError:
# a header that is not a dict; NotImplementedError: an unknown compression method; RuntimeError:
# an encrypted member; MemoryError: a size beyond the machine).
_ARCHIVE_ERRORS = (
    OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError, NotImplementedError,
    RuntimeError, struct.error, MemoryError, OverflowError,
)  # fmt: skip

# The keys of the layout (module docstring); others are not read.
_KEYS = frozenset({
    "format", "offsets", "ranges", "angles", "stamps", "range_min", "range_max", "poses",
    "has_pose", "odometry", "has_odometry", "origins",
})  # fmt: skip

#: Value of the ``format`` key; the number changes with any incompatible change of the layout.
FORMAT_TAG = "dynslam-recording/1"


def write_recording(path: str | Path, scans: Iterable[Scan]) -> int:
    """Write ``scans`` (any iterable, a :class:`Dataset` too) to the recording ``path``.

    ``path`` should end in ``.npz`` (numpy appends it otherwise). The scans are gathered in
    memory, since an ``.npz`` is written in one go; the file appears only once complete.
    Origins are stored when any scan has one (they must not contain NUL characters). A stamp
    the reader would refuse (:func:`~dynslam.io.datasets.base.stamp_problem`) raises
    :class:`DynslamError` naming the scan, and nothing is written. Returns the number of scans
    written.
    """
    path = Path(path)
    ranges: list[np.ndarray] = []
    angles: list[np.ndarray] = []
    stamps: list[float] = []
    range_min: list[float] = []
    range_max: list[float] = []
    poses: list[np.ndarray] = []
    odometry: list[np.ndarray] = []
    has_pose: list[bool] = []
    has_odometry: list[bool] = []
    origins: list[str] = []
    zero = np.zeros(3)
    for scan in scans:
        problem = stamp_problem(scan.stamp)
        if problem is not None:
            raise DynslamError(f"{scan.origin or f'scan {len(stamps)}'}: {problem}; {path} not written")
        ranges.append(scan.ranges)
        angles.append(scan.angles)
        stamps.append(scan.stamp)
        range_min.append(scan.range_min)
        range_max.append(scan.range_max)
        has_pose.append(scan.pose is not None)
        poses.append(zero if scan.pose is None else scan.pose)
        has_odometry.append(scan.odometry is not None)
        odometry.append(zero if scan.odometry is None else scan.odometry)
        origins.append(scan.origin)
    sizes = np.array([r.size for r in ranges], dtype=np.int64)
    # Values typed Any: numpy's stub checks **arrays against savez's allow_pickle: bool too.
    arrays: dict[str, Any] = {
        "format": np.array(FORMAT_TAG),
        "offsets": np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
        "ranges": np.concatenate(ranges) if ranges else np.zeros(0),
        "angles": np.concatenate(angles) if angles else np.zeros(0),
        "stamps": np.array(stamps, dtype=np.float64),
        "range_min": np.array(range_min, dtype=np.float64),
        "range_max": np.array(range_max, dtype=np.float64),
        "poses": np.array(poses, dtype=np.float64).reshape(-1, 3),
        "has_pose": np.array(has_pose, dtype=bool),
        "odometry": np.array(odometry, dtype=np.float64).reshape(-1, 3),
        "has_odometry": np.array(has_odometry, dtype=bool),
    }
    if any(origins):
        # numpy's fixed-width strings drop trailing NULs, so such an origin would not round-trip.
        if any("\0" in origin for origin in origins):
            raise DynslamError(f"{path}: scan origins must not contain NUL characters")
        arrays["origins"] = np.array(origins, dtype=str)
    partial = path.with_name(path.name + ".partial")
    try:
        # A file object keeps numpy from appending ".npz" to the temporary name.
        with partial.open("wb") as out:
            np.savez_compressed(out, **arrays)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return len(stamps)


class RecordingDataset(Dataset):
    """A recording written by :func:`write_recording`.

    The whole file is loaded and checked when iteration starts; a missing key, a wrong format
    tag, inconsistent shapes, a scan of more than ``limits.max_beams`` beams or a stamp that
    :func:`~dynslam.io.datasets.base.stamp_problem` refuses raise
    :class:`~dynslam.errors.LogFormatError` naming the file and the key. Every array's size is
    checked from its header before it is read, so a damaged header cannot make the reader take
    more memory than the archive's data. Keys beyond the layout are not read. Each scan's
    ``origin`` is the stored one, else ``path[i]``.
    """

    def _read(self) -> Iterator[Scan]:
        data = self._load()
        # Loaded whole: the file is read.
        self.bytes_read = self.size_bytes
        offsets = data["offsets"]
        origins = data.get("origins")
        for i in range(offsets.size - 1):
            lo, hi = int(offsets[i]), int(offsets[i + 1])
            origin = str(origins[i]) if origins is not None else ""
            yield Scan(
                ranges=data["ranges"][lo:hi].copy(),
                angles=data["angles"][lo:hi].copy(),
                stamp=float(data["stamps"][i]),
                range_min=float(data["range_min"][i]),
                range_max=float(data["range_max"][i]),
                pose=data["poses"][i].copy() if data["has_pose"][i] else None,
                odometry=data["odometry"][i].copy() if data["has_odometry"][i] else None,
                origin=origin or f"{self.path}[{i}]",
            )

    def _fail(self, key: str, message: str) -> LogFormatError:
        return LogFormatError(self.path, None, f"key '{key}': {message}")

    def _load(self) -> dict[str, np.ndarray]:
        # np.load would take a .npy or a pickle too; a recording is always a zip archive.
        if not zipfile.is_zipfile(self.path):
            raise LogFormatError(self.path, None, "not a dynslam recording (not an .npz archive)")
        try:
            with zipfile.ZipFile(self.path) as archive:
                return self._load_archive(archive)
        except LogFormatError:
            raise
        except _ARCHIVE_ERRORS as err:
            raise LogFormatError(self.path, None, f"damaged recording: {err}") from err

    def _load_archive(self, archive: zipfile.ZipFile) -> dict[str, np.ndarray]:
        members = {
            info.filename[: -len(".npy")]: info
            for info in archive.infolist()
            if info.filename[: -len(".npy")] in _KEYS and info.filename.endswith(".npy")
        }
        headers = {key: self._header(archive, key, info) for key, info in members.items()}

        def kind_and_shape(key: str) -> tuple[np.dtype, tuple[int, ...]]:
            if key not in headers:
                raise self._fail(key, "missing" + (" (not a dynslam recording)" if key == "format" else ""))
            return headers[key]

        def load(key: str) -> np.ndarray:
            with archive.open(members[key]) as stream:
                return np.lib.format.read_array(stream, allow_pickle=False)

        dtype, shape = kind_and_shape("format")
        if dtype.kind != "U" or shape != ():
            raise self._fail("format", f"expected {FORMAT_TAG!r}, found {dtype} {shape}")
        tag = load("format")
        if str(tag) != FORMAT_TAG:
            raise self._fail("format", f"expected {FORMAT_TAG!r}, found {str(tag)!r}")
        dtype, shape = kind_and_shape("offsets")
        if dtype.kind not in "iu" or len(shape) != 1 or shape[0] == 0:
            raise self._fail("offsets", f"expected 1-D integers, found {dtype} {shape}")
        offsets = load("offsets")
        if offsets[0] != 0 or np.any(offsets[1:] < offsets[:-1]) or offsets[-1] > np.iinfo(np.int64).max:
            raise self._fail("offsets", "must start at 0 and never decrease")
        offsets = offsets.astype(np.int64)
        sizes = np.diff(offsets)
        if sizes.size and sizes.max() > self.limits.max_beams:
            i = int(np.argmax(sizes))
            raise self._fail(
                "offsets",
                f"scan {i} has {int(sizes[i])} beams, more than max_beams = "
                f"{self.limits.max_beams} (--max-beams raises the limit)",
            )
        n = offsets.size - 1
        m = int(offsets[-1])
        expected: dict[str, tuple[str, tuple[int, ...]]] = {
            "ranges": ("f", (m,)),
            "angles": ("f", (m,)),
            "stamps": ("f", (n,)),
            "range_min": ("f", (n,)),
            "range_max": ("f", (n,)),
            "poses": ("f", (n, 3)),
            "has_pose": ("b", (n,)),
            "odometry": ("f", (n, 3)),
            "has_odometry": ("b", (n,)),
        }
        if "origins" in headers:
            expected["origins"] = ("U", (n,))
        # Every header before any data: a wrong shape must not cost the reading of the others.
        for key, (kind, shape) in expected.items():
            if key not in headers:
                raise self._fail(key, "missing")
            dtype, found = headers[key]
            if dtype.kind != kind or found != shape:
                raise self._fail(key, f"expected kind {kind!r} shape {shape}, found {dtype} {found}")
        data = {"format": tag, "offsets": offsets}
        data.update({key: load(key) for key in expected})
        stamps = data["stamps"]
        bad = ~(np.abs(stamps) <= MAX_STAMP)
        if bad.any():
            i = int(np.argmax(bad))
            raise self._fail("stamps", f"scan {i}: {stamp_problem(float(stamps[i]))}")
        return data

    def _header(
        self, archive: zipfile.ZipFile, key: str, info: zipfile.ZipInfo
    ) -> tuple[np.dtype, tuple[int, ...]]:
        """The dtype and shape the ``.npy`` header of ``key`` declares, after checking that the
        archive holds that many bytes for it."""
        with archive.open(info) as stream:
            version = np.lib.format.read_magic(stream)
            if version == (1, 0):
                shape, _fortran, dtype = np.lib.format.read_array_header_1_0(stream)
            elif version == (2, 0):
                shape, _fortran, dtype = np.lib.format.read_array_header_2_0(stream)
            else:
                raise self._fail(key, f"unsupported .npy version {version}")
            header = stream.tell()
        if dtype.hasobject:
            raise self._fail(key, "holds Python objects (a recording has none)")
        declared = math.prod(shape) * dtype.itemsize
        if declared > info.file_size - header:
            raise self._fail(
                key, f"its header declares {declared} bytes, the archive holds {info.file_size - header}"
            )
        return dtype, tuple(shape)
