"""The robot's lidar over TCP: a SICK LD-OEM client, its binary protocol and an emulator.

- :mod:`dynslam.devices.lidar.protocol`: frames, requests, scan profiles (pure, no I/O);
- :mod:`dynslam.devices.lidar.client`: :class:`LdOemClient`, streaming with reconnection;
- :mod:`dynslam.devices.lidar.emulator`: :class:`LdOemEmulator`, a TCP server streaming simulated
  scans, with fault-injection hooks for tests.
"""

from dynslam.devices.lidar.client import DeviceStatus, GlobalConfig, LdOemClient, SectorFunction, StreamStats
from dynslam.devices.lidar.emulator import LdOemEmulator
from dynslam.devices.lidar.protocol import (
    FORMAT_RANGE,
    FORMAT_RANGE_ECHO,
    Frame,
    FrameDecoder,
    LidarConnectionError,
    LidarDeviceError,
    LidarError,
    LidarProtocolError,
    LidarTimeoutError,
    MotorMode,
    Profile,
    Sector,
    SensorMode,
    TimestampUnwrapper,
    decode_frame,
    encode_frame,
    encode_profile,
    parse_profile,
)

__all__ = [
    "FORMAT_RANGE",
    "FORMAT_RANGE_ECHO",
    "DeviceStatus",
    "Frame",
    "FrameDecoder",
    "GlobalConfig",
    "LdOemClient",
    "LdOemEmulator",
    "LidarConnectionError",
    "LidarDeviceError",
    "LidarError",
    "LidarProtocolError",
    "LidarTimeoutError",
    "MotorMode",
    "Profile",
    "Sector",
    "SectorFunction",
    "SensorMode",
    "StreamStats",
    "TimestampUnwrapper",
    "decode_frame",
    "encode_frame",
    "encode_profile",
    "parse_profile",
]
