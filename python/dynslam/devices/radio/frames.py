"""Frames of the LoRa command link: COBS framing, CRC-16, a truncated HMAC and a frame counter.

Frame layout (all multi-byte integers little-endian)::

    offset  size  field
    0       1     version (1)
    1       1     message type (0x01..0x7F: host -> robot, 0x81..0xFF: robot -> host)
    2       4     counter, u32, strictly increasing per sender and session (0 is never sent)
    6       n     payload (0..40 bytes, layout per type, see the message classes)
    6+n     8     tag = HMAC-SHA256(key, b"dynslam-lora/1" + bytes 0..6+n)[:8]
    14+n    2     CRC-16/CCITT (poly 0x1021, init 0xFFFF) of bytes 0..14+n, little-endian

On the wire the frame is COBS-encoded and followed by one 0x00 delimiter: at most
56 + 1 (COBS overhead) + 1 = 58 bytes, one E32 air packet. The receiver checks, in order: COBS,
length, CRC, version, type, direction, tag (in constant time), payload; then, with state, the
counter (:class:`ReplayGuard`). Everything a decoder raises is a :class:`FrameError`.

Which ``key`` tags a frame depends on its type: the session handshake (:class:`JoinRequest`,
:class:`JoinAccept`, :class:`SessionReset`; types 0x10, 0x90, 0x91) is tagged with the long-term
key, every other frame with the session key the handshake derived (:mod:`dynslam.devices.radio.session`;
the handshake is described in ``docs/command-link-session.md``). :func:`decode_frame` takes the
candidate keys per type.

Units on the air: velocities in mm/s and mrad/s (int16), waypoints in cm (int16, +-327 m),
angles in 1e-4 rad (int16), pose in mm (int32).
"""

from __future__ import annotations

import binascii
import enum
import hashlib
import hmac
import math
import os
import struct
import tempfile
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Union

from dynslam.errors import DynslamError
from dynslam.geometry import wrap

__all__ = [
    "MAX_FRAME_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MAX_RAW_BYTES",
    "OVERHEAD_BYTES",
    "VERSION",
    "HANDSHAKE_TYPES",
    "NONCE_BYTES",
    "Ack",
    "AckResult",
    "Deframer",
    "Counter",
    "CounterFileError",
    "FileCounter",
    "Frame",
    "FrameError",
    "Heartbeat",
    "JoinAccept",
    "JoinRequest",
    "KeySource",
    "Message",
    "Mode",
    "ReplayGuard",
    "SessionReset",
    "Status",
    "StatusRequest",
    "Stop",
    "Velocity",
    "Waypoints",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "decode_frame",
    "encode_frame",
    "frame_ref",
    "message_types",
]

VERSION = 1
#: Largest frame on the wire: COBS-encoded frame plus its 0x00 delimiter (one E32 packet).
MAX_FRAME_BYTES = 58
#: Largest frame before COBS (COBS adds one byte to frames under 255 bytes, the delimiter one).
MAX_RAW_BYTES = MAX_FRAME_BYTES - 2
HEADER_BYTES = 6
TAG_BYTES = 8
CRC_BYTES = 2
OVERHEAD_BYTES = HEADER_BYTES + TAG_BYTES + CRC_BYTES
MAX_PAYLOAD_BYTES = MAX_RAW_BYTES - OVERHEAD_BYTES  # 40
MAX_COUNTER = 0xFFFF_FFFF
#: Bytes of each side's handshake nonce (128 bits: a repeat is never expected).
NONCE_BYTES = 16
_MAC_CONTEXT = b"dynslam-lora/1"
_HEADER = struct.Struct("<BBI")


class FrameError(DynslamError):
    """A frame that cannot be decoded or must not be accepted.

    ``reason`` is one of ``"cobs"``, ``"length"``, ``"crc"``, ``"version"``, ``"type"``,
    ``"direction"``, ``"mac"``, ``"payload"``, ``"replay"``, ``"range"`` (a value that does not
    fit its field, when encoding); ``offset`` is the byte offset concerned (in the COBS-encoded
    bytes for ``"cobs"``, in the decoded frame otherwise) or ``None``. :attr:`category` folds
    the reasons into the link's counters: ``crc``, ``mac``, ``replay``, ``malformed``.

    ``ref``, for reason ``"mac"`` only: (type, counter, tag) of the frame that did not
    authenticate, so that the receiver can name it in a :class:`SessionReset`.
    """

    def __init__(self, message: str, reason: str, offset: int | None = None, *,
                 ref: tuple[int, int, bytes] | None = None) -> None:
        self.reason = reason
        self.offset = offset
        self.ref = ref
        where = f"byte {offset}: " if offset is not None else ""
        super().__init__(f"{where}{message}")

    @property
    def category(self) -> str:
        """The link counter this error goes to: ``crc``, ``mac``, ``replay`` or ``malformed``."""
        return self.reason if self.reason in ("crc", "mac", "replay") else "malformed"


# ----------------------------------------------------------------------------------------------
# COBS and CRC


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` without any 0x00 byte (delimiter not added)."""
    out = bytearray(b"\x00")
    code_pos = 0
    code = 1
    for byte in data:
        if byte == 0:
            out[code_pos] = code
            code_pos = len(out)
            out.append(0)
            code = 1
        else:
            out.append(byte)
            code += 1
            if code == 0xFF:
                out[code_pos] = code
                code_pos = len(out)
                out.append(0)
                code = 1
    out[code_pos] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode` (``data`` without the delimiter); raises :class:`FrameError`."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("COBS: 0x00 inside a frame", "cobs", i)
        end = i + code
        if end > n:
            raise FrameError(f"COBS: block code {code} runs past the end of the {n}-byte frame",
                             "cobs", i)
        block = data[i + 1:end]
        zero = block.find(0)
        if zero >= 0:
            raise FrameError("COBS: 0x00 inside a block", "cobs", i + 1 + zero)
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF (0x29B1 for b"123456789")."""
    return binascii.crc_hqx(data, 0xFFFF)


# ----------------------------------------------------------------------------------------------
# Messages


class Mode(enum.IntEnum):
    """What the robot is doing, as it reports in :class:`Status`."""

    IDLE = 0  #: no setpoint (at start, a waypoint path finished, or a new session began)
    VELOCITY = 1  #: following a velocity setpoint
    WAYPOINTS = 2  #: following a waypoint path
    STOPPED = 3  #: stopped by a Stop command
    WATCHDOG_STOP = 4  #: stopped by itself: nothing valid heard for the watchdog time


class AckResult(enum.IntEnum):
    OK = 0  #: executed
    DUPLICATE = 1  #: a retry of a frame already executed: acknowledged again, not re-executed
    REFUSED = 2  #: authentic but not executable (e.g. a waypoint chunk out of order)


def _i16(value: float, scale: float, name: str) -> int:
    if not math.isfinite(value):
        raise FrameError(f"{name} = {value} is not finite", "range")
    q = round(value * scale)
    if not -32767 <= q <= 32767:
        raise FrameError(f"{name} = {value} does not fit the field (|{name}| <= "
                         f"{32767 / scale:g})", "range")
    return q


def _i32(value: float, scale: float, name: str) -> int:
    if not math.isfinite(value):
        raise FrameError(f"{name} = {value} is not finite", "range")
    q = round(value * scale)
    if not -(2**31 - 1) <= q <= 2**31 - 1:
        raise FrameError(f"{name} = {value} does not fit the field", "range")
    return q


def _u32(value: int, name: str) -> int:
    if not 0 <= int(value) <= MAX_COUNTER:
        raise FrameError(f"{name} = {value} is not a u32", "range")
    return int(value)


_V = 1000.0  # m/s -> mm/s, rad/s -> mrad/s
_ANGLE = 10000.0  # rad -> 1e-4 rad
_WP = 100.0  # m -> cm
_POSE = 1000.0  # m -> mm
_NO_THETA = -32768


@dataclass(frozen=True)
class Velocity:
    """Velocity setpoint in the robot's body frame: ``vx`` forward, ``vy`` left (m/s), ``omega``
    counter-clockwise (rad/s). Payload: vx, vy (int16 mm/s), omega (int16 mrad/s): 6 bytes."""

    vx: float
    vy: float
    omega: float
    TYPE: ClassVar[int] = 0x01
    _S: ClassVar[struct.Struct] = struct.Struct("<hhh")

    def pack(self) -> bytes:
        return self._S.pack(_i16(self.vx, _V, "vx"), _i16(self.vy, _V, "vy"),
                            _i16(self.omega, _V, "omega"))

    @classmethod
    def unpack(cls, payload: bytes) -> Velocity:
        vx, vy, om = cls._S.unpack(payload)
        return cls(vx / _V, vy / _V, om / _V)

    def quantized(self) -> Velocity:
        """The values as the robot will receive them."""
        return self.unpack(self.pack())


Point = tuple[float, float, Union[float, None]]


@dataclass(frozen=True)
class Waypoints:
    """One chunk of a waypoint path, in the frame of the pose the robot reports (its odometry or
    map frame). Chunk 0 replaces the robot's path; chunk k > 0 must follow chunk k-1 of the same
    ``path_id``; ``last`` marks the final chunk. ``theta`` per point is optional (``None``: any
    heading). Payload: path_id u16, chunk u8, flags u8 (bit 0 last, bit 1 thetas present), then
    per point x, y (int16 cm) [, theta (int16 1e-4 rad, -32768 = none)]: at most 9 points a chunk
    without thetas, 6 with."""

    path_id: int
    chunk: int
    last: bool
    points: tuple[Point, ...] = field(default_factory=tuple)
    TYPE: ClassVar[int] = 0x02
    _H: ClassVar[struct.Struct] = struct.Struct("<HBB")
    MAX_POINTS_XY: ClassVar[int] = (MAX_PAYLOAD_BYTES - 4) // 4
    MAX_POINTS_XYTHETA: ClassVar[int] = (MAX_PAYLOAD_BYTES - 4) // 6

    @staticmethod
    def max_points(with_theta: bool) -> int:
        return Waypoints.MAX_POINTS_XYTHETA if with_theta else Waypoints.MAX_POINTS_XY

    def pack(self) -> bytes:
        if not 0 <= self.path_id <= 0xFFFF:
            raise FrameError(f"path_id = {self.path_id} is not a u16", "range")
        if not 0 <= self.chunk <= 0xFF:
            raise FrameError(f"chunk = {self.chunk} is not a u8", "range")
        has_theta = any(len(p) > 2 and p[2] is not None for p in self.points)
        limit = self.max_points(has_theta)
        if len(self.points) > limit:
            raise FrameError(f"{len(self.points)} waypoints do not fit one frame (at most "
                             f"{limit})", "range")
        out = bytearray(self._H.pack(self.path_id, self.chunk,
                                     int(bool(self.last)) | (2 if has_theta else 0)))
        for i, p in enumerate(self.points):
            out += struct.pack("<hh", _i16(p[0], _WP, f"points[{i}].x"),
                               _i16(p[1], _WP, f"points[{i}].y"))
            if has_theta:
                theta = p[2] if len(p) > 2 else None
                out += struct.pack("<h", _NO_THETA if theta is None
                                   else _i16(float(wrap(theta)), _ANGLE, f"points[{i}].theta"))
        return bytes(out)

    @classmethod
    def unpack(cls, payload: bytes) -> Waypoints:
        if len(payload) < 4:
            raise FrameError("waypoints payload shorter than its 4-byte header", "length",
                             HEADER_BYTES + len(payload))
        path_id, chunk, flags = cls._H.unpack_from(payload)
        if flags & ~3:
            raise FrameError(f"waypoints flags 0x{flags:02x}: reserved bits set", "payload",
                             HEADER_BYTES + 3)
        has_theta = bool(flags & 2)
        size = 6 if has_theta else 4
        body = payload[4:]
        if len(body) % size:
            raise FrameError(f"waypoints: {len(body)} bytes of points is not a multiple of "
                             f"{size}", "length", HEADER_BYTES + 4)
        points: list[Point] = []
        for off in range(0, len(body), size):
            x, y = struct.unpack_from("<hh", body, off)
            theta: float | None = None
            if has_theta:
                (t,) = struct.unpack_from("<h", body, off + 4)
                if t != _NO_THETA:
                    if abs(t) > 31416:
                        raise FrameError(f"waypoint theta {t} out of range", "payload",
                                         HEADER_BYTES + 4 + off + 4)
                    theta = t / _ANGLE
            points.append((x / _WP, y / _WP, theta))
        return cls(path_id, chunk, bool(flags & 1), tuple(points))


@dataclass(frozen=True)
class Stop:
    """Stop now: zero velocity, drop any waypoint path. No payload."""

    TYPE: ClassVar[int] = 0x03

    def pack(self) -> bytes:
        return b""

    @classmethod
    def unpack(cls, payload: bytes) -> Stop:
        return cls()


@dataclass(frozen=True)
class StatusRequest:
    """Ask for a :class:`Status` (which answers it, as its acknowledgement). No payload."""

    TYPE: ClassVar[int] = 0x04

    def pack(self) -> bytes:
        return b""

    @classmethod
    def unpack(cls, payload: bytes) -> StatusRequest:
        return cls()


@dataclass(frozen=True)
class Heartbeat:
    """Keeps the robot's watchdog fed; not acknowledged (the robot answers with a
    :class:`Status` only while it is stopped by its watchdog). No payload."""

    TYPE: ClassVar[int] = 0x05

    def pack(self) -> bytes:
        return b""

    @classmethod
    def unpack(cls, payload: bytes) -> Heartbeat:
        return cls()


@dataclass(frozen=True)
class Ack:
    """Acknowledges the host frame with counter ``acked``. Payload: acked u32, result u8."""

    acked: int
    result: AckResult = AckResult.OK
    TYPE: ClassVar[int] = 0x81
    _S: ClassVar[struct.Struct] = struct.Struct("<IB")

    def pack(self) -> bytes:
        return self._S.pack(_u32(self.acked, "acked"), int(self.result))

    @classmethod
    def unpack(cls, payload: bytes) -> Ack:
        acked, result = cls._S.unpack(payload)
        try:
            res = AckResult(result)
        except ValueError:
            raise FrameError(f"ack result {result} unknown", "payload", HEADER_BYTES + 4) from None
        return cls(acked, res)


@dataclass(frozen=True)
class Status:
    """The robot's state. ``in_reply_to``: counter of the :class:`StatusRequest` (or
    :class:`Heartbeat`) answered, 0 if unsolicited. Pose (x, y m, theta rad) in the robot's
    odometry/map frame; velocity (vx, vy m/s, omega rad/s) in its body frame; battery in
    percent (``None``: unknown); the counter and type of the last command executed;
    ``waypoints_left``: points of the path not reached yet.

    Payload (29 bytes): in_reply_to u32, x, y int32 mm, theta int16, vx, vy, omega int16,
    mode u8, battery u8 (255 = unknown), last_counter u32, last_type u8, flags u8 (bit 0
    watchdog stopped), waypoints_left u8."""

    in_reply_to: int
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float
    mode: Mode
    battery_pct: int | None
    last_counter: int
    last_type: int
    watchdog_stopped: bool
    waypoints_left: int
    TYPE: ClassVar[int] = 0x82
    _S: ClassVar[struct.Struct] = struct.Struct("<IiihhhhBBIBBB")

    def pack(self) -> bytes:
        battery = 255 if self.battery_pct is None else int(self.battery_pct)
        if not 0 <= battery <= 100 and battery != 255:
            raise FrameError(f"battery_pct = {self.battery_pct} is not 0..100", "range")
        if not 0 <= self.last_type <= 255:
            raise FrameError(f"last_type = {self.last_type} is not a u8", "range")
        return self._S.pack(
            _u32(self.in_reply_to, "in_reply_to"), _i32(self.x, _POSE, "x"),
            _i32(self.y, _POSE, "y"), _i16(float(wrap(self.theta)), _ANGLE, "theta"),
            _i16(self.vx, _V, "vx"), _i16(self.vy, _V, "vy"), _i16(self.omega, _V, "omega"),
            int(self.mode), battery, _u32(self.last_counter, "last_counter"), self.last_type,
            int(bool(self.watchdog_stopped)), min(int(self.waypoints_left), 255))

    @classmethod
    def unpack(cls, payload: bytes) -> Status:
        (reply, x, y, theta, vx, vy, om, mode, battery, last_counter, last_type, flags,
         left) = cls._S.unpack(payload)
        base = HEADER_BYTES
        try:
            mode_v = Mode(mode)
        except ValueError:
            raise FrameError(f"status mode {mode} unknown", "payload", base + 20) from None
        if battery > 100 and battery != 255:
            raise FrameError(f"status battery {battery} is not 0..100 or 255", "payload",
                             base + 21)
        if flags & ~1:
            raise FrameError(f"status flags 0x{flags:02x}: reserved bits set", "payload",
                             base + 27)
        if abs(theta) > 31416:
            raise FrameError(f"status theta {theta} out of range", "payload", base + 12)
        return cls(reply, x / _POSE, y / _POSE, theta / _ANGLE, vx / _V, vy / _V, om / _V,
                   mode_v, None if battery == 255 else battery, last_counter, last_type,
                   bool(flags & 1), left)


def _nonce(value: bytes, name: str) -> bytes:
    value = bytes(value)
    if len(value) != NONCE_BYTES:
        raise FrameError(f"{name} of {len(value)} bytes; a nonce has {NONCE_BYTES}", "range")
    return value


@dataclass(frozen=True)
class JoinRequest:
    """Session handshake, host -> robot: "open a session with my fresh nonce". Tagged with the
    long-term key; its counter is the host's join round (the robot cannot check it after a
    restart: freshness comes from the nonces). Payload: host_nonce (16 bytes)."""

    host_nonce: bytes
    TYPE: ClassVar[int] = 0x10

    def pack(self) -> bytes:
        """The payload (raises :class:`FrameError` for a field of the wrong size)."""
        return _nonce(self.host_nonce, "host_nonce")

    @classmethod
    def unpack(cls, payload: bytes) -> JoinRequest:
        """From the payload (its size checked by :func:`decode_frame`)."""
        return cls(bytes(payload))


@dataclass(frozen=True)
class JoinAccept:
    """Session handshake, robot -> host: the host's nonce echoed (binding the answer to that
    request) and the robot's fresh nonce. Tagged with the long-term key. Payload: host_nonce,
    robot_nonce (16 bytes each)."""

    host_nonce: bytes
    robot_nonce: bytes
    TYPE: ClassVar[int] = 0x90

    def pack(self) -> bytes:
        """The payload (raises :class:`FrameError` for a field of the wrong size)."""
        return _nonce(self.host_nonce, "host_nonce") + _nonce(self.robot_nonce, "robot_nonce")

    @classmethod
    def unpack(cls, payload: bytes) -> JoinAccept:
        """From the payload (its size checked by :func:`decode_frame`)."""
        return cls(bytes(payload[:NONCE_BYTES]), bytes(payload[NONCE_BYTES:]))


@dataclass(frozen=True)
class SessionReset:
    """Robot -> host: "I could not authenticate your frame ``counter`` (tag ``tag``) under any
    session I hold: join again" (after a robot restart; LoRaWAN's ForceRejoinReq plays this
    part). Naming the frame lets the host ignore resets for frames it did not send in its
    current session (replayed resets, resets provoked by an attacker's frames). Tagged with the
    long-term key. Payload: counter u32, tag (8 bytes)."""

    counter: int
    tag: bytes
    TYPE: ClassVar[int] = 0x91
    _S: ClassVar[struct.Struct] = struct.Struct(f"<I{TAG_BYTES}s")

    def pack(self) -> bytes:
        """The payload (raises :class:`FrameError` for a field of the wrong size)."""
        if len(self.tag) != TAG_BYTES:
            raise FrameError(f"tag of {len(self.tag)} bytes; a tag has {TAG_BYTES}", "range")
        return self._S.pack(_u32(self.counter, "counter"), bytes(self.tag))

    @classmethod
    def unpack(cls, payload: bytes) -> SessionReset:
        """From the payload (its size checked by :func:`decode_frame`)."""
        counter, tag = cls._S.unpack(payload)
        return cls(counter, tag)


Message = Union[Velocity, Waypoints, Stop, StatusRequest, Heartbeat, Ack, Status, JoinRequest,
                JoinAccept, SessionReset]
_TYPES: dict[int, type[Message]] = {cls.TYPE: cls for cls in
                                    (Velocity, Waypoints, Stop, StatusRequest, Heartbeat, Ack,
                                     Status, JoinRequest, JoinAccept, SessionReset)}
#: Payload size per type: (min, max).
_SIZES: dict[int, tuple[int, int]] = {
    Velocity.TYPE: (6, 6), Waypoints.TYPE: (4, MAX_PAYLOAD_BYTES), Stop.TYPE: (0, 0),
    StatusRequest.TYPE: (0, 0), Heartbeat.TYPE: (0, 0), Ack.TYPE: (5, 5), Status.TYPE: (29, 29),
    JoinRequest.TYPE: (NONCE_BYTES, NONCE_BYTES),
    JoinAccept.TYPE: (2 * NONCE_BYTES, 2 * NONCE_BYTES),
    SessionReset.TYPE: (4 + TAG_BYTES, 4 + TAG_BYTES),
}
#: The types tagged with the long-term key (the session handshake); all others carry the
#: session key.
HANDSHAKE_TYPES = frozenset({JoinRequest.TYPE, JoinAccept.TYPE, SessionReset.TYPE})
#: A decoding key: one key for every type, or a function giving the candidate keys for a type
#: (tried in order; :attr:`Frame.key_index` says which one matched).
KeySource = Union[bytes, Callable[[int], Sequence[bytes]]]


def message_types() -> dict[int, type[Message]]:
    """Type byte -> message class."""
    return dict(_TYPES)


def from_robot(msg_type: int) -> bool:
    """Whether a type byte is one the robot sends (high bit set)."""
    return bool(msg_type & 0x80)


@dataclass(frozen=True)
class Frame:
    """A decoded, authenticated frame (its counter not yet checked against replays).
    ``key_index``: which of the candidate keys authenticated it (0 for a single key)."""

    counter: int
    message: Message
    key_index: int = 0

    @property
    def fingerprint(self) -> tuple[int, bytes]:
        """Type and payload: what a retry repeats exactly."""
        return (self.message.TYPE, self.message.pack())


def _tag(key: bytes, body: bytes) -> bytes:
    return hmac.new(key, _MAC_CONTEXT + body, hashlib.sha256).digest()[:TAG_BYTES]


def encode_frame(message: Message, counter: int, key: bytes) -> bytes:
    """The bytes to write: COBS-encoded frame plus the 0x00 delimiter (at most 58 bytes)."""
    if not 1 <= counter <= MAX_COUNTER:
        raise FrameError(f"counter = {counter} is not in 1..{MAX_COUNTER}", "range")
    payload = message.pack()
    body = _HEADER.pack(VERSION, message.TYPE, counter) + payload
    body += _tag(key, body)
    body += struct.pack("<H", crc16(body))
    out = cobs_encode(body) + b"\x00"
    assert len(out) <= MAX_FRAME_BYTES, len(out)
    return out


def frame_ref(data: bytes) -> tuple[int, bytes]:
    """(counter, tag) of a frame this end encoded (:func:`encode_frame`'s output): what a
    :class:`SessionReset` names it by."""
    raw = cobs_decode(bytes(data).rstrip(b"\x00"))
    (counter,) = struct.unpack_from("<I", raw, 2)
    return counter, raw[-CRC_BYTES - TAG_BYTES:-CRC_BYTES]


def decode_frame(data: bytes, key: KeySource, *,
                 expect_from_robot: bool | None = None) -> Frame:
    """Decode one frame (COBS bytes, with or without the trailing 0x00) and check its CRC and
    tag. ``key``: the key, or a function of the type byte giving the candidate keys (none: the
    frame cannot be authenticated, reason ``"mac"``). ``expect_from_robot``: reject frames of
    the other direction (reason ``"direction"``: a reflected frame). Raises
    :class:`FrameError` and nothing else."""
    data = bytes(data)
    if data.endswith(b"\x00"):
        data = data[:-1]
    if not data:
        raise FrameError("empty frame", "length", 0)
    if len(data) > MAX_FRAME_BYTES - 1:
        raise FrameError(f"frame of {len(data)} bytes is longer than {MAX_FRAME_BYTES - 1}",
                         "length", MAX_FRAME_BYTES - 1)
    raw = cobs_decode(data)
    n = len(raw)
    if n < OVERHEAD_BYTES:
        raise FrameError(f"frame of {n} bytes is shorter than the {OVERHEAD_BYTES}-byte minimum",
                         "length", n)
    if n > MAX_RAW_BYTES:
        raise FrameError(f"frame of {n} bytes is longer than {MAX_RAW_BYTES}", "length",
                         MAX_RAW_BYTES)
    (crc_got,) = struct.unpack_from("<H", raw, n - CRC_BYTES)
    crc_want = crc16(raw[:n - CRC_BYTES])
    if crc_got != crc_want:
        raise FrameError(f"CRC 0x{crc_got:04x} != 0x{crc_want:04x} computed", "crc",
                         n - CRC_BYTES)
    version, msg_type, counter = _HEADER.unpack_from(raw)
    if version != VERSION:
        raise FrameError(f"version {version}, expected {VERSION}", "version", 0)
    cls = _TYPES.get(msg_type)
    if cls is None:
        raise FrameError(f"message type 0x{msg_type:02x} unknown", "type", 1)
    if expect_from_robot is not None and from_robot(msg_type) != expect_from_robot:
        raise FrameError(f"message type 0x{msg_type:02x} travels the other way", "direction", 1)
    body_end = n - CRC_BYTES - TAG_BYTES
    tag = raw[body_end:n - CRC_BYTES]
    keys = (key,) if isinstance(key, (bytes, bytearray)) else tuple(key(msg_type))
    # Which key matched is no secret (it says which session a frame belongs to): stopping at
    # the first match leaks nothing the type byte and the traffic do not.
    index = next((i for i, k in enumerate(keys)
                  if hmac.compare_digest(tag, _tag(k, raw[:body_end]))), None)
    if index is None:
        raise FrameError("authentication tag does not match (wrong key, another session or a "
                         "forged frame)", "mac", body_end, ref=(msg_type, counter, bytes(tag)))
    if counter == 0:
        raise FrameError("counter 0 is never sent", "payload", 2)
    payload = raw[HEADER_BYTES:body_end]
    lo, hi = _SIZES[msg_type]
    if not lo <= len(payload) <= hi:
        want = f"{lo}" if lo == hi else f"{lo}..{hi}"
        raise FrameError(f"{cls.__name__} payload of {len(payload)} bytes, expected {want}",
                         "length", HEADER_BYTES)
    try:
        message = cls.unpack(payload)
    except FrameError:
        raise
    except (struct.error, ValueError) as exc:  # pragma: no cover - sizes are checked above
        raise FrameError(f"{cls.__name__} payload: {exc}", "payload", HEADER_BYTES) from None
    return Frame(counter, message, index)


class Deframer:
    """Splits a byte stream at 0x00 delimiters into frames (the bytes between delimiters).

    :meth:`feed` returns the complete frames found, in order; a run of more than
    ``MAX_FRAME_BYTES - 1`` bytes without a delimiter is discarded up to the next delimiter and
    reported as a :class:`FrameError` (reason ``"length"``) in its place. Empty frames (two
    delimiters in a row) are skipped.
    """

    def __init__(self, max_frame: int = MAX_FRAME_BYTES - 1) -> None:
        self.max_frame = max_frame
        self._buf = bytearray()
        self._overlong = False

    def feed(self, data: bytes) -> list[bytes | FrameError]:
        """The frames completed by ``data`` (without their delimiter), in order."""
        out: list[bytes | FrameError] = []
        start = 0
        while True:
            end = data.find(b"\x00", start)
            chunk = data[start:] if end < 0 else data[start:end]
            if not self._overlong:
                self._buf += chunk
                if len(self._buf) > self.max_frame:
                    self._overlong = True
                    self._buf.clear()
            if end < 0:
                break
            if self._overlong:
                out.append(FrameError(f"more than {self.max_frame} bytes without a delimiter",
                                      "length", self.max_frame))
                self._overlong = False
            elif self._buf:
                out.append(bytes(self._buf))
            self._buf.clear()
            start = end + 1
        return out


class ReplayGuard:
    """The receiver's side of the frame counter: accepts strictly increasing counters.

    :meth:`check` returns ``"fresh"`` (counter above the last accepted: now the last),
    ``"duplicate"`` (the last accepted counter again with the same content: a retry, to be
    acknowledged again but not executed, at most ``max_duplicates`` times) or raises
    :class:`FrameError` with reason ``"replay"``.
    """

    def __init__(self, last: int = 0, max_duplicates: int = 4) -> None:
        self.last = last
        self.max_duplicates = max_duplicates
        self._fingerprint: tuple[int, bytes] | None = None
        self._duplicates = 0

    def check(self, frame: Frame) -> str:
        """``"fresh"`` or ``"duplicate"`` (see the class); raises :class:`FrameError`."""
        if frame.counter > self.last:
            self.last = frame.counter
            self._fingerprint = frame.fingerprint
            self._duplicates = 0
            return "fresh"
        if (frame.counter == self.last and frame.fingerprint == self._fingerprint
                and self._duplicates < self.max_duplicates):
            self._duplicates += 1
            return "duplicate"
        raise FrameError(f"counter {frame.counter} not above the last accepted {self.last}",
                         "replay", 2)


class Counter:
    """A sender's frame counter, in memory: 1, 2, 3, ... (``start`` is the last value used).

    The link keeps one per session and direction (:mod:`dynslam.devices.radio.session`): a new session
    has a new key, so counting from 0 again cannot be mistaken for a replay. A sender that must
    keep one counter across restarts under one key uses :class:`FileCounter`."""

    def __init__(self, start: int = 0) -> None:
        if not 0 <= start <= MAX_COUNTER:
            raise FrameError(f"counter start {start} is not a u32", "range")
        self.last = start
        self._lock = threading.Lock()

    def next(self) -> int:
        """The next value (the first is ``start + 1``); raises :class:`FrameError` when the
        u32 is used up."""
        with self._lock:
            if self.last >= MAX_COUNTER:
                raise FrameError("frame counter exhausted (2**32 - 1 frames): use a new key",
                                 "range")
            self.last += 1
            self._advanced(self.last)
            return self.last

    def _advanced(self, value: int) -> None:
        """Hook for :class:`FileCounter`: called with each value before it is handed out."""


class CounterFileError(DynslamError):
    """A counter-state file that cannot be read or written. The message is one line starting
    with the file's path and saying what is wrong (the command line exits with status 2)."""


class FileCounter(Counter):
    """A counter persisted across restarts (and crashes) in a small text file.

    Before using a value it makes sure the file holds a value at least as high, reserving
    ``reserve`` values at a time (one write every ``reserve`` frames). Each write goes to a
    temporary file in the same folder, is fsynced and renamed over the old one (then the folder
    is fsynced), so the file always holds a complete value. After a restart counting resumes
    above the reserved value, so it never repeats; at most ``reserve`` values are skipped.

    The file must hold one decimal integer in 0..2**32 - 1 (a missing file means 0); anything
    else (empty, not a number, out of range, unreadable) raises :class:`CounterFileError`
    rather than guessing, since a counter that went back would let old frames be replayed."""

    def __init__(self, path: str | os.PathLike[str], reserve: int = 64) -> None:
        self.path = Path(path)
        self.reserve = max(1, int(reserve))
        start = self._load()
        super().__init__(start)
        self._reserved = start

    def _load(self) -> int:
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return 0
        except OSError as exc:
            raise CounterFileError(f"{self.path}: cannot read the counter file: "
                                   f"{exc.strerror or exc}") from None
        text = data.strip()
        if not text:
            raise CounterFileError(f"{self.path}: the counter file is empty; expected one "
                                   f"integer 0..{MAX_COUNTER}")
        if not text.isdigit():  # bytes.isdigit: ASCII digits only, no sign, no spaces inside
            shown = repr(text[:20])[1:]  # the bytes' repr without its b: '\xff7', 'abc'
            raise CounterFileError(f"{self.path}: the counter file holds {shown}, not an "
                                   f"integer 0..{MAX_COUNTER}")
        value = int(text)
        if value > MAX_COUNTER:
            raise CounterFileError(f"{self.path}: counter {value} is beyond the u32 range "
                                   f"(at most {MAX_COUNTER})")
        return value

    def _advanced(self, value: int) -> None:
        if value > self._reserved:
            reserved = min(value + self.reserve - 1, MAX_COUNTER)
            self._store(reserved)
            self._reserved = reserved  # only once it is on disk

    def _store(self, value: int) -> None:
        folder = self.path.parent
        tmp: str | None = None
        try:
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{self.path.name}.", suffix=".tmp")
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(f"{value}\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
            tmp = None
            if os.name == "posix":  # make the rename itself durable
                dir_fd = os.open(folder, os.O_RDONLY)
                try:
                    os.fsync(dir_fd)
                finally:
                    os.close(dir_fd)
        except OSError as exc:
            raise CounterFileError(f"{self.path}: cannot write the counter file: "
                                   f"{exc.strerror or exc}") from None
        finally:
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
