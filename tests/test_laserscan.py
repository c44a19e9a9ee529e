"""Scan.from_laserscan: scans from anything shaped like a sensor_msgs/LaserScan message."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from dynslam.errors import DynslamError
from dynslam.io.datasets import Scan, open_dataset

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _message(**changes: object) -> SimpleNamespace:
    fields: dict[str, object] = dict(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=1_700_000_000, nanosec=250_000_000), frame_id="laser"),
        angle_min=-math.pi / 2,
        angle_max=math.pi / 2,
        angle_increment=math.pi / 4,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.05,
        range_max=10.0,
        ranges=[1.0, 2.0, float("inf"), 0.0, 3.0],
        intensities=[],
    )
    fields.update(changes)
    return SimpleNamespace(**fields)


def test_from_a_plain_object() -> None:
    scan = Scan.from_laserscan(_message(), pose=[1.0, 2.0, 0.5])
    assert scan.stamp == pytest.approx(1_700_000_000.25)
    np.testing.assert_allclose(scan.angles, np.arange(5) * math.pi / 4 - math.pi / 2)
    assert scan.range_min == 0.05 and scan.range_max == 10.0
    assert scan.valid.tolist() == [True, True, False, False, True]
    np.testing.assert_array_equal(scan.pose, [1.0, 2.0, 0.5])
    assert Scan.from_laserscan(_message()).pose is None
    # ROS 1 stamps, a stamp in seconds, a stamp given by hand.
    ros1 = _message(header=SimpleNamespace(stamp=SimpleNamespace(secs=5, nsecs=500_000_000)))
    assert Scan.from_laserscan(ros1).stamp == 5.5
    assert Scan.from_laserscan(_message(header=SimpleNamespace(stamp=7.25))).stamp == 7.25
    assert Scan.from_laserscan(_message(), stamp=3.0).stamp == 3.0
    with pytest.raises(DynslamError, match="SimpleNamespace has no angle_increment"):
        Scan.from_laserscan(SimpleNamespace(**{k: v for k, v in vars(_message()).items() if k != "angle_increment"}))
    with pytest.raises(DynslamError, match="has no header.stamp"):
        Scan.from_laserscan(_message(header=SimpleNamespace()))


@pytest.mark.skipif(not (DATA / "people-stationary-robot.bag").is_file(), reason="no shared data")
def test_a_real_message_gives_the_readers_scan() -> None:
    from rosbags.highlevel import AnyReader

    from dynslam.perception.detection import Detector, DetectorConfig

    bag = DATA / "people-stationary-robot.bag"
    expected = []
    for scan in open_dataset(bag):
        expected.append(scan)
        if len(expected) == 30:
            break
    detector = Detector(DetectorConfig())
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/scan"]
        for k, (connection, _t, raw) in enumerate(reader.messages(connections=connections)):
            if k == len(expected):
                break
            msg = reader.deserialize(raw, connection.msgtype)  # a rosbags LaserScan
            scan = Scan.from_laserscan(msg, pose=np.zeros(3))
            np.testing.assert_array_equal(scan.ranges, expected[k].ranges)
            np.testing.assert_array_equal(scan.angles, expected[k].angles)
            assert scan.stamp == expected[k].stamp
            assert (scan.range_min, scan.range_max) == (expected[k].range_min, expected[k].range_max)
            detector.update(scan, scan.pose)  # what an rclpy node's callback does
