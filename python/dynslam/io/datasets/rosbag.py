"""ROS 1 and ROS 2 bags: ``sensor_msgs/LaserScan`` with the laser pose from odometry and TF.

Bags are read with ``rosbags.highlevel.AnyReader``, so no ROS installation is needed.
"""

from __future__ import annotations

import hashlib
import math
import os
import struct
import tempfile
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.typesys import Stores, get_typestore

from dynslam.errors import DynslamError, LogFormatError
from dynslam.geometry import compose, wrap
from dynslam.io.datasets.base import Dataset, ReadLimits
from dynslam.io.datasets.scan import Scan

__all__ = ["PersonLabel", "RosbagDataset", "read_person_labels", "unpacked_bag"]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
# Static transforms first: they win over /tf for the same child frame.
_TF_TOPICS = ("/tf_static", "/tf")
# Frame of the robot when the odometry messages leave child_frame_id empty.
_DEFAULT_BASE_FRAME = "base_link"
_ROS2_STORAGE_SUFFIXES = (".db3", ".mcap")
# What rosbags raises for unreadable or damaged bags (struct.error: a truncated ROS 1 record;
# UnicodeError: a ROS 1 header that is not text).
_BAG_ERRORS = (
    AnyReaderError, Ros1ReaderError, Ros2ReaderError, OSError, EOFError, struct.error, UnicodeError,
)  # fmt: skip


def _yaw(q: object) -> float:
    """Rotation about z of the quaternion ``q`` (with fields x, y, z, w)."""
    x, y, z, w = q.x, q.y, q.z, q.w  # type: ignore[attr-defined]
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _stamp(header: object, bag_time_ns: int) -> float:
    """Header time in seconds; the bag's receive time when the header was left at zero."""
    t = header.stamp  # type: ignore[attr-defined]
    sec, nanosec = (t.sec, t.nanosec) if t.sec or t.nanosec else divmod(bag_time_ns, 10**9)
    return sec + nanosec * 1e-9


def _frame(name: str) -> str:
    """A TF frame name without the leading slash that ROS 1 tolerated."""
    return name.lstrip("/")


def _cache_root() -> Path:
    """Where zipped bags are unpacked: ``$DYNSLAM_CACHE``, else the user's cache folder."""
    explicit = os.environ.get("DYNSLAM_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "dynslam"


def unpacked_bag(path: str | Path) -> Path:
    """The ROS 1 bag inside the zip file ``path``, unpacked once into the cache folder.

    Published bags often come zipped; a bag must be seekable, so it is unpacked, never read in
    place. The unpacked copy is keyed by the zip's name, size and modification time, written under
    a temporary name and renamed when complete, so an interrupted unpack never leaves a half bag
    that a later run would trust. The zip must hold exactly one ``.bag``.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            bags = [m for m in archive.infolist() if m.filename.endswith(".bag") and not m.is_dir()]
            if len(bags) != 1:
                names = ", ".join(m.filename for m in bags) or "none"
                raise LogFormatError(path, None, f"expected one .bag in the zip, found {names}")
            member = bags[0]
            stat = path.stat()
            key = hashlib.sha256(
                f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{member.filename}|{member.CRC}".encode()
            ).hexdigest()[:16]
            target = _cache_root() / "bags" / key / Path(member.filename).name
            if target.is_file() and target.stat().st_size == member.file_size:
                return target
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=target.parent, suffix=".part")
            try:
                with os.fdopen(fd, "wb") as out, archive.open(member) as src:
                    while chunk := src.read(1 << 20):
                        out.write(chunk)
                os.replace(tmp, target)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
            return target
    except zipfile.BadZipFile as err:
        raise LogFormatError(path, None, f"not a readable zip file: {err}") from err
    except OSError as err:
        raise DynslamError(f"{path}: cannot unpack the bag: {err}") from err


def _interpolate_pose(times: np.ndarray, poses: np.ndarray, t: float) -> np.ndarray:
    """The pose at time ``t`` from poses (k, 3) at increasing ``times`` (k,).

    Linear in x and y, along the shorter arc in theta; outside ``times`` the nearest pose is held.
    """
    if t <= times[0]:
        return poses[0].copy()
    if t >= times[-1]:
        return poses[-1].copy()
    hi = int(np.searchsorted(times, t, side="right"))
    lo = hi - 1
    span = times[hi] - times[lo]
    alpha = (t - times[lo]) / span if span > 0 else 0.0
    p0, p1 = poses[lo], poses[hi]
    xy = p0[:2] + alpha * (p1[:2] - p0[:2])
    theta = wrap(p0[2] + alpha * wrap(p1[2] - p0[2]))
    return np.array([xy[0], xy[1], theta])


class RosbagDataset(Dataset):
    """``sensor_msgs/LaserScan`` messages of one topic of a ROS 1 or ROS 2 bag.

    ``path`` is a ROS 1 ``.bag`` file or a ROS 2 bag: its directory (with ``metadata.yaml``), or
    a ``.db3``/``.mcap`` file or the ``metadata.yaml`` inside that directory.

    Scan fields: ``ranges`` as float64, angles ``angle_min + i * angle_increment``,
    ``range_min``/``range_max`` from the message, ``stamp`` = header stamp in seconds (the bag
    time if the header stamp is zero), ``origin`` = ``path@topic[k]``.

    Poses are "laser pose in the odometry frame": when the bag has ``nav_msgs/Odometry`` on
    ``odom_topic``, ``odometry`` is the odometry pose (x, y, yaw) interpolated at the scan stamp
    and ``pose`` is that composed with the fixed robot→laser mounting, from the transform chain
    in ``/tf_static`` (else ``/tf``, first value of each transform) that leads from the
    odometry's ``child_frame_id`` (``base_link`` if empty) to the scan's ``header.frame_id``
    (planar part only: x, y and yaw), or from ``base_to_laser`` when given. Interpolation is
    linear in x and y and along the shorter arc in yaw; before the first or after the last
    odometry message the nearest one is held. Without odometry both are None.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        topic: str | None = None,
        odom_topic: str = "/odom",
        base_to_laser: Sequence[float] | None = None,
        use_poses: bool = True,
        limits: ReadLimits | None = None,
    ) -> None:
        """Read the bag at ``path``.

        ``topic`` picks the LaserScan topic; None takes the only one (an error lists them if
        there are several). ``odom_topic`` is where odometry is looked for; a bag without it
        gives scans without poses. ``base_to_laser`` ([x, y, yaw] of the laser in the
        odometry's child frame) replaces the lookup in TF. ``limits`` bounds the beams of a
        scan (:class:`~dynslam.io.datasets.ReadLimits`).
        """
        super().__init__(path, use_poses=use_poses, limits=limits)
        self.topic = topic
        self.odom_topic = odom_topic
        self.base_to_laser = (
            None
            if base_to_laser is None
            else np.asarray(base_to_laser, dtype=np.float64).reshape(3)
        )
        self._bag_paths = [self._bag_path()]

    def _bag_path(self) -> Path:
        path = self.path
        if path.is_file() and path.suffix == ".zip":
            return unpacked_bag(path)
        if path.is_file() and path.suffix == ".bag":
            return path
        if path.is_file() and (
            path.suffix in _ROS2_STORAGE_SUFFIXES or path.name == "metadata.yaml"
        ):
            if (path.parent / "metadata.yaml").is_file():
                path = path.parent
            elif path.suffix in _ROS2_STORAGE_SUFFIXES:
                # A lone .mcap or .db3 (as `dynslam export` writes): rosbags reads it as a bag.
                return path
        if path.is_dir() and (path / "metadata.yaml").is_file():
            return path
        raise DynslamError(
            f"{self.path}: not a ROS bag (expected a ROS 1 .bag file, a .bag.zip, or a ROS 2 bag "
            "directory with metadata.yaml)"
        )

    def _fail(self, message: str) -> LogFormatError:
        return LogFormatError(self.path, None, message)

    def _read(self) -> Iterator[Scan]:
        try:
            # Bags recorded without message definitions (some ROS 2 ones) need a default store.
            with AnyReader(
                self._bag_paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE)
            ) as bag:
                yield from self._read_bag(bag)
        except _BAG_ERRORS as err:
            raise self._fail(f"cannot read bag: {err}") from err

    def _scan_connections(self, bag: AnyReader) -> tuple[str, list[Connection]]:
        scan_topics = sorted({c.topic for c in bag.connections if c.msgtype == LASER_SCAN})
        if self.topic is None:
            if len(scan_topics) != 1:
                found = ", ".join(scan_topics) if scan_topics else "none"
                raise self._fail(
                    f"expected one {LASER_SCAN} topic, found {found}; choose one with topic="
                )
            topic = scan_topics[0]
        elif self.topic in scan_topics:
            topic = self.topic
        else:
            raise self._fail(
                f"no {LASER_SCAN} topic {self.topic!r}; LaserScan topics: "
                f"{', '.join(scan_topics) or 'none'}"
            )
        return topic, [c for c in bag.connections if c.topic == topic]

    def _read_bag(self, bag: AnyReader) -> Iterator[Scan]:
        topic, connections = self._scan_connections(bag)
        odometry = self._read_odometry(bag) if self.use_poses else None
        # Odometry and TF get passes of their own first, so that the scans then stream in one.
        parents = self._read_tf(bag) if odometry is not None and self.base_to_laser is None else {}
        mounts: dict[str, np.ndarray] = {}
        # The bag's bytes are mostly its scans: progress by the share of them read.
        total = max(sum(c.msgcount for c in connections), 1)
        size = self.size_bytes
        for k, (connection, bag_time, raw) in enumerate(bag.messages(connections=connections)):
            self.bytes_read = size * (k + 1) // total
            # A sensor_msgs/LaserScan (rosbags types it as object).
            msg: Any = bag.deserialize(raw, connection.msgtype)
            stamp = _stamp(msg.header, bag_time)
            if len(msg.ranges) > self.limits.max_beams:
                raise self._fail(
                    f"{topic}[{k}]: {len(msg.ranges)} beams, more than max_beams = "
                    f"{self.limits.max_beams} (--max-beams raises the limit)"
                )
            base = pose = None
            if odometry is not None:
                times, poses, base_frame = odometry
                base = _interpolate_pose(times, poses, stamp)
                frame = _frame(msg.header.frame_id)
                if frame not in mounts:
                    mounts[frame] = self._mount(parents, base_frame, frame)
                pose = compose(base, mounts[frame])
            yield Scan.from_start_step(
                np.asarray(msg.ranges, dtype=np.float64),
                float(msg.angle_min),
                float(msg.angle_increment),
                stamp=stamp,
                range_min=float(msg.range_min),
                range_max=float(msg.range_max),
                pose=pose,
                odometry=base,
                origin=f"{self.path}@{topic}[{k}]",
            )

    def _read_odometry(self, bag: AnyReader) -> tuple[np.ndarray, np.ndarray, str] | None:
        """Times, (k, 3) poses sorted by time, and the robot frame, or None without odometry."""
        connections = [c for c in bag.connections if c.topic == self.odom_topic]
        if not connections:
            return None
        wrong = {c.msgtype for c in connections} - {ODOMETRY}
        if wrong:
            raise self._fail(f"topic {self.odom_topic!r} holds {sorted(wrong)}, not {ODOMETRY}")
        times: list[float] = []
        poses: list[tuple[float, float, float]] = []
        base_frame = ""
        for connection, bag_time, raw in bag.messages(connections=connections):
            msg: Any = bag.deserialize(raw, connection.msgtype)
            p = msg.pose.pose
            times.append(_stamp(msg.header, bag_time))
            poses.append((p.position.x, p.position.y, _yaw(p.orientation)))
            base_frame = base_frame or _frame(msg.child_frame_id)
        self.stats.odometry += len(times)
        if not times:
            return None
        order = np.argsort(times, kind="stable")
        return (
            np.asarray(times)[order],
            np.asarray(poses, dtype=np.float64)[order],
            base_frame or _DEFAULT_BASE_FRAME,
        )

    def _mount(
        self, parents: dict[str, tuple[str, np.ndarray]], base_frame: str, laser_frame: str
    ) -> np.ndarray:
        """Pose [x, y, yaw] of ``laser_frame`` in ``base_frame``, from the TF ``parents``."""
        if self.base_to_laser is not None:
            return self.base_to_laser
        pose = np.zeros(3)
        frame = laser_frame
        seen = {frame}
        # Walk up from the laser: pose = T(parent <- frame) * pose at each step.
        while frame != base_frame:
            if frame not in parents:
                raise self._fail(
                    f"no transform chain from {base_frame!r} (odometry child frame) to "
                    f"{laser_frame!r} (scan frame) in {' or '.join(_TF_TOPICS)}; "
                    "give base_to_laser=[x, y, yaw]"
                )
            parent, offset = parents[frame]
            pose = compose(offset, pose)
            frame = parent
            if frame in seen:
                raise self._fail(f"TF frames form a cycle through {frame!r}")
            seen.add(frame)
        return pose

    def _read_tf(self, bag: AnyReader) -> dict[str, tuple[str, np.ndarray]]:
        """For each child frame: its parent and its pose [x, y, yaw] in the parent."""
        parents: dict[str, tuple[str, np.ndarray]] = {}
        for tf_topic in _TF_TOPICS:
            connections = [
                c for c in bag.connections if c.topic == tf_topic and c.msgtype == TF_MESSAGE
            ]
            if not connections:
                continue
            for connection, _bag_time, raw in bag.messages(connections=connections):
                tf: Any = bag.deserialize(raw, connection.msgtype)
                for transform in tf.transforms:
                    child = _frame(transform.child_frame_id)
                    if child in parents:
                        continue
                    t = transform.transform
                    parents[child] = (
                        _frame(transform.header.frame_id),
                        np.array([t.translation.x, t.translation.y, _yaw(t.rotation)]),
                    )
        return parents


@dataclass(frozen=True)
class PersonLabel:
    """One hand-clicked person position of a labelled bag."""

    #: Bag time of the label message (s).
    stamp: float
    #: The person's id.
    person: int
    #: Position in the sensor (laser) frame of the scan it was clicked in (m).
    x: float
    y: float


def read_person_labels(path: str | Path, topic: str = "/ground_truth_people_tracks") -> list[PersonLabel]:
    """The person labels on ``topic`` of a ROS 1 bag (or .bag.zip), in time order.

    The messages need ``id`` and ``pose.position`` (``leg_tracker/msg/Person``, whose definition
    the annotated bags carry). The positions are in the laser frame, as clicked; the stamp is the
    bag time, which matches the clicked scan's time within a few tens of milliseconds.
    """
    path = Path(path)
    bag_path = unpacked_bag(path) if path.suffix == ".zip" else path
    labels: list[PersonLabel] = []
    try:
        with AnyReader([bag_path]) as bag:
            connections = [c for c in bag.connections if c.topic == topic]
            if not connections:
                raise LogFormatError(path, None, f"no topic {topic!r} with person labels")
            for connection, bag_time, raw in bag.messages(connections=connections):
                msg: Any = bag.deserialize(raw, connection.msgtype)
                try:
                    position = msg.pose.position
                    label = PersonLabel(bag_time * 1e-9, int(msg.id), float(position.x), float(position.y))
                except AttributeError as err:
                    raise LogFormatError(
                        path, None, f"{topic}: {connection.msgtype} has no id and pose.position ({err})"
                    ) from err
                if not (math.isfinite(label.x) and math.isfinite(label.y)):
                    raise LogFormatError(path, None, f"{topic}: label at {label.stamp:.3f} s is not finite")
                labels.append(label)
    except _BAG_ERRORS as err:
        raise LogFormatError(path, None, f"cannot read bag: {err}") from err
    labels.sort(key=lambda label: label.stamp)
    return labels
