"""The SICK LD-OEM binary ("USP") telegram protocol: frames, requests, scan profiles.

This module is pure: bytes in, values out, no sockets (see :mod:`dynslam.devices.lidar.client` for the
TCP client and :mod:`dynslam.devices.lidar.emulator` for a device emulator).

Frame (all multi-byte fields big-endian)::

    02 55 53 50   header: STX "USP"
    uint32        payload length, at most 5816
    payload       [0] service code, [1] subcode, [2..] data
    uint8         XOR of all payload bytes

:class:`FrameDecoder` cuts frames out of a byte stream incrementally; it hunts for the header,
drops frames whose checksum does not match (then hunts again from the byte after the bad
frame's header, so that good frames a corrupt length field would have swallowed are kept) and
never raises. :func:`decode_frame` and :func:`parse_profile` are strict and raise
:class:`LidarProtocolError` (a :class:`~dynslam.errors.DynslamError`) whose message names the
byte offset of the fault.

Scan profiles (service 0x83, subcode 0x01) are parsed for any profile format mask: the fields
appear in the order of their bits, only those whose bit is set. Decisions where the spec is
silent (all documented in the tests too):

* **No return.** A distance of 0 means no return; :attr:`Sector.ranges` and
  :attr:`Profile.ranges` give NaN there (never 0), so that it can never be taken for a real
  return and so that the pipeline counts it as an invalid beam. :meth:`Profile.to_scan` can
  substitute another value (``no_return=math.inf`` makes the detector treat the beam as free
  space up to ``range_max``).
* **SENSTAT.** The reference driver reads the status from the *fourth* byte of the SENSTAT
  field (two words, the status in the low byte of the second), which is what the spec's
  "30 + 2N bytes for one sector of N points" implies. The parser takes a 4-byte SENSTAT that
  way and also tolerates a 2-byte one (status in its low byte); the encoder writes 4 bytes.
* **Angles.** Angles are those of the device (degrees from its zero, counted as the device
  counts them), converted to radians, with no re-orientation; :meth:`Profile.to_scan` takes an
  ``angle_offset``. Format 0x39FF has no per-point DIRECTION: point j is at
  STARTDIR/16 + j * DIRSTEP/16 degrees. With neither STARTDIR nor DIRECTION the start is 0.
* **Timestamps** are kept raw (u16 ms) on the sectors; :class:`TimestampUnwrapper` unwraps
  them (the client sets :attr:`Profile.stamp` in seconds).
* A profile with more than 8 sectors or more than 2,881 points in a sector, with the undefined
  format bits 0x4000/0x8000, or with bytes left over after its fields is rejected.
"""

from __future__ import annotations

import functools
import logging
import math
import operator
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from dynslam.errors import DynslamError

__all__ = [
    "CANCEL_PROFILE",
    "FORMAT_RANGE",
    "FORMAT_RANGE_ECHO",
    "GET_CONFIGURATION",
    "GET_FUNCTION",
    "GET_IDENTIFICATION",
    "GET_PROFILE",
    "GET_STATUS",
    "HEADER",
    "MAX_PAYLOAD",
    "MAX_POINTS_PER_SECTOR",
    "MAX_SECTORS",
    "SET_CONFIGURATION",
    "SET_SIGNAL",
    "TRANS_IDLE",
    "TRANS_MEASURE",
    "TRANS_ROTATE",
    "Frame",
    "FrameDecoder",
    "LidarConnectionError",
    "LidarDeviceError",
    "LidarError",
    "LidarProtocolError",
    "LidarTimeoutError",
    "MotorMode",
    "Profile",
    "Sector",
    "SensorMode",
    "TimestampUnwrapper",
    "checksum",
    "decode_frame",
    "decode_status",
    "encode_frame",
    "encode_profile",
    "parse_profile",
    "request",
    "words",
]

log = logging.getLogger("dynslam.devices.lidar")

#: STX "USP": the start of every frame.
HEADER = b"\x02USP"
#: Largest payload length a frame may declare.
MAX_PAYLOAD = 5816
#: Frame bytes around the payload: header (4), length (4), checksum (1).
FRAME_OVERHEAD = 9
MAX_SECTORS = 8
MAX_POINTS_PER_SECTOR = 2881
#: Motor ticks a turn (1/16 degree each).
TICKS_PER_TURN = 5760

# Services (code, subcode).
STATUS_SERVICE = 0x01
CONFIG_SERVICE = 0x02
MEASURE_SERVICE = 0x03
WORK_SERVICE = 0x04
GET_IDENTIFICATION = (0x01, 0x01)
GET_STATUS = (0x01, 0x02)
GET_SIGNAL = (0x01, 0x04)
SET_SIGNAL = (0x01, 0x05)
SET_CONFIGURATION = (0x02, 0x01)
GET_CONFIGURATION = (0x02, 0x02)
SET_TIME_ABSOLUTE = (0x02, 0x03)
SET_TIME_RELATIVE = (0x02, 0x04)
GET_SYNC_CLOCK = (0x02, 0x05)
SET_FILTER = (0x02, 0x09)
SET_FUNCTION = (0x02, 0x0A)
GET_FUNCTION = (0x02, 0x0B)
GET_PROFILE = (0x03, 0x01)
CANCEL_PROFILE = (0x03, 0x02)
RESET = (0x04, 0x01)
TRANS_IDLE = (0x04, 0x02)
TRANS_ROTATE = (0x04, 0x03)
TRANS_MEASURE = (0x04, 0x04)
#: Bit set in the service code of a reply.
REPLY_BIT = 0x80

#: Configuration keys of GET_CONFIGURATION / SET_CONFIGURATION.
CONFIG_KEY_ETHERNET = 0x05
CONFIG_KEY_GLOBAL = 0x10

#: GET_IDENTIFICATION items, in the reference driver's order.
IDENTIFICATION_ITEMS = {
    0x00: "sensor_part_number",
    0x01: "sensor_name",
    0x02: "sensor_version",
    0x03: "sensor_serial_number",
    0x04: "sensor_edm_serial_number",
    0x05: "firmware_part_number",
    0x06: "firmware_name",
    0x07: "firmware_version",
    0x08: "application_software_part_number",
    0x09: "application_software_name",
    0x0A: "application_software_version",
}

#: GET_FUNCTION sector functions.
SECTOR_NOT_INITIALISED = 0
SECTOR_NO_MEASUREMENT = 1
SECTOR_RESERVED = 2
SECTOR_NORMAL_MEASUREMENT = 3
SECTOR_REFERENCE = 4

#: TRANS_MEASURE return codes (reply bytes 6..7).
TRANS_MEASURE_CODES = {
    0: "OK",
    1: "max pulse frequency exceeded",
    2: "mean pulse frequency exceeded",
    3: "sector border not valid",
    4: "sector border not a multiple of the angle step",
}

# Profile format bits.
PROFILESENT = 0x0001
PROFILECOUNT = 0x0002
LAYERNUM = 0x0004
SECTORNUM = 0x0008
DIRSTEP = 0x0010
POINTNUM = 0x0020
TSTART = 0x0040
STARTDIR = 0x0080
DISTANCE = 0x0100
DIRECTION = 0x0200
ECHO = 0x0400
TEND = 0x0800
ENDDIR = 0x1000
SENSTAT = 0x2000
#: Bits the spec does not define.
UNDEFINED_FORMAT_BITS = 0xC000
#: Distances, no directions, no echoes (the usual stream).
FORMAT_RANGE = 0x39FF
#: Distances and echoes.
FORMAT_RANGE_ECHO = 0x3DFF


class LidarError(DynslamError):
    """Anything the LD-OEM link can fail with."""


class LidarProtocolError(LidarError):
    """Bytes that are not a valid telegram; the message gives the byte offset of the fault."""


class LidarDeviceError(LidarError):
    """The device refused a request (error reply, wrong mode, motor fault)."""


class LidarConnectionError(LidarError):
    """The TCP connection could not be made, was lost, or reconnecting gave up."""


class LidarTimeoutError(LidarConnectionError):
    """No reply (or no data) within the configured timeout."""


class SensorMode(IntEnum):
    """Low nibble of the status byte."""

    IDLE = 1
    ROTATE = 2
    MEASURE = 3
    ERROR = 4


class MotorMode(IntEnum):
    """High nibble of the status byte (constant names as in the reference driver; its comments
    describe the two speed values the other way round, so compare numerically)."""

    OK = 0x0
    SPIN_TOO_LOW = 0x4
    SPIN_TOO_HIGH = 0x9
    ERROR = 0xB


def _mode(enum: type[IntEnum], value: int) -> int:
    """The enum member for ``value``, or the plain int when the value is not defined."""
    try:
        return enum(value)
    except ValueError:
        return value


def decode_status(status_byte: int) -> tuple[int, int]:
    """``(sensor_mode, motor_mode)`` of a status byte: low nibble, high nibble.

    Known values come back as :class:`SensorMode` / :class:`MotorMode`, unknown ones as ints.
    """
    return _mode(SensorMode, status_byte & 0x0F), _mode(MotorMode, (status_byte >> 4) & 0x0F)


def _xor_small(data: bytes) -> int:
    return functools.reduce(operator.xor, data, 0)


def checksum(payload: bytes | bytearray | memoryview) -> int:
    """XOR of all payload bytes."""
    if len(payload) < 64:
        return _xor_small(bytes(payload))
    arr = np.frombuffer(payload, dtype=np.uint8)
    # XOR 8 bytes at a time, then fold the 8 lanes.
    n8 = arr.size & ~7
    acc = 0
    if n8:
        acc = int(np.bitwise_xor.reduce(arr[:n8].view(np.uint64)))
        acc ^= acc >> 32
        acc ^= acc >> 16
        acc ^= acc >> 8
        acc &= 0xFF
    for b in arr[n8:].tobytes():
        acc ^= b
    return acc


def words(*values: int) -> bytes:
    """Big-endian u16 words."""
    out = bytearray()
    for v in values:
        if not 0 <= v <= 0xFFFF:
            raise LidarError(f"word value {v} is out of 0..65535")
        out += v.to_bytes(2, "big")
    return bytes(out)


def encode_frame(payload: bytes | bytearray) -> bytes:
    """A whole frame around ``payload`` (service, subcode, data)."""
    n = len(payload)
    if n < 2:
        raise LidarError(f"a payload needs service and subcode, got {n} bytes")
    if n > MAX_PAYLOAD:
        raise LidarError(f"payload of {n} bytes exceeds the maximum of {MAX_PAYLOAD}")
    return b"".join((HEADER, n.to_bytes(4, "big"), bytes(payload), bytes((checksum(payload),))))


def request(service: tuple[int, int], *params: int, data: bytes = b"") -> bytes:
    """The frame of a request: ``service`` (code, subcode), word parameters, then ``data``."""
    return encode_frame(bytes(service) + words(*params) + data)


@dataclass(frozen=True, slots=True)
class Frame:
    """One telegram: its payload (service, subcode, data) and where it began in the stream."""

    payload: bytes
    #: Offset of the frame's first header byte in the decoder's input (0 for decode_frame).
    offset: int = 0

    @property
    def service(self) -> int:
        return self.payload[0]

    @property
    def subcode(self) -> int:
        return self.payload[1]

    @property
    def is_reply(self) -> bool:
        return bool(self.payload[0] & REPLY_BIT)

    @property
    def is_error_reply(self) -> bool:
        """The emulator's (and tolerated) error reply: ``(code|0x80) sub FF FF err``."""
        p = self.payload
        return len(p) == 6 and bool(p[0] & REPLY_BIT) and p[2] == 0xFF and p[3] == 0xFF

    @property
    def is_profile(self) -> bool:
        """A scan profile (service 0x83, subcode 0x01) with more than a format word."""
        p = self.payload
        return p[0] == 0x83 and p[1] == 0x01 and len(p) > 4 and not self.is_error_reply

    def word(self, index: int) -> int:
        """The u16 at payload bytes [index..index+1] (raises LidarProtocolError if short)."""
        if index + 2 > len(self.payload):
            raise LidarProtocolError(
                f"reply {self.service:02X} {self.subcode:02X}: payload of {len(self.payload)} "
                f"bytes has no word at offset {index}"
            )
        return int.from_bytes(self.payload[index : index + 2], "big")

    def status(self) -> tuple[int, int]:
        """``(sensor_mode, motor_mode)`` from payload byte 5 (replies to status, TRANS_*,
        CANCEL_PROFILE)."""
        if len(self.payload) < 6:
            raise LidarProtocolError(
                f"reply {self.service:02X} {self.subcode:02X}: payload of {len(self.payload)} "
                "bytes has no status byte at offset 5"
            )
        return decode_status(self.payload[5])


def decode_frame(data: bytes | bytearray | memoryview) -> Frame:
    """Exactly one whole frame; raises :class:`LidarProtocolError` naming the faulty offset."""
    data = bytes(data)
    if len(data) < FRAME_OVERHEAD:
        raise LidarProtocolError(f"frame of {len(data)} bytes is shorter than {FRAME_OVERHEAD}")
    if data[:4] != HEADER:
        raise LidarProtocolError(f"offset 0: header {data[:4].hex(' ')} is not 02 55 53 50")
    n = int.from_bytes(data[4:8], "big")
    if n < 2 or n > MAX_PAYLOAD:
        raise LidarProtocolError(f"offset 4: payload length {n} is out of 2..{MAX_PAYLOAD}")
    if len(data) != FRAME_OVERHEAD + n:
        raise LidarProtocolError(
            f"offset 4: payload length {n} needs a frame of {FRAME_OVERHEAD + n} bytes, "
            f"got {len(data)}"
        )
    payload = data[8 : 8 + n]
    want = checksum(payload)
    if data[8 + n] != want:
        raise LidarProtocolError(
            f"offset {8 + n}: checksum {data[8 + n]:02X} does not match the payload's {want:02X}"
        )
    return Frame(payload, 0)


class FrameDecoder:
    """Cuts frames out of a byte stream fed in pieces; never raises on its input.

    Counters: :attr:`frames_ok`, :attr:`frames_dropped` (checksum mismatch),
    :attr:`garbage_bytes` (bytes skipped while hunting for a header: noise, false headers with
    an impossible length, and the bytes of dropped frames, which are searched again),
    :attr:`frames_truncated` (partial frames given up by :meth:`discard_partial`).
    """

    __slots__ = (
        "_buf",
        "_base",
        "frames_ok",
        "frames_dropped",
        "garbage_bytes",
        "frames_truncated",
        "max_payload",
    )

    def __init__(self, max_payload: int = MAX_PAYLOAD) -> None:
        self._buf = bytearray()
        #: Stream offset of _buf[0].
        self._base = 0
        self.max_payload = max_payload
        self.frames_ok = 0
        self.frames_dropped = 0
        self.garbage_bytes = 0
        self.frames_truncated = 0

    @property
    def buffered(self) -> int:
        """Bytes held: the start of a frame (or of a header) still incomplete."""
        return len(self._buf)

    @property
    def in_frame(self) -> bool:
        """Whether a frame (or a header prefix) has begun and waits for more bytes."""
        return bool(self._buf)

    @property
    def offset(self) -> int:
        """Stream offset of the next byte to be fed."""
        return self._base + len(self._buf)

    def discard_partial(self) -> int:
        """Gives up the incomplete frame held (after a byte timeout or a lost connection).

        Returns the bytes dropped; counts a truncated frame if a whole header was held.
        """
        n = len(self._buf)
        if n >= 4:
            self.frames_truncated += 1
            log.warning(
                "incomplete frame of %d bytes at stream offset %d given up", n, self._base
            )
        elif n:
            self.garbage_bytes += n
        self._base += n
        self._buf.clear()
        return n

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Adds bytes; returns the complete, valid frames they finish, in order."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        pos = 0
        end = len(buf)
        find = buf.find
        while True:
            i = find(HEADER, pos)
            if i < 0:
                # Keep a tail that could be the start of a header.
                keep = 0
                for k in (3, 2, 1):
                    if end - pos >= k and buf[end - k : end] == HEADER[:k]:
                        keep = k
                        break
                skipped = end - keep - pos
                if skipped:
                    self.garbage_bytes += skipped
                    log.debug("skipped %d garbage bytes at stream offset %d", skipped, self._base + pos)
                pos = end - keep
                break
            if i > pos:
                self.garbage_bytes += i - pos
                log.debug("skipped %d garbage bytes at stream offset %d", i - pos, self._base + pos)
                pos = i
            if end - pos < 8:
                break
            n = int.from_bytes(buf[pos + 4 : pos + 8], "big")
            if n < 2 or n > self.max_payload:
                # Not a frame: a false header. Hunt again from the next byte.
                log.debug("false header at stream offset %d (length %d)", self._base + pos, n)
                self.garbage_bytes += 1
                pos += 1
                continue
            total = FRAME_OVERHEAD + n
            if end - pos < total:
                break
            payload = bytes(buf[pos + 8 : pos + 8 + n])
            got = buf[pos + 8 + n]
            want = checksum(payload)
            if got != want:
                self.frames_dropped += 1
                log.warning(
                    "dropped frame at stream offset %d: checksum %02X at frame offset %d, "
                    "payload XOR is %02X (length %d, service %02X %02X)",
                    self._base + pos,
                    got,
                    8 + n,
                    want,
                    n,
                    payload[0],
                    payload[1],
                )
                self.garbage_bytes += 1
                pos += 1
                continue
            self.frames_ok += 1
            out.append(Frame(payload, self._base + pos))
            pos += total
        if pos:
            del buf[:pos]
            self._base += pos
        return out


# ---------------------------------------------------------------------------------------------
# Scan profiles


@functools.lru_cache(maxsize=64)
def _angles(start_ticks: int, step_ticks: int, n: int) -> np.ndarray:
    a = np.radians((start_ticks + step_ticks * np.arange(n, dtype=np.float64)) / 16.0)
    a.flags.writeable = False
    return a


@dataclass(eq=False, slots=True)
class Sector:
    """One sector of a scan profile; raw fields as sent (None when the format omits them)."""

    number: int | None
    #: DIRSTEP, motor ticks (1/16 degree).
    step_ticks: int | None
    #: TSTART, device ms (u16, raw).
    t_start_ms: int | None
    #: STARTDIR, ticks.
    start_ticks: int | None
    #: DISTANCE per point, raw 1/256 m (u16 array, shape (n,)); zeros when not sent.
    distances: np.ndarray
    #: DIRECTION per point, raw ticks, or None.
    directions: np.ndarray | None
    #: ECHO per point, or None.
    echoes: np.ndarray | None
    #: TEND, device ms (u16, raw).
    t_end_ms: int | None
    #: ENDDIR, ticks.
    end_ticks: int | None

    def __len__(self) -> int:
        return int(self.distances.size)

    @property
    def step_deg(self) -> float | None:
        return None if self.step_ticks is None else self.step_ticks / 16.0

    @property
    def start_deg(self) -> float | None:
        return None if self.start_ticks is None else self.start_ticks / 16.0

    @property
    def end_deg(self) -> float | None:
        return None if self.end_ticks is None else self.end_ticks / 16.0

    @property
    def angles(self) -> np.ndarray:
        """Angle of each point in radians (DIRECTION if sent, else STARTDIR + j * DIRSTEP)."""
        if self.directions is not None:
            return np.radians(self.directions.astype(np.float64) / 16.0)
        return _angles(self.start_ticks or 0, self.step_ticks or 0, int(self.distances.size))

    @property
    def ranges(self) -> np.ndarray:
        """Range of each point in metres; NaN where the distance is 0 (no return)."""
        r = self.distances.astype(np.float64)
        r *= 1.0 / 256.0
        r[self.distances == 0] = np.nan
        return r


@dataclass(eq=False)
class Profile:
    """One scan profile (service 0x83 0x01)."""

    format: int
    sectors: list[Sector]
    #: PROFILESENT: profiles sent since the GET_PROFILE request.
    profile_sent: int | None = None
    #: PROFILECOUNT: the device's profile counter (u16).
    profile_count: int | None = None
    layer: int | None = None
    #: From SENSTAT (None when not sent).
    sensor_mode: int | None = None
    motor_mode: int | None = None
    #: Time of the first sector's start in seconds, unwrapped (set by the client).
    stamp: float | None = None
    #: Host time (time.time()) at which the client received the frame.
    received: float | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def points(self) -> int:
        return sum(len(s) for s in self.sectors)

    @property
    def angles(self) -> np.ndarray:
        """Angles of all sectors' points, concatenated (radians)."""
        if "a" not in self._cache:
            parts = [s.angles for s in self.sectors]
            self._cache["a"] = np.concatenate(parts) if parts else np.zeros(0)
        return self._cache["a"]

    @property
    def ranges(self) -> np.ndarray:
        """Ranges of all sectors' points, concatenated (metres, NaN for no return)."""
        if "r" not in self._cache:
            if len(self.sectors) == 1:
                self._cache["r"] = self.sectors[0].ranges
            else:
                parts = [s.ranges for s in self.sectors]
                self._cache["r"] = np.concatenate(parts) if parts else np.zeros(0)
        return self._cache["r"]

    @property
    def t_start_ms(self) -> int | None:
        """Raw TSTART of the first sector."""
        return self.sectors[0].t_start_ms if self.sectors else None

    def to_scan(
        self,
        *,
        range_min: float = 0.5,
        range_max: float = 250.0,
        angle_offset: float = 0.0,
        no_return: float = math.nan,
        index: int = 0,
        origin: str = "",
        stamp: float | None = None,
    ):
        """The profile as a :class:`dynslam.io.datasets.Scan` (no pose; the laser frame is the
        device's, turned by ``angle_offset`` radians).

        ``range_min``/``range_max`` default to the reference ROS node's 0.5 m and 250 m;
        no-return beams get ``no_return`` (NaN: invalid; ``math.inf``: free up to range_max).
        The stamp is :attr:`stamp` (or ``stamp``, or the raw TSTART in seconds).
        """
        from dynslam.io.datasets.scan import Scan

        ranges = self.ranges
        if not (isinstance(no_return, float) and math.isnan(no_return)):
            ranges = np.where(np.isnan(ranges), no_return, ranges)
        angles = self.angles
        if angle_offset:
            angles = angles + angle_offset
        if stamp is None:
            stamp = self.stamp
        if stamp is None:
            stamp = (self.t_start_ms or 0) / 1000.0
        return Scan(
            ranges=ranges,
            angles=angles,
            stamp=float(stamp),
            range_min=range_min,
            range_max=range_max,
            index=index,
            origin=origin or f"ld-oem#profile{self.profile_count}",
        )


def _u16(p: bytes, o: int, what: str) -> int:
    if o + 2 > len(p):
        raise LidarProtocolError(f"profile offset {o}: payload of {len(p)} bytes ends before {what}")
    return (p[o] << 8) | p[o + 1]


def parse_profile(payload: bytes | bytearray | memoryview) -> Profile:
    """A scan profile from a frame's payload (starting with ``83 01``).

    Raises :class:`LidarProtocolError` naming the payload offset of the fault; nothing else.
    """
    p = bytes(payload)
    if len(p) < 6:
        raise LidarProtocolError(f"profile offset 0: payload of {len(p)} bytes is shorter than 6")
    if p[0] != 0x83 or p[1] != 0x01:
        raise LidarProtocolError(
            f"profile offset 0: service {p[0]:02X} {p[1]:02X} is not a scan profile (83 01)"
        )
    fmt = (p[2] << 8) | p[3]
    if fmt & UNDEFINED_FORMAT_BITS:
        raise LidarProtocolError(f"profile offset 2: format {fmt:04X} sets undefined bits")
    nsec = (p[4] << 8) | p[5]
    if nsec > MAX_SECTORS:
        raise LidarProtocolError(f"profile offset 4: {nsec} sectors, at most {MAX_SECTORS}")
    o = 6
    prof = Profile(format=fmt, sectors=[])
    if fmt & PROFILESENT:
        prof.profile_sent = _u16(p, o, "PROFILESENT")
        o += 2
    if fmt & PROFILECOUNT:
        prof.profile_count = _u16(p, o, "PROFILECOUNT")
        o += 2
    if fmt & LAYERNUM:
        prof.layer = _u16(p, o, "LAYERNUM")
        o += 2
    per_point = (
        bool(fmt & DISTANCE) + bool(fmt & DIRECTION) + bool(fmt & ECHO)
    )
    for s in range(nsec):
        number = step = npts = t0 = start = t1 = stop = None
        if fmt & SECTORNUM:
            number = _u16(p, o, f"SECTORNUM of sector {s}")
            o += 2
        if fmt & DIRSTEP:
            step = _u16(p, o, f"DIRSTEP of sector {s}")
            o += 2
        if fmt & POINTNUM:
            npts = _u16(p, o, f"POINTNUM of sector {s}")
            if npts > MAX_POINTS_PER_SECTOR:
                raise LidarProtocolError(
                    f"profile offset {o}: sector {s} has {npts} points, at most "
                    f"{MAX_POINTS_PER_SECTOR}"
                )
            o += 2
        n = npts or 0
        if fmt & TSTART:
            t0 = _u16(p, o, f"TSTART of sector {s}")
            o += 2
        if fmt & STARTDIR:
            start = _u16(p, o, f"STARTDIR of sector {s}")
            o += 2
        distances: np.ndarray
        directions = echoes = None
        if n and per_point:
            size = 2 * per_point * n
            if o + size > len(p):
                raise LidarProtocolError(
                    f"profile offset {o}: sector {s} needs {size} bytes for {n} points, "
                    f"{len(p) - o} left"
                )
            block = np.frombuffer(p, dtype=">u2", count=per_point * n, offset=o)
            o += size
            if per_point == 1:
                col = block
                if fmt & DISTANCE:
                    distances = col
                elif fmt & DIRECTION:
                    directions = col
                    distances = np.zeros(n, dtype=">u2")
                else:
                    echoes = col
                    distances = np.zeros(n, dtype=">u2")
            else:
                block = block.reshape(n, per_point)
                k = 0
                if fmt & DISTANCE:
                    distances = block[:, k]
                    k += 1
                else:
                    distances = np.zeros(n, dtype=">u2")
                if fmt & DIRECTION:
                    directions = block[:, k]
                    k += 1
                if fmt & ECHO:
                    echoes = block[:, k]
        else:
            distances = np.zeros(n, dtype=">u2")
        if fmt & TEND:
            t1 = _u16(p, o, f"TEND of sector {s}")
            o += 2
        if fmt & ENDDIR:
            stop = _u16(p, o, f"ENDDIR of sector {s}")
            o += 2
        prof.sectors.append(Sector(number, step, t0, start, distances, directions, echoes, t1, stop))
    if fmt & SENSTAT:
        left = len(p) - o
        if left >= 4:
            status = p[o + 3]
            o += 4
        elif left >= 2:
            status = p[o + 1]
            o += 2
        else:
            raise LidarProtocolError(
                f"profile offset {o}: payload of {len(p)} bytes ends before SENSTAT"
            )
        prof.sensor_mode, prof.motor_mode = decode_status(status)
    if o != len(p):
        raise LidarProtocolError(
            f"profile offset {o}: {len(p) - o} bytes left over after the fields of format {fmt:04X}"
        )
    return prof


def encode_profile(
    sectors: Iterable[dict],
    *,
    format: int = FORMAT_RANGE,
    profile_sent: int = 0,
    profile_count: int = 0,
    layer: int = 0,
    status: int = 0x03,
) -> bytes:
    """The payload of a scan profile (``83 01 ...``) for any format mask.

    Each sector is a dict with ``distances`` (raw u16, 1/256 m) and optionally ``number``,
    ``step_ticks``, ``t_start_ms``, ``start_ticks``, ``directions``, ``echoes``, ``t_end_ms``,
    ``end_ticks`` (missing ones are 0); without the POINTNUM bit no points are written.
    ``status`` is the status byte (motor mode << 4 | sensor
    mode); SENSTAT is written as 4 bytes, the status last.
    """
    sectors = list(sectors)
    parts: list[bytes] = [b"\x83\x01", words(format, len(sectors))]
    if format & PROFILESENT:
        parts.append(words(profile_sent & 0xFFFF))
    if format & PROFILECOUNT:
        parts.append(words(profile_count & 0xFFFF))
    if format & LAYERNUM:
        parts.append(words(layer))
    for s in sectors:
        dist = np.asarray(s["distances"]).astype(">u2", copy=False)
        # Without POINTNUM a receiver cannot know the point count: no points are written.
        n = dist.size if format & POINTNUM else 0
        dist = dist[:n]
        if format & SECTORNUM:
            parts.append(words(s.get("number", 0)))
        if format & DIRSTEP:
            parts.append(words(s.get("step_ticks", 0)))
        if format & POINTNUM:
            parts.append(words(n))
        if format & TSTART:
            parts.append(words(s.get("t_start_ms", 0) & 0xFFFF))
        if format & STARTDIR:
            parts.append(words(s.get("start_ticks", 0)))
        cols = []
        if format & DISTANCE:
            cols.append(dist)
        if format & DIRECTION:
            d = s.get("directions")
            cols.append(np.zeros(n, ">u2") if d is None else np.asarray(d).astype(">u2")[:n])
        if format & ECHO:
            e = s.get("echoes")
            cols.append(np.zeros(n, ">u2") if e is None else np.asarray(e).astype(">u2")[:n])
        if cols:
            block = cols[0] if len(cols) == 1 else np.stack(cols, axis=1)
            parts.append(block.astype(">u2", copy=False).tobytes())
        if format & TEND:
            parts.append(words(s.get("t_end_ms", 0) & 0xFFFF))
        if format & ENDDIR:
            parts.append(words(s.get("end_ticks", 0)))
    if format & SENSTAT:
        parts.append(bytes((0, 0, 0, status & 0xFF)))
    return b"".join(parts)


class TimestampUnwrapper:
    """Unwraps u16 millisecond timestamps (wrapping every 65.536 s) into a growing count.

    Within a stream each new stamp is taken as the smallest forward step from the last one.
    After a gap (a reconnect), pass ``host_elapsed`` (seconds since the last stamp, by the host
    clock) to :meth:`unwrap` so that whole wraps during the gap are counted too.
    """

    __slots__ = ("_last_raw", "_total")

    def __init__(self) -> None:
        self._last_raw: int | None = None
        self._total = 0

    def reset(self) -> None:
        self._last_raw = None
        self._total = 0

    def unwrap(self, raw_ms: int, host_elapsed: float | None = None) -> int:
        """The unwrapped time in ms of ``raw_ms`` (0..65535)."""
        raw_ms &= 0xFFFF
        if self._last_raw is None:
            self._total = raw_ms
        else:
            d = (raw_ms - self._last_raw) & 0xFFFF
            if host_elapsed is not None and host_elapsed > 0:
                k = round((host_elapsed * 1000.0 - d) / 65536.0)
                if k > 0:
                    d += k * 65536
            self._total += d
        self._last_raw = raw_ms
        return self._total
