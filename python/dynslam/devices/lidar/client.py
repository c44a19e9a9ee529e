"""A TCP client for the SICK LD-OEM's binary protocol that survives a flaky link.

:class:`LdOemClient` runs the reference driver's start-up sequence, streams scan profiles and
hands them out as :class:`~dynslam.devices.lidar.protocol.Profile` or :class:`~dynslam.io.datasets.Scan`
objects. Everything happens in the caller's thread (no background thread): the iterators read
the socket when their queue is empty.

Faults:

* A dropped connection (EOF, reset) or a stalled one is closed and reopened with exponential
  back-off (``backoff_initial`` doubling up to ``backoff_max``); the start-up sequence and the
  stream request are done again, and streaming resumes. A stream stalls when, while the
  iterator waits, no profile that yields a scan arrives for ``stream_timeout`` (replies:
  ``reply_timeout``): other frames, duplicates and unparseable profiles do not keep it alive,
  so a device that sends only those is reconnected like a silent one
  (:attr:`StreamStats.stream_timeouts`).
* ``max_bad_profiles`` unparseable profiles in a row (no usable profile between them) are a
  fault too (:attr:`StreamStats.bad_profile_faults`): the connection is dropped and reopened
  without waiting for the stall time-out, once the profiles already queued are delivered.
* A frame whose bytes stop for longer than ``byte_timeout`` (35 ms in the reference driver) is
  given up (:attr:`StreamStats.byte_timeouts`, :attr:`StreamStats.frames_truncated`).
* Every complete frame received before a drop has already been parsed and queued: the
  iterators deliver it before reconnecting.
* Frames with a bad checksum are dropped and counted (:attr:`StreamStats.frames_dropped`),
  bytes between frames are skipped and counted (:attr:`StreamStats.garbage_bytes`), profiles
  that do not parse are dropped and counted (:attr:`StreamStats.profiles_bad`); all are logged
  on the ``dynslam.devices.lidar`` logger. A repeated PROFILECOUNT is dropped; gaps in PROFILECOUNT are
  counted in :attr:`StreamStats.profiles_missed`.

The client never sends SET_CONFIGURATION (which writes the device's flash) except from
:meth:`LdOemClient.set_global_configuration` called with ``write_flash=True``.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import NamedTuple

from dynslam.devices.lidar import protocol as P
from dynslam.devices.lidar.protocol import (
    Frame,
    FrameDecoder,
    LidarConnectionError,
    LidarDeviceError,
    LidarError,
    LidarTimeoutError,
    Profile,
    SensorMode,
    TimestampUnwrapper,
)

__all__ = ["DeviceStatus", "GlobalConfig", "LdOemClient", "SectorFunction", "StreamStats"]

log = logging.getLogger("dynslam.devices.lidar")

_NAMES = {
    P.GET_IDENTIFICATION: "GET_IDENTIFICATION",
    P.GET_STATUS: "GET_STATUS",
    P.GET_SIGNAL: "GET_SIGNAL",
    P.SET_SIGNAL: "SET_SIGNAL",
    P.SET_CONFIGURATION: "SET_CONFIGURATION",
    P.GET_CONFIGURATION: "GET_CONFIGURATION",
    P.GET_SYNC_CLOCK: "GET_SYNC_CLOCK",
    P.GET_FUNCTION: "GET_FUNCTION",
    P.GET_PROFILE: "GET_PROFILE",
    P.CANCEL_PROFILE: "CANCEL_PROFILE",
    P.RESET: "RESET",
    P.TRANS_IDLE: "TRANS_IDLE",
    P.TRANS_ROTATE: "TRANS_ROTATE",
    P.TRANS_MEASURE: "TRANS_MEASURE",
}
_TRANS = {SensorMode.IDLE: P.TRANS_IDLE, SensorMode.ROTATE: P.TRANS_ROTATE, SensorMode.MEASURE: P.TRANS_MEASURE}


@dataclass
class StreamStats:
    """Counters of a client, over all its connections."""

    #: Frames received whole with a good checksum.
    frames_ok: int = 0
    #: Frames dropped for a bad checksum.
    frames_dropped: int = 0
    #: Bytes skipped while hunting for a frame (noise, and the bytes of dropped frames).
    garbage_bytes: int = 0
    #: Incomplete frames given up (byte timeout, or the connection lost mid-frame).
    frames_truncated: int = 0
    #: Gaps longer than byte_timeout inside a frame.
    byte_timeouts: int = 0
    #: Stalls: stream_timeout without a profile that yields a scan (silence, or only other
    #: frames, duplicates or unparseable profiles).
    stream_timeouts: int = 0
    #: Connections lost (drop, reset, stall or a run of bad profiles) while in use.
    connection_losses: int = 0
    #: Successful reconnections (start-up and stream request redone).
    reconnects: int = 0
    #: Reconnection attempts that failed.
    reconnect_failures: int = 0
    #: Profiles parsed and queued.
    profiles: int = 0
    #: Profile frames that did not parse (dropped).
    profiles_bad: int = 0
    #: Runs of max_bad_profiles unparseable profiles in a row, each treated as a lost connection.
    bad_profile_faults: int = 0
    #: Profiles with a repeated PROFILECOUNT (dropped).
    profiles_duplicate: int = 0
    #: Profiles the device counted but the client never got (PROFILECOUNT gaps).
    profiles_missed: int = 0
    #: Frames that were neither a profile nor the awaited reply.
    frames_unexpected: int = 0
    bytes_received: int = 0

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


class DeviceStatus(NamedTuple):
    sensor_mode: int
    motor_mode: int


@dataclass(frozen=True)
class GlobalConfig:
    """GET_CONFIGURATION global (key 0x10)."""

    sensor_id: int
    motor_hz: int
    #: Angle step in motor ticks (1/16 degree).
    step_ticks: int

    @property
    def step_deg(self) -> float:
        return self.step_ticks / 16.0


@dataclass(frozen=True)
class SectorFunction:
    """GET_FUNCTION of one sector."""

    sector: int
    #: 0 not initialised, 1 no measurement, 2 reserved, 3 normal measurement, 4 reference.
    function: int
    stop_ticks: int

    @property
    def stop_deg(self) -> float:
        return self.stop_ticks / 16.0


class LdOemClient:
    """Client of one LD-OEM at ``host:port`` (a port outside 1..65535, or an invalid option,
    raises :class:`~dynslam.devices.lidar.protocol.LidarError` here).

    Timeouts in seconds: ``connect_timeout`` (1 s), ``reply_timeout`` (5 s), ``byte_timeout``
    between bytes of one frame (0.035 s), ``stream_timeout`` while streaming (default:
    ``reply_timeout``): the longest wait, since the last profile that yielded a scan (or the
    stream request), for the next one; time the caller spends away from the iterator is not
    counted. ``max_bad_profiles`` (10: 0.5 to 2 s of profiles at the device's 5..20 Hz) is the
    number of unparseable profiles in a row that counts as a fault; fewer are dropped and
    counted only, so an occasional bad profile costs no reconnection. ``reconnect=False``
    raises :class:`~dynslam.devices.lidar.protocol.LidarConnectionError` instead of reconnecting;
    ``max_reconnect_attempts`` bounds consecutive failed attempts (None: no bound).

    Scans (:meth:`scans`) get ``range_min``/``range_max`` (the reference ROS node's 0.5 m and
    250 m), ``angle_offset`` (radians added to the device's angles) and ``no_return`` (the range
    given to beams without a return: NaN, invalid; ``math.inf``: free up to range_max).

    Not thread-safe: use it from one thread (:meth:`close` may be called from another to end
    a blocked iterator).
    """

    def __init__(
        self,
        host: str = "192.168.1.10",
        port: int = 49152,
        *,
        connect_timeout: float = 1.0,
        reply_timeout: float = 5.0,
        byte_timeout: float = 0.035,
        stream_timeout: float | None = None,
        reconnect: bool = True,
        backoff_initial: float = 0.1,
        backoff_max: float = 5.0,
        backoff_factor: float = 2.0,
        max_reconnect_attempts: int | None = None,
        max_bad_profiles: int = 10,
        range_min: float = 0.5,
        range_max: float = 250.0,
        angle_offset: float = 0.0,
        no_return: float = math.nan,
        recv_size: int = 65536,
    ) -> None:
        port = int(port)
        if not 1 <= port <= 65535:
            raise LidarError(f"ld-oem {host}:{port}: port {port} is out of 1..65535")
        for name, v in (
            ("connect_timeout", connect_timeout),
            ("reply_timeout", reply_timeout),
            ("byte_timeout", byte_timeout),
            ("stream_timeout", reply_timeout if stream_timeout is None else stream_timeout),
        ):
            if not v > 0:
                raise LidarError(f"{name} must be > 0, got {v}")
        if isinstance(max_bad_profiles, bool) or not isinstance(max_bad_profiles, int) or max_bad_profiles < 1:
            raise LidarError(f"max_bad_profiles must be an integer >= 1, got {max_bad_profiles!r}")
        self.host = host
        self.port = port
        self.connect_timeout = connect_timeout
        self.reply_timeout = reply_timeout
        self.byte_timeout = byte_timeout
        self.stream_timeout = reply_timeout if stream_timeout is None else stream_timeout
        self.reconnect = reconnect
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.backoff_factor = backoff_factor
        self.max_reconnect_attempts = max_reconnect_attempts
        self.max_bad_profiles = max_bad_profiles
        self.range_min = range_min
        self.range_max = range_max
        self.angle_offset = angle_offset
        self.no_return = no_return
        self.stats = StreamStats()
        #: Filled by the start-up sequence.
        self.identity: dict[str, str] = {}
        self.ethernet: dict[str, object] = {}
        self.config: GlobalConfig | None = None
        self.sector_functions: list[SectorFunction] = []
        self.sensor_mode: int | None = None
        self.motor_mode: int | None = None
        self._sock: socket.socket | None = None
        self._decoder = FrameDecoder()
        self._rbuf = bytearray(recv_size)
        self._queue: deque[Profile] = deque()
        self._unwrap = TimestampUnwrapper()
        self._stream: tuple[int | None, int] | None = None  # (motor_hz, format) while streaming
        self._closed = False
        # Start of the current stall window: the last profile queued, or the stream request.
        self._stall_since = 0.0
        # Unparseable profiles since the last usable one, and the fault they raised (handled
        # by profiles() once the queue is empty, so nothing received is held back by it).
        self._bad_run = 0
        self._fault: LidarConnectionError | None = None
        self._last_profile_mono: float | None = None
        self._gap = False
        self._last_count: int | None = None
        self._backoff = backoff_initial
        self._scan_index = 0
        self._reader: int | None = None  # thread id inside profiles()

    # -- connection ------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._sock is not None

    @property
    def streaming(self) -> bool:
        return self._stream is not None

    def connect(self) -> None:
        """Opens the connection and runs the start-up sequence (device left in IDLE)."""
        self._closed = False
        self._open()
        try:
            self._startup()
        except BaseException:
            self._drop_socket()
            raise

    def _open(self) -> None:
        self._drop_socket()
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        except (TimeoutError, socket.timeout) as e:
            raise LidarTimeoutError(
                f"ld-oem {self.host}:{self.port}: no connection within {self.connect_timeout} s"
            ) from e
        except OSError as e:
            raise LidarConnectionError(f"ld-oem {self.host}:{self.port}: cannot connect: {e}") from e
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        log.info("connected to LD-OEM at %s:%d", self.host, self.port)

    def _drop_socket(self) -> None:
        sock, self._sock = self._sock, None
        # A run of bad profiles belongs to the connection that carried it.
        self._bad_run = 0
        self._fault = None
        self._sync_decoder_stats()
        if self._decoder.buffered:
            self._decoder.discard_partial()
            self._sync_decoder_stats()
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass

    def _startup(self) -> None:
        """The reference driver's sequence: status, identification, IDLE, configuration,
        sector functions, signals off."""
        self.get_status()
        identity: dict[str, str] = {}
        for item, name in P.IDENTIFICATION_ITEMS.items():
            try:
                reply = self._request(P.GET_IDENTIFICATION, item)
            except LidarDeviceError as e:
                log.debug("identification item %d refused: %s", item, e)
                continue
            identity[name] = reply.payload[2:].split(b"\0", 1)[0].decode("latin-1")
        self.identity = identity
        self._set_mode(SensorMode.IDLE)
        try:
            self.ethernet = self._get_ethernet()
        except LidarDeviceError as e:
            log.debug("ethernet configuration refused: %s", e)
        self.config = self.get_configuration()
        self.sector_functions = [self._get_function(i) for i in range(P.MAX_SECTORS)]
        self._request(P.SET_SIGNAL, 0)

    # -- requests --------------------------------------------------------------------------

    def _request(self, service: tuple[int, int], *params: int, data: bytes = b"", timeout: float | None = None) -> Frame:
        """Sends a request; returns its reply frame. Profiles arriving meanwhile are queued."""
        if self._sock is None:
            raise LidarConnectionError(f"ld-oem {self.host}:{self.port}: not connected")
        name = _NAMES.get(service, f"{service[0]:02X} {service[1]:02X}")
        try:
            self._sock.sendall(P.request(service, *params, data=data))
        except OSError as e:
            raise LidarConnectionError(f"ld-oem {self.host}:{self.port}: sending {name}: {e}") from e
        deadline = time.monotonic() + (self.reply_timeout if timeout is None else timeout)
        code, sub = service[0] | P.REPLY_BIT, service[1]
        while True:
            frames = self._recv(deadline, f"reply to {name}")
            reply = None
            got_profile = False
            for f in frames:
                if f.is_profile:
                    self._accept_profile(f)
                    got_profile = True
                elif reply is None and f.payload[0] == code and f.payload[1] == sub:
                    reply = f
                else:
                    self.stats.frames_unexpected += 1
                    log.debug("unexpected frame %s while waiting for %s", f.payload[:8].hex(" "), name)
            if reply is None and got_profile and service == P.GET_PROFILE:
                # A device that answers GET_PROFILE with the first profile itself.
                return Frame(bytes((0x83, 0x01)) + P.words(params[1]), 0)
            if reply is not None:
                p = reply.payload
                if reply.is_error_reply:
                    err = (p[4] << 8) | p[5]
                    raise LidarDeviceError(f"ld-oem {self.host}:{self.port}: {name} refused (error {err})")
                return reply

    def _recv(self, deadline: float, what: str) -> list[Frame]:
        """One read; the frames it completes. Raises on timeout (no frame by ``deadline``) or
        on a lost connection."""
        sock = self._sock
        if sock is None:
            raise LidarConnectionError(f"ld-oem {self.host}:{self.port}: not connected")
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise LidarTimeoutError(f"ld-oem {self.host}:{self.port}: timed out waiting for {what}")
        byte_wait = self._decoder.in_frame and remaining > self.byte_timeout
        try:
            sock.settimeout(self.byte_timeout if byte_wait else remaining)
            n = sock.recv_into(self._rbuf)
        except (TimeoutError, socket.timeout):
            if byte_wait:
                self.stats.byte_timeouts += 1
                log.warning(
                    "ld-oem %s:%d: no byte for %.3f s inside a frame; frame given up",
                    self.host,
                    self.port,
                    self.byte_timeout,
                )
                self._decoder.discard_partial()
                self._sync_decoder_stats()
                return []
            raise LidarTimeoutError(f"ld-oem {self.host}:{self.port}: timed out waiting for {what}") from None
        except OSError as e:
            raise LidarConnectionError(f"ld-oem {self.host}:{self.port}: connection lost: {e}") from e
        if n == 0:
            raise LidarConnectionError(f"ld-oem {self.host}:{self.port}: connection closed by the device")
        self.stats.bytes_received += n
        frames = self._decoder.feed(memoryview(self._rbuf)[:n])
        self._sync_decoder_stats()
        return frames

    def _sync_decoder_stats(self) -> None:
        d = self._decoder
        s = self.stats
        s.frames_ok = d.frames_ok
        s.frames_dropped = d.frames_dropped
        s.garbage_bytes = d.garbage_bytes
        s.frames_truncated = d.frames_truncated

    def _accept_profile(self, frame: Frame) -> None:
        try:
            prof = P.parse_profile(frame.payload)
        except P.LidarProtocolError as e:
            self.stats.profiles_bad += 1
            self._bad_run += 1
            log.warning("ld-oem: profile frame at stream offset %d dropped: %s", frame.offset, e)
            # Only a stream can go bad: profiles trailing a cancelled one are just dropped.
            if self._bad_run >= self.max_bad_profiles and self._fault is None and self._stream is not None:
                self.stats.bad_profile_faults += 1
                self._fault = LidarConnectionError(
                    f"ld-oem {self.host}:{self.port}: {self._bad_run} profiles in a row did not parse "
                    f"(last: {e})"
                )
            return
        mono = time.monotonic()
        count = prof.profile_count
        if count is not None and self._last_count is not None:
            gap = (count - self._last_count) & 0xFFFF
            if gap == 0:
                self.stats.profiles_duplicate += 1
                log.warning("ld-oem: repeated profile %d dropped", count)
                return
            if gap < 0x8000:
                self.stats.profiles_missed += gap - 1
        if count is not None:
            self._last_count = count
        raw = prof.t_start_ms
        if raw is not None:
            elapsed = None
            if self._gap and self._last_profile_mono is not None:
                elapsed = mono - self._last_profile_mono
            prof.stamp = self._unwrap.unwrap(raw, elapsed) / 1000.0
        self._gap = False
        self._last_profile_mono = mono
        self._stall_since = mono
        self._bad_run = 0
        prof.received = time.time()
        self._queue.append(prof)
        self.stats.profiles += 1
        self._backoff = self.backoff_initial

    # -- device operations -----------------------------------------------------------------

    def _note_status(self, frame: Frame) -> DeviceStatus:
        st = DeviceStatus(*frame.status())
        self.sensor_mode, self.motor_mode = st
        return st

    def get_status(self) -> DeviceStatus:
        """GET_STATUS: (sensor mode, motor mode)."""
        return self._note_status(self._request(P.GET_STATUS))

    def get_configuration(self) -> GlobalConfig:
        """GET_CONFIGURATION global: sensor id, motor speed (Hz), angle step."""
        f = self._request(P.GET_CONFIGURATION, P.CONFIG_KEY_GLOBAL)
        if f.word(2) != P.CONFIG_KEY_GLOBAL:
            raise P.LidarProtocolError(f"GET_CONFIGURATION reply offset 2: key {f.word(2):04X}, expected 0010")
        return GlobalConfig(f.word(4), f.word(6), f.word(8))

    def _get_ethernet(self) -> dict[str, object]:
        f = self._request(P.GET_CONFIGURATION, P.CONFIG_KEY_ETHERNET)
        w = [f.word(i) for i in range(2, len(f.payload) - 1, 2)]
        out: dict[str, object] = {"key": w[0] if w else None}
        if len(w) >= 13:
            out["ip"] = ".".join(str(v) for v in w[1:5])
            out["subnet"] = ".".join(str(v) for v in w[5:9])
            out["gateway"] = ".".join(str(v) for v in w[9:13])
        if len(w) >= 15:
            out["node_id"], out["transparent_tcp_port"] = w[13], w[14]
        return out

    def _get_function(self, sector: int) -> SectorFunction:
        f = self._request(P.GET_FUNCTION, sector)
        return SectorFunction(f.word(2), f.word(4), f.word(6))

    def _trans(self, target: SensorMode, speed: int = 0) -> None:
        service = _TRANS[target]
        params = (speed,) if target == SensorMode.ROTATE else ()
        f = self._request(service, *params)
        sensor, motor = self._note_status(f)
        name = _NAMES[service]
        if sensor != target:
            code = f.word(6) if len(f.payload) >= 8 else None
            why = (P.TRANS_MEASURE_CODES.get(code, f"code {code}")
                   if code is not None and target == SensorMode.MEASURE else f"code {code}")
            raise LidarDeviceError(
                f"ld-oem {self.host}:{self.port}: {name} left the sensor in mode {sensor!r} ({why})"
            )
        if motor != P.MotorMode.OK:
            raise LidarDeviceError(f"ld-oem {self.host}:{self.port}: {name}: motor mode {motor!r}")

    def _cancel(self) -> None:
        self._note_status(self._request(P.CANCEL_PROFILE))

    def _set_mode(self, target: SensorMode, speed: int = 0) -> None:
        """Moves the sensor to ``target`` following the mode rule (through ROTATE, cancelling
        a stream before leaving MEASURE)."""
        mode = self.sensor_mode
        if mode == target and target != SensorMode.ROTATE:
            return
        if mode == SensorMode.MEASURE:
            self._cancel()
        if target == SensorMode.ROTATE:
            self._trans(SensorMode.ROTATE, speed)
            return
        if target == SensorMode.MEASURE and self.sensor_mode != SensorMode.ROTATE:
            self._trans(SensorMode.ROTATE, speed)
        if target == SensorMode.IDLE and self.sensor_mode == SensorMode.MEASURE:
            self._trans(SensorMode.ROTATE, speed)
        self._trans(target)

    def start_streaming(self, motor_hz: int | None = None, format: int = P.FORMAT_RANGE) -> None:
        """TRANS_ROTATE (``motor_hz``, or the speed in flash) -> TRANS_MEASURE -> GET_PROFILE
        streaming ``format`` (0x39FF distances, 0x3DFF with echoes). Connects first if needed."""
        if motor_hz is not None and not 5 <= motor_hz <= 20:
            raise LidarError(f"motor speed {motor_hz} Hz is out of 5..20")
        if format & P.UNDEFINED_FORMAT_BITS or not 0 <= format <= 0xFFFF:
            raise LidarError(f"profile format {format:04X} sets undefined bits")
        if self._sock is None:
            self.connect()
        self._start_stream(motor_hz, format)

    def _start_stream(self, motor_hz: int | None, format: int) -> None:
        self._bad_run = 0
        self._fault = None
        if self.sensor_mode == SensorMode.MEASURE:
            self._cancel()
        self._trans(SensorMode.ROTATE, motor_hz or 0)
        self._trans(SensorMode.MEASURE)
        reply = self._request(P.GET_PROFILE, 0, format)
        if reply.word(2) != format:
            raise LidarDeviceError(
                f"ld-oem {self.host}:{self.port}: GET_PROFILE answered format {reply.word(2):04X}, "
                f"asked {format:04X}"
            )
        self._stream = (motor_hz, format)
        self._stall_since = time.monotonic()
        log.info("ld-oem %s:%d: streaming format %04X", self.host, self.port, format)

    def stop(self) -> None:
        """Ends the stream: CANCEL_PROFILE, TRANS_ROTATE, TRANS_IDLE. Queued profiles stay."""
        was = self._stream
        self._stream = None
        if self._sock is None:
            return
        if was is not None or self.sensor_mode == SensorMode.MEASURE:
            self._cancel()
            self._trans(SensorMode.ROTATE, (was[0] if was else None) or 0)
        self._set_mode(SensorMode.IDLE)

    def close(self) -> None:
        """Stops streaming (best effort, short timeout) and closes the connection.

        Called from another thread while :meth:`profiles` blocks there, it only shuts the
        socket down (the iterator then ends); the device is left streaming until it notices.
        """
        if self._closed and self._sock is None:
            return
        self._closed = True
        if self._reader is not None and self._reader != threading.get_ident():
            # Another thread reads the socket: wake it up; it closes the socket itself.
            sock = self._sock
            if sock is not None:
                try:
                    sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
            return
        if self._sock is not None:
            old = self.reply_timeout
            self.reply_timeout = min(old, 0.5)
            try:
                self.stop()
            except (LidarError, OSError) as e:
                log.debug("stop on close failed: %s", e)
            finally:
                self.reply_timeout = old
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._drop_socket()
        self._stream = None

    def __enter__(self) -> LdOemClient:
        if self._sock is None:
            self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_global_configuration(
        self, sensor_id: int, motor_hz: int, step_deg: float, *, write_flash: bool = False
    ) -> GlobalConfig:
        """SET_CONFIGURATION global — **writes the device's flash**; refused unless
        ``write_flash=True``. Leaves the device in IDLE; returns the configuration read back."""
        if write_flash is not True:
            raise LidarError(
                "SET_CONFIGURATION writes the LD-OEM's flash: pass write_flash=True to really do it"
            )
        ticks = step_deg * 16
        if not 5 <= motor_hz <= 20:
            raise LidarError(f"motor speed {motor_hz} Hz is out of 5..20")
        if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 2 or round(ticks) % 2:
            raise LidarError(f"angle step {step_deg} deg is not a positive multiple of 0.125")
        self.stop()
        self._set_mode(SensorMode.IDLE)
        self._request(P.SET_CONFIGURATION, P.CONFIG_KEY_GLOBAL, sensor_id, motor_hz, int(round(ticks)))
        self.config = self.get_configuration()
        return self.config

    # -- streaming -------------------------------------------------------------------------

    def profiles(self, limit: int | None = None) -> Iterator[Profile]:
        """Profiles as they arrive, reconnecting through faults; ends after ``limit`` profiles,
        on :meth:`close`, or (when not streaming) once the queue is empty."""
        n = 0
        me = threading.get_ident()
        self._reader = me
        # When the caller last asked for a profile: the stall window never starts before it,
        # as profiles sent while the caller was busy wait unread in the socket.
        asked = time.monotonic()
        try:
            while limit is None or n < limit:
                if self._queue:
                    n += 1
                    yield self._queue.popleft()
                    asked = time.monotonic()
                    continue
                if self._closed:
                    self._drop_socket()  # closed from another thread: this one owns the socket
                    self._stream = None
                    return
                if self._stream is None:
                    return
                if self._fault is not None:
                    self._lost(self._fault)
                    continue
                deadline = max(self._stall_since, asked) + self.stream_timeout
                try:
                    frames = self._recv(deadline, f"a profile that yields a scan ({self.stream_timeout:g} s)")
                except LidarConnectionError as e:
                    if self._closed:
                        self._drop_socket()
                        self._stream = None
                        return
                    self._lost(e)
                    continue
                for f in frames:
                    if f.is_profile:
                        self._accept_profile(f)
                    else:
                        self.stats.frames_unexpected += 1
                        log.debug("unexpected frame %s while streaming", f.payload[:8].hex(" "))
        finally:
            if self._reader == me:
                self._reader = None

    def scans(self, limit: int | None = None) -> Iterator:
        """Like :meth:`profiles`, as :class:`dynslam.io.datasets.Scan` objects (index counted
        over the client's life, stamp in device seconds, unwrapped)."""
        for prof in self.profiles(limit):
            scan = prof.to_scan(
                range_min=self.range_min,
                range_max=self.range_max,
                angle_offset=self.angle_offset,
                no_return=self.no_return,
                index=self._scan_index,
                origin=f"ld-oem://{self.host}:{self.port}#{prof.profile_count}",
            )
            self._scan_index += 1
            yield scan

    def _lost(self, err: LidarConnectionError) -> None:
        """Handles a lost, stalled or faulty stream: reconnects (or re-raises)."""
        self.stats.connection_losses += 1
        if isinstance(err, LidarTimeoutError):
            self.stats.stream_timeouts += 1
        log.warning("%s", err)
        self._drop_socket()
        if not self.reconnect:
            self._stream = None
            raise err
        self._reconnect()

    def _reconnect(self) -> None:
        assert self._stream is not None
        motor_hz, fmt = self._stream
        attempts = 0
        while True:
            if self._closed:
                return
            delay = self._backoff
            self._backoff = min(self._backoff * self.backoff_factor, self.backoff_max)
            time.sleep(delay)
            attempts += 1
            try:
                self._open()
                self.sensor_mode = None
                self._startup()
                self._start_stream(motor_hz, fmt)
            except (LidarError, OSError) as e:
                self.stats.reconnect_failures += 1
                self._drop_socket()
                if self.max_reconnect_attempts is not None and attempts >= self.max_reconnect_attempts:
                    self._stream = None
                    raise LidarConnectionError(
                        f"ld-oem {self.host}:{self.port}: gave up after {attempts} reconnection attempts: {e}"
                    ) from e
                log.warning("ld-oem %s:%d: reconnection attempt %d failed: %s", self.host, self.port, attempts, e)
                continue
            if self._closed:  # closed from another thread meanwhile
                self._drop_socket()
                return
            self.stats.reconnects += 1
            self._gap = True
            log.info("ld-oem %s:%d: reconnected, streaming again", self.host, self.port)
            return
