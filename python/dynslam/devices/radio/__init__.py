"""The LoRa command link to the holonomic robot (commands and replies only; no lidar data).

- :mod:`dynslam.devices.radio.frames`: frame layout (COBS, CRC-16, truncated HMAC-SHA256, counter),
  message types;
- :mod:`dynslam.devices.radio.session`: the session handshake's key schedule (HKDF-SHA256 of the
  long-term key and both ends' nonces; ``docs/command-link-session.md``);
- :mod:`dynslam.devices.radio.airtime`: LoRa airtime and the duty-cycle budget;
- :mod:`dynslam.devices.radio.keys`: the shared key from a file or ``$DYNSLAM_LORA_KEY``;
- :mod:`dynslam.devices.radio.link`: :class:`CommandLink`, the host's end;
- :mod:`dynslam.devices.radio.robot_side`: :class:`RobotEndpoint`, the robot's end (reference, simulator);
- :mod:`dynslam.devices.radio.lorasim`: a simulated modem pair as the pyserial URL ``lorasim://name``
  (registered on import of this package).
"""

from __future__ import annotations

from dynslam.devices.radio.airtime import DutyCycleBudget, DutyCycleExceeded, lora_airtime_s
from dynslam.devices.radio.frames import (
    Ack,
    AckResult,
    Counter,
    CounterFileError,
    FileCounter,
    FrameError,
    Heartbeat,
    JoinAccept,
    JoinRequest,
    Mode,
    SessionReset,
    Status,
    StatusRequest,
    Stop,
    Velocity,
    Waypoints,
    decode_frame,
    encode_frame,
)
from dynslam.devices.radio.keys import KeyFileError, generate_key, load_key, write_key_file
from dynslam.devices.radio.link import CommandLink, LinkError, LinkStats, Pending
from dynslam.devices.radio.lorasim import register
from dynslam.devices.radio.robot_side import RobotEndpoint, RobotStats, Twist

register()

__all__ = [
    "Ack",
    "AckResult",
    "CommandLink",
    "Counter",
    "CounterFileError",
    "DutyCycleBudget",
    "DutyCycleExceeded",
    "FileCounter",
    "FrameError",
    "Heartbeat",
    "JoinAccept",
    "JoinRequest",
    "KeyFileError",
    "LinkError",
    "LinkStats",
    "Mode",
    "Pending",
    "RobotEndpoint",
    "RobotStats",
    "SessionReset",
    "Status",
    "StatusRequest",
    "Stop",
    "Twist",
    "Velocity",
    "Waypoints",
    "decode_frame",
    "encode_frame",
    "generate_key",
    "load_key",
    "lora_airtime_s",
    "register",
    "write_key_file",
]
