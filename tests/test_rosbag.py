"""ROS 1 and ROS 2 bags: the shared real bag, and small written bags with odometry and TF."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dynslam.errors import DynslamError, LogFormatError
from dynslam.io.datasets import ReadStats, RosbagDataset, open_dataset

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared(name: str) -> Path:
    """A file of the shared real data; the test is skipped when the data is absent."""
    path = DATA / name
    if not path.exists():
        pytest.skip(f"shared data file {path} is absent")
    return path


# --- the shared real bag -----------------------------------------------------------------------


def test_people_bag_reads_1265_scans_of_512_beams() -> None:
    ds = open_dataset(shared("people-stationary-robot.bag"))
    assert isinstance(ds, RosbagDataset)
    assert ds.name == "people-stationary-robot"
    scans = list(ds)
    assert len(scans) == 1265
    assert {len(s) for s in scans} == {512}
    first = scans[0]
    assert first.range_min == pytest.approx(0.02, abs=1e-6)
    assert first.range_max == pytest.approx(5.6, abs=1e-6)
    assert first.angles[0] == pytest.approx(-math.pi / 2, abs=1e-6)
    span = math.degrees(first.angles[-1] - first.angles[0])
    assert span == pytest.approx(180.0, abs=0.5)
    assert first.stamp == pytest.approx(1403201183.698857, abs=1e-6)
    assert first.origin.endswith("people-stationary-robot.bag@/scan[0]")
    stamps = np.array([s.stamp for s in scans])
    assert np.all(np.diff(stamps) > 0)
    assert np.median(np.diff(stamps)) == pytest.approx(0.1, abs=0.005)
    # No odometry in this bag, so no poses.
    assert all(s.pose is None and s.odometry is None for s in scans)
    # "No return" is inf (426,298 beams) or NaN (4,413 beams) in this bag.
    ranges = np.concatenate([s.ranges for s in scans])
    assert np.count_nonzero(np.isinf(ranges)) == 426298
    assert np.count_nonzero(np.isnan(ranges)) == 4413
    assert ds.stats == ReadStats(
        scans=1265, beams=1265 * 512, invalid_returns=430711, skipped_lines=0, odometry=0
    )


def test_people_bag_background_is_stable() -> None:
    # The robot stands still: most beams see the same wall in most scans, which is what
    # makes this bag a labelled test for moving-object detection.
    scans = list(open_dataset(shared("people-stationary-robot.bag")))
    ranges = np.stack([s.ranges for s in scans])
    ranges = ranges[:, np.isfinite(ranges).any(axis=0)]  # beams that ever see something
    hits = np.isfinite(ranges)
    background = np.nanmedian(np.where(hits, ranges, np.nan), axis=0)
    close = np.abs(ranges - background) < 0.1
    assert np.mean(close[hits]) > 0.8


def test_people_bag_truncated_is_a_log_format_error(tmp_path: Path) -> None:
    data = shared("people-stationary-robot.bag").read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogFormatError, match=rf"{cut}: cannot read bag"):
        list(RosbagDataset(cut))


# --- written bags ------------------------------------------------------------------------------

# Odometry of base_link in odom: (time, x, y, yaw). The yaw crosses +-pi between 2 s and 3 s.
ODOM = [(1.0, 0.0, 0.0, 0.0), (2.0, 2.0, 1.0, 3.0), (3.0, 4.0, 1.0, -3.0)]
# Mounting: base_link -> mount (static), mount -> laser (static); and a dynamic odom ->
# base_link in /tf that must not be mistaken for part of the mounting.
TF_STATIC = [("base_link", "mount", 0.2, 0.1, math.pi / 2), ("mount", "laser", 0.3, 0.0, -0.25)]
TF_DYNAMIC = [("odom", "base_link", 9.0, 9.0, 1.0)]
# Scan times: before, between, across the yaw wrap, after the odometry.
SCAN_TIMES = [0.5, 1.5, 2.5, 4.0]


def quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def matrix(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def expected_odometry(t: float) -> np.ndarray:
    """Odometry interpolated by hand: linear x, y; yaw along the shorter arc; held outside."""
    times = [o[0] for o in ODOM]
    if t <= times[0]:
        return np.array(ODOM[0][1:])
    if t >= times[-1]:
        return np.array(ODOM[-1][1:])
    k = int(np.searchsorted(times, t)) - 1
    (t0, *p0), (t1, *p1) = ODOM[k], ODOM[k + 1]
    a = (t - t0) / (t1 - t0)
    turn = (p1[2] - p0[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), p0[2] + a * turn])


def expected_laser_pose(t: float) -> np.ndarray:
    m = matrix(*expected_odometry(t))
    for _parent, _child, x, y, yaw in TF_STATIC:
        m = m @ matrix(x, y, yaw)
    return np.array([m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])])


def assert_angle_close(a: float, b: float) -> None:
    assert abs((a - b + math.pi) % (2 * math.pi) - math.pi) < 1e-9


class BagBuilder:
    """Messages for one bag, written with rosbags for ROS 1 (``ros1``) or ROS 2."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1:
            # rosbags' Noetic store lacks tf2_msgs; its ROS 1 definition is this one line.
            self.store.register(
                get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE)
            )
        self.messages: list[tuple[str, str, int, object]] = []

    def _type(self, name: str) -> Callable[..., object]:
        return self.store.types[name]

    def header(self, t: float, frame: str) -> object:
        sec = math.floor(t)
        stamp = self._type("builtin_interfaces/msg/Time")(sec=sec, nanosec=round((t - sec) * 1e9))
        extra = {"seq": 0} if self.ros1 else {}
        return self._type("std_msgs/msg/Header")(stamp=stamp, frame_id=frame, **extra)

    def add(self, topic: str, msgtype: str, t: float, msg: object) -> None:
        self.messages.append((topic, msgtype, round(max(t, 0.0) * 1e9), msg))

    def scan(self, t: float, frame: str = "laser", topic: str = "/scan") -> None:
        msg = self._type("sensor_msgs/msg/LaserScan")(
            header=self.header(t, frame),
            angle_min=-1.0,
            angle_max=1.0,
            angle_increment=0.5,
            time_increment=0.0,
            scan_time=0.1,
            range_min=0.1,
            range_max=10.0,
            ranges=np.array([1.0, 2.0, np.nan, 4.0, 11.0], dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )
        self.add(topic, "sensor_msgs/msg/LaserScan", t, msg)

    def pose_msg(self, x: float, y: float, yaw: float) -> object:
        types = self._type
        return types("geometry_msgs/msg/Pose")(
            position=types("geometry_msgs/msg/Point")(x=x, y=y, z=0.0),
            orientation=types("geometry_msgs/msg/Quaternion")(*quaternion(yaw)),
        )

    def odometry(self, t: float, x: float, y: float, yaw: float, child: str = "base_link") -> None:
        types = self._type
        vector = types("geometry_msgs/msg/Vector3")
        msg = types("nav_msgs/msg/Odometry")(
            header=self.header(t, "odom"),
            child_frame_id=child,
            pose=types("geometry_msgs/msg/PoseWithCovariance")(
                pose=self.pose_msg(x, y, yaw), covariance=np.zeros(36)
            ),
            twist=types("geometry_msgs/msg/TwistWithCovariance")(
                twist=types("geometry_msgs/msg/Twist")(
                    linear=vector(x=0.0, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0)
                ),
                covariance=np.zeros(36),
            ),
        )
        self.add("/odom", "nav_msgs/msg/Odometry", t, msg)

    def tf(
        self, topic: str, t: float, transforms: list[tuple[str, str, float, float, float]]
    ) -> None:
        types = self._type
        stamped = [
            types("geometry_msgs/msg/TransformStamped")(
                header=self.header(t, parent),
                child_frame_id=child,
                transform=types("geometry_msgs/msg/Transform")(
                    translation=types("geometry_msgs/msg/Vector3")(x=x, y=y, z=0.0),
                    rotation=types("geometry_msgs/msg/Quaternion")(*quaternion(yaw)),
                ),
            )
            for parent, child, x, y, yaw in transforms
        ]
        self.add(topic, TF_MESSAGE, t, types(TF_MESSAGE)(stamped))

    def write(self, path: Path, storage: StoragePlugin = StoragePlugin.SQLITE3) -> Path:
        if self.ros1:
            writer = Ros1Writer(path)
            serialize = self.store.serialize_ros1
        else:
            writer = Ros2Writer(path, version=8, storage_plugin=storage)
            serialize = self.store.serialize_cdr
        with writer:
            connections: dict[str, object] = {}
            for topic, msgtype, stamp, msg in sorted(self.messages, key=lambda m: m[2]):
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=self.store)
                writer.write(connections[topic], stamp, serialize(msg, msgtype))
        return path


def standard_bag(ros1: bool, laser_frame: str = "laser") -> BagBuilder:
    bag = BagBuilder(ros1)
    bag.tf("/tf_static", 0.0, TF_STATIC)
    for t, x, y, yaw in ODOM:
        bag.odometry(t, x, y, yaw)
        bag.tf("/tf", t, TF_DYNAMIC)
    for t in SCAN_TIMES:
        bag.scan(t, frame=laser_frame)
    return bag


def check_standard_scans(ds: RosbagDataset) -> None:
    scans = list(ds)
    assert len(scans) == len(SCAN_TIMES)
    for scan, t in zip(scans, SCAN_TIMES):
        assert scan.stamp == pytest.approx(t, abs=1e-9)
        assert scan.angles.tolist() == [-1.0, -0.5, 0.0, 0.5, 1.0]
        assert scan.ranges.dtype == np.float64
        assert scan.valid.tolist() == [True, True, False, True, False]
        assert (scan.range_min, scan.range_max) == (pytest.approx(0.1), 10.0)
        odometry, pose = expected_odometry(t), expected_laser_pose(t)
        np.testing.assert_allclose(scan.odometry[:2], odometry[:2], atol=1e-9)
        assert_angle_close(scan.odometry[2], odometry[2])
        np.testing.assert_allclose(scan.pose[:2], pose[:2], atol=1e-9)
        assert_angle_close(scan.pose[2], pose[2])
    assert ds.stats.odometry == len(ODOM)
    assert ds.stats.scans == len(SCAN_TIMES)


def test_expected_pose_helper_is_not_trivial() -> None:
    # Guard against a test that would pass with the identity mounting.
    assert np.linalg.norm(expected_laser_pose(1.5)[:2] - expected_odometry(1.5)[:2]) > 0.3
    # Halfway between yaw 3 and -3 is pi, not 0.
    assert abs(expected_odometry(2.5)[2]) == pytest.approx(math.pi)


def test_ros1_bag_laser_pose_from_odometry_and_tf(tmp_path: Path) -> None:
    # ROS 1 frame names may carry a leading slash.
    path = standard_bag(ros1=True, laser_frame="/laser").write(tmp_path / "robot.bag")
    check_standard_scans(RosbagDataset(path))


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_ros2_bag_laser_pose_from_odometry_and_tf(tmp_path: Path, storage: StoragePlugin) -> None:
    path = standard_bag(ros1=False).write(tmp_path / "robot", storage)
    ds = open_dataset(path)
    assert isinstance(ds, RosbagDataset)
    assert ds.name == "robot"
    check_standard_scans(ds)
    # The storage file and metadata.yaml inside the bag directory open the same bag.
    (storage_file,) = [p for p in path.iterdir() if p.suffix in (".db3", ".mcap")]
    for inner in (storage_file, path / "metadata.yaml"):
        check_standard_scans(RosbagDataset(inner))
    check_standard_scans(open_dataset(storage_file))


def test_base_to_laser_option_replaces_tf(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=True)
    for t, x, y, yaw in ODOM:
        bag.odometry(t, x, y, yaw)
    bag.scan(1.5)
    path = bag.write(tmp_path / "no-tf.bag")
    with pytest.raises(LogFormatError, match="no transform chain from 'base_link'.*base_to_laser"):
        list(RosbagDataset(path))
    (scan,) = RosbagDataset(path, base_to_laser=[1.0, 0.0, 0.5])
    base = expected_odometry(1.5)
    np.testing.assert_allclose(
        scan.pose,
        [base[0] + math.cos(base[2]), base[1] + math.sin(base[2]), base[2] + 0.5],
        atol=1e-12,
    )


def test_scan_in_the_odometry_child_frame_needs_no_tf(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=False)
    for t, x, y, yaw in ODOM:
        bag.odometry(t, x, y, yaw, child="base_laser")
    bag.scan(2.0, frame="base_laser")
    (scan,) = RosbagDataset(bag.write(tmp_path / "bag"))
    np.testing.assert_allclose(scan.pose, [2.0, 1.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(scan.odometry, scan.pose)


def test_without_odometry_poses_are_none(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=True)
    bag.tf("/tf_static", 0.0, TF_STATIC)
    bag.scan(1.0)
    ds = RosbagDataset(bag.write(tmp_path / "a.bag"))
    (scan,) = ds
    assert scan.pose is None and scan.odometry is None
    assert ds.stats.odometry == 0


def test_use_poses_false(tmp_path: Path) -> None:
    path = standard_bag(ros1=True).write(tmp_path / "a.bag")
    scans = list(RosbagDataset(path, use_poses=False))
    assert len(scans) == len(SCAN_TIMES)
    assert all(s.pose is None and s.odometry is None for s in scans)


def test_zero_header_stamp_falls_back_to_bag_time(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=True)
    bag.scan(0.0)
    topic, msgtype, _stamp, msg = bag.messages[0]
    bag.messages[0] = (topic, msgtype, 7_250_000_000, msg)
    (scan,) = RosbagDataset(bag.write(tmp_path / "a.bag"))
    assert scan.stamp == 7.25


def test_topic_choice(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=True)
    bag.scan(1.0, topic="/front")
    bag.scan(2.0, topic="/rear")
    bag.scan(3.0, topic="/rear")
    path = bag.write(tmp_path / "two.bag")
    with pytest.raises(LogFormatError, match="found /front, /rear; choose one with topic="):
        list(RosbagDataset(path))
    assert [s.stamp for s in RosbagDataset(path, topic="/rear")] == [2.0, 3.0]
    assert [s.origin for s in RosbagDataset(path, topic="/rear")] == [
        f"{path}@/rear[0]",
        f"{path}@/rear[1]",
    ]
    with pytest.raises(LogFormatError, match="no sensor_msgs/msg/LaserScan topic '/scan'"):
        list(RosbagDataset(path, topic="/scan"))


def test_bag_without_laser_scans(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=True)
    bag.odometry(1.0, 0.0, 0.0, 0.0)
    path = bag.write(tmp_path / "odom-only.bag")
    with pytest.raises(
        LogFormatError, match="expected one sensor_msgs/msg/LaserScan topic, found none"
    ):
        list(RosbagDataset(path))


def test_odometry_topic_of_the_wrong_type(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=True)
    bag.scan(1.0)
    bag.scan(2.0, topic="/odom")
    path = bag.write(tmp_path / "a.bag")
    with pytest.raises(LogFormatError, match="topic '/odom' holds .*LaserScan.*not nav_msgs"):
        list(RosbagDataset(path, topic="/scan"))


def test_tf_cycle_is_reported(tmp_path: Path) -> None:
    bag = BagBuilder(ros1=True)
    bag.tf("/tf_static", 0.0, [("a", "laser", 0, 0, 0), ("laser", "a", 0, 0, 0)])
    bag.odometry(1.0, 0.0, 0.0, 0.0)
    bag.scan(1.0)
    with pytest.raises(LogFormatError, match="cycle"):
        list(RosbagDataset(bag.write(tmp_path / "a.bag")))


# --- paths that are not bags -------------------------------------------------------------------


def test_junk_bag_names_the_path(tmp_path: Path) -> None:
    path = tmp_path / "junk.bag"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(LogFormatError, match=rf"{path}: cannot read bag"):
        list(open_dataset(path))


def test_ros2_directory_with_bad_metadata(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("not: [a, rosbag2")
    with pytest.raises(LogFormatError, match="bag: cannot read bag"):
        list(open_dataset(tmp_path / "bag"))


def test_paths_that_are_not_bags(tmp_path: Path) -> None:
    with pytest.raises(DynslamError, match=r"missing\.bag: no such file"):
        open_dataset(tmp_path / "missing.bag")
    with pytest.raises(DynslamError, match="a directory, but not a ROS 2 bag"):
        open_dataset(tmp_path)
    # A lone .db3 or .mcap is read as a bag (dynslam export writes them): garbage is named.
    lone = tmp_path / "lone.db3"
    lone.write_bytes(b"")
    with pytest.raises(LogFormatError, match=rf"{lone}: cannot read bag"):
        list(open_dataset(lone))
    lone = tmp_path / "lone.mcap"
    lone.write_bytes(b"not an mcap file")
    with pytest.raises(LogFormatError, match=rf"{lone}: cannot read bag"):
        list(open_dataset(lone))
