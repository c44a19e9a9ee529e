"""Laser logs in and out: one reader per format behind :class:`Dataset`, and the writers.

:func:`open_dataset` picks the reader from the path.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from dynslam.errors import DynslamError
from dynslam.io.datasets.base import (
    DEFAULT_MAX_BEAMS,
    DEFAULT_MAX_LINE_BYTES,
    MAX_STAMP,
    Dataset,
    ReadLimits,
    ReadStats,
    log_name,
)
from dynslam.io.datasets.carmen import CarmenDataset, RobotLaser1Writer, flaser_angle_step, write_robotlaser1
from dynslam.io.datasets.footprint import Footprint
from dynslam.io.datasets.npz import FORMAT_TAG, RecordingDataset, write_recording
from dynslam.io.datasets.rosbag import PersonLabel, RosbagDataset, read_person_labels, unpacked_bag
from dynslam.io.datasets.scan import Scan

__all__ = [
    "DEFAULT_MAX_BEAMS",
    "DEFAULT_MAX_LINE_BYTES",
    "FORMAT_TAG",
    "MAX_STAMP",
    "CarmenDataset",
    "Dataset",
    "Footprint",
    "ReadLimits",
    "ReadStats",
    "RecordingDataset",
    "RobotLaser1Writer",
    "PersonLabel",
    "RosbagDataset",
    "Scan",
    "flaser_angle_step",
    "log_name",
    "open_dataset",
    "read_person_labels",
    "unpacked_bag",
    "write_recording",
    "write_robotlaser1",
]


def open_dataset(path: str | PathLike[str], footprint: Footprint | None = None, **options: object) -> Dataset:
    """The reader for the log at ``path``, given ``options`` (keyword arguments of that reader).

    ``footprint`` masks the robot's own returns in every scan (:class:`Footprint`). Every
    reader takes ``use_poses`` and ``limits`` (:class:`ReadLimits`).

    - ``.npz``: :class:`RecordingDataset`, dynslam's own recordings;
    - ``.bag``: :class:`RosbagDataset` (ROS 1); ``.zip`` holding one ``.bag``: the same, unpacked
      once into the cache folder (:func:`unpacked_bag`);
    - a directory holding ``metadata.yaml``, or a ``.db3``/``.mcap`` file: :class:`RosbagDataset`
      (ROS 2);
    - anything else (``.log``, ``.clf``, ``.gz``, ``.txt``, ...): :class:`CarmenDataset`.

    A missing path, or a directory that is not a ROS 2 bag, raises
    :class:`~dynslam.errors.DynslamError` naming the path.
    """
    dataset = _reader(Path(path), **options)
    dataset.footprint = footprint
    return dataset


def _reader(path: Path, **options: object) -> Dataset:
    if not path.exists():
        raise DynslamError(f"{path}: no such file or directory")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise DynslamError(
                f"{path}: a directory, but not a ROS 2 bag (it has no metadata.yaml)"
            )
        return RosbagDataset(path, **options)  # type: ignore[arg-type]
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return RecordingDataset(path, **options)  # type: ignore[arg-type]
    if suffix in (".bag", ".db3", ".mcap", ".zip"):
        return RosbagDataset(path, **options)  # type: ignore[arg-type]
    return CarmenDataset(path, **options)  # type: ignore[arg-type]
