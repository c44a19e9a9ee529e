"""An LD-OEM emulator: a TCP server speaking the USP protocol, streaming simulated scans.

:class:`LdOemEmulator` runs in background threads (one accepting, one per connection). It
keeps a device state (sensor mode, motor speed, angle step, measuring sectors) across
connections, like a real device whose network link drops: a new connection replaces the old
one (a single-client device) and streaming stops when its connection goes. Scans come from
the simulator (:func:`dynslam.io.worlds.load_simulator`), resampled (nearest beam) to the configured
angle step and measuring sectors, ranges quantised to 1/256 m, 0 for no return, and sent at
the motor rate as ``83 01`` profile frames, one sector per measuring area.

Choices of the emulator where the spec is silent:

* Mode rule: IDLE <-> MEASURE only through ROTATE; TRANS_ROTATE or TRANS_IDLE while streaming
  are refused (the client must CANCEL_PROFILE first). A refused TRANS_* gets its normal reply
  (``84 sub 00 00 00 status code``) with the *unchanged* status in byte 5 and an error code in
  bytes 6..7: TRANS_MEASURE uses the spec's codes 1..4, other refusals code 5 (invalid
  transition) or 6 (bad motor speed).
* Other refused or unknown requests get an *error reply*: ``(code | 0x80) sub FF FF err``
  where ``err`` (u16) is 1 unknown service, 2 unknown subcode, 3 not allowed in the current
  mode, 4 bad parameter, 5 not supported by the emulator (:data:`ERROR_REPLY_MARK`).
* GET_PROFILE is acknowledged by ``83 01 format`` (4 bytes); profiles follow.
* SENSTAT is written as 4 bytes (status in the last), PROFILECOUNT counts every profile the
  device makes, PROFILESENT those since the GET_PROFILE; the device clock (TSTART/TEND) is ms
  since the emulator started plus ``clock_start_ms``, wrapping at 65536.
* GET_IDENTIFICATION replies ``81 01`` followed by a NUL-terminated ASCII string.
* The simulator loops: at its end it starts over (same seed).

A closed loop (:class:`dynslam.sim.robot.SimulatedRobot`) gives its own ``simulator`` (whose
sensor pose the simulated robot moves) and a ``scan_source``: a callable returning the next
scan to stream (a :class:`dynslam._core.SimScan`, or None to send nothing this turn); it may
block until a fresh scan exists, which then paces the stream. The emulator never calls the
external simulator itself when a ``scan_source`` is given (it only reads its angles and range
once, at construction), so the caller may step it from another thread. With a ``simulator``
and no ``scan_source`` each profile is ``simulator.step()`` at the simulator's current pose.

Fault hooks (for tests; each applies once, counted in profiles from the moment it is set):
:meth:`~LdOemEmulator.drop_after`, :meth:`~LdOemEmulator.stall_after`,
:meth:`~LdOemEmulator.garbage_after`, :meth:`~LdOemEmulator.corrupt_after`,
:meth:`~LdOemEmulator.reject_connections`. What was sent is recorded:
:attr:`~LdOemEmulator.sent_counts` (PROFILECOUNTs of profiles sent whole and intact),
:attr:`~LdOemEmulator.partial_counts`, :attr:`~LdOemEmulator.corrupt_counts`.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from dynslam.devices.lidar import protocol as P
from dynslam.io.worlds import load_simulator

__all__ = ["ERROR_REPLY_MARK", "LdOemEmulator"]

log = logging.getLogger("dynslam.devices.lidar.emulator")

#: Bytes [2..3] of an error reply.
ERROR_REPLY_MARK = 0xFFFF
ERR_UNKNOWN_SERVICE = 1
ERR_UNKNOWN_SUBCODE = 2
ERR_WRONG_MODE = 3
ERR_BAD_PARAMETER = 4
ERR_NOT_SUPPORTED = 5
#: Return codes of refused TRANS_IDLE / TRANS_ROTATE (bytes 6..7).
TRANS_INVALID = 5
TRANS_BAD_SPEED = 6

PEAK_PULSE_HZ = 14_400.0
MEAN_PULSE_HZ = 10_800.0

IDENTITY = {
    0x00: "1032423",
    0x01: "LD-OEM1000",
    0x02: "V2.0 (dynslam emulator)",
    0x03: "00000001",
    0x04: "00000001",
    0x05: "2041117",
    0x06: "LD-OEM-FW",
    0x07: "1.10",
    0x08: "2041118",
    0x09: "LD-OEM-APP",
    0x0A: "1.10",
}


@dataclass
class _Fault:
    kind: str  # "drop", "stall", "garbage", "corrupt"
    at: int  # applies before the profile with this serial (emulator-wide profile serial)
    mid_frame: bool = False
    fraction: float = 0.5
    seconds: float = 0.0
    data: bytes = b""
    count: int = 1
    what: str = "checksum"


class _Superseded(Exception):
    pass


class LdOemEmulator:
    """A fake LD-OEM on ``host:port`` (port 0: an ephemeral port, see :attr:`port`).

    A port outside 0..65535 raises :class:`~dynslam.devices.lidar.protocol.LidarError` here, and
    :meth:`start` raises it when it cannot listen (address in use, unknown host), naming
    ``host:port`` in both cases.

    ``sectors`` are the measuring areas as ``(start_deg, stop_deg)`` pairs, stop included
    (default one area over the whole turn: 0 to 360 - step). ``motor_hz`` and ``step_deg`` are
    the values "in flash". ``enforce_limits=False`` skips the pulse-rate caps (for benches).
    ``simulator`` / ``scan_source``: stream an external simulator's scans (see the module).
    """

    def __init__(
        self,
        scenario: str = "busy-hall",
        seed: int = 0,
        host: str = "127.0.0.1",
        port: int = 0,
        motor_hz: int = 10,
        step_deg: float = 0.5,
        sectors: list[tuple[float, float]] | None = None,
        *,
        sensor_id: int = 1,
        clock_start_ms: int = 0,
        enforce_limits: bool = True,
        simulator: Any = None,
        scan_source: Callable[[], Any] | None = None,
    ) -> None:
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise P.LidarError(f"lidar emulator {host}:{port}: port {port} is out of 0..65535 (0: any free port)")
        if not 5 <= motor_hz <= 20 or int(motor_hz) != motor_hz:
            raise P.LidarError(f"motor speed {motor_hz} Hz is out of 5..20 (whole Hz)")
        ticks = step_deg * 16
        if ticks < 2 or abs(ticks - round(ticks)) > 1e-9 or round(ticks) % 2:
            raise P.LidarError(f"angle step {step_deg} deg is not a positive multiple of 0.125")
        self.seed = seed
        self.host = host
        self._req_port = port
        self._load_simulator = load_simulator
        self._external = simulator is not None
        self._sim = simulator if simulator is not None else load_simulator(scenario, seed)
        self.scenario = self._sim.name if simulator is not None else scenario
        self._scan_source = scan_source
        # Read once: an external simulator may be stepped by another thread from now on.
        self._sim_angles = np.asarray(self._sim.angles, dtype=np.float64)
        self._range_max = float(self._sim.range_max)
        self.flash_motor_hz = int(motor_hz)
        self.flash_step_ticks = int(round(ticks))
        self.sensor_id = sensor_id
        self.enforce_limits = enforce_limits
        step = self.flash_step_ticks
        if sectors is None:
            sectors = [(0.0, (P.TICKS_PER_TURN - step) / 16.0)]
        self.sectors = [(float(a), float(b)) for a, b in sectors]
        # Device state (kept across connections).
        self.sensor_mode = P.SensorMode.IDLE
        self.motor_mode = P.MotorMode.OK
        self.motor_hz = 0  # motor stopped in IDLE
        self.signal = 0
        self.streaming = False
        self.stream_format = P.FORMAT_RANGE
        self.stream_remaining = 0  # 0: stream forever
        self.profile_count = 0
        self.profile_sent = 0
        self._clock0 = time.monotonic()
        self._clock_offset = clock_start_ms
        # Records for tests.
        self.requests: list[tuple[int, int]] = []
        self.sent_counts: list[int] = []
        self.partial_counts: list[int] = []
        self.corrupt_counts: list[int] = []
        self.garbage_sent = 0
        self.connections = 0
        self.flash_writes = 0
        self._serial = 0  # profiles made, emulator-wide (fault scheduling)
        self._faults: list[_Fault] = []
        self._reject = 0
        self._lock = threading.RLock()
        self._server: socket.socket | None = None
        self._accept_thread: threading.Thread | None = None
        self._conn: socket.socket | None = None
        self._conn_thread: threading.Thread | None = None
        self._conn_gen = 0
        self._running = threading.Event()
        self._index_cache: dict = {}

    # -- lifecycle -------------------------------------------------------------------------

    @property
    def port(self) -> int:
        if self._server is None:
            raise P.LidarError("emulator not started")
        return self._server.getsockname()[1]

    def start(self) -> LdOemEmulator:
        """Listens on ``host:port`` and starts serving; raises LidarError if it cannot listen."""
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            srv.bind((self.host, self._req_port))
            srv.listen(4)
        except OSError as e:
            srv.close()
            # The OSError alone says "Address already in use" without saying which address.
            raise P.LidarError(
                f"lidar emulator: cannot listen on {self.host}:{self._req_port}: {e.strerror or e}"
            ) from e
        srv.settimeout(0.1)
        self._server = srv
        self._running.set()
        self._accept_thread = threading.Thread(target=self._accept_loop, name="ldoem-accept", daemon=True)
        self._accept_thread.start()
        log.info("LD-OEM emulator on %s:%d (scenario %s)", self.host, self.port, self.scenario)
        return self

    def stop(self) -> None:
        self._running.clear()
        with self._lock:
            self._conn_gen += 1
            conn, self._conn = self._conn, None
        if conn is not None:
            _close(conn)
        if self._accept_thread is not None:
            self._accept_thread.join(2.0)
        if self._conn_thread is not None:
            self._conn_thread.join(2.0)
        if self._server is not None:
            self._server.close()

    def __enter__(self) -> LdOemEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- fault hooks -----------------------------------------------------------------------

    def _at(self, after_profiles: int) -> int:
        if after_profiles < 0:
            raise ValueError("after_profiles must be >= 0")
        return self._serial + after_profiles

    def drop_after(self, profiles: int = 0, *, mid_frame: bool = False, fraction: float = 0.5) -> None:
        """Closes the connection after ``profiles`` more profiles; with ``mid_frame``, after
        sending the first ``fraction`` of the next profile's frame."""
        with self._lock:
            self._faults.append(_Fault("drop", self._at(profiles), mid_frame, fraction))

    def stall_after(
        self, profiles: int = 0, seconds: float = 1.0, *, mid_frame: bool = False, fraction: float = 0.5
    ) -> None:
        """Sends nothing (and answers nothing) for ``seconds`` after ``profiles`` more
        profiles, connection kept open; with ``mid_frame``, stalls inside the next frame."""
        with self._lock:
            self._faults.append(_Fault("stall", self._at(profiles), mid_frame, fraction, seconds=seconds))

    def garbage_after(self, profiles: int = 0, data: bytes | int = 64) -> None:
        """Writes garbage (bytes, or that many bytes without 0x02) before the profile after
        ``profiles`` more profiles."""
        if isinstance(data, int):
            rng = np.random.default_rng(self._serial + len(self._faults))
            raw = rng.integers(0, 256, size=data, dtype=np.uint8)
            raw[raw == 0x02] = 0x03
            data = raw.tobytes()
        with self._lock:
            self._faults.append(_Fault("garbage", self._at(profiles), data=bytes(data)))

    def corrupt_after(self, profiles: int = 0, count: int = 1, *, what: str = "checksum") -> None:
        """Corrupts the next ``count`` profile frames after ``profiles`` more profiles:
        ``what`` = "checksum" (flip the checksum) or "payload" (flip a payload byte)."""
        if what not in ("checksum", "payload"):
            raise ValueError("what must be 'checksum' or 'payload'")
        with self._lock:
            self._faults.append(_Fault("corrupt", self._at(profiles), count=count, what=what))

    def reject_connections(self, n: int) -> None:
        """Accepts and at once closes the next ``n`` connections (a device not ready)."""
        with self._lock:
            self._reject += n

    def clear_faults(self) -> None:
        with self._lock:
            self._faults.clear()
            self._reject = 0

    @property
    def pending_faults(self) -> int:
        with self._lock:
            return len(self._faults)

    # -- server ----------------------------------------------------------------------------

    def _accept_loop(self) -> None:
        assert self._server is not None
        while self._running.is_set():
            try:
                conn, addr = self._server.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                break
            with self._lock:
                self.connections += 1
                if self._reject > 0:
                    self._reject -= 1
                    log.info("emulator: rejecting connection from %s", addr)
                    _close(conn)
                    continue
                # A single-client device: the new connection replaces the old one.
                self._conn_gen += 1
                gen = self._conn_gen
                old, self._conn = self._conn, conn
                self.streaming = False
            if old is not None:
                _close(old)
            if self._conn_thread is not None:
                self._conn_thread.join(1.0)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            t = threading.Thread(target=self._serve, args=(conn, gen), name="ldoem-conn", daemon=True)
            self._conn_thread = t
            t.start()

    def _alive(self, gen: int) -> bool:
        return self._running.is_set() and gen == self._conn_gen

    def _serve(self, conn: socket.socket, gen: int) -> None:
        decoder = P.FrameDecoder()
        next_due = time.monotonic()
        try:
            while self._alive(gen):
                now = time.monotonic()
                if self.streaming:
                    wait = max(0.0, next_due - now)
                else:
                    wait = 0.05
                r, _, _ = select.select([conn], [], [], min(wait, 0.05))
                if r:
                    data = conn.recv(65536)
                    if not data:
                        break
                    for frame in decoder.feed(data):
                        reply = self._handle(frame.payload)
                        if reply is not None:
                            conn.sendall(P.encode_frame(reply))
                        if self.streaming and self.profile_sent == 0:
                            next_due = time.monotonic()
                if not self._alive(gen):
                    break
                now = time.monotonic()
                if self.streaming and now >= next_due:
                    self._send_profile(conn, gen)
                    period = 1.0 / max(self.motor_hz, 1)
                    next_due += period
                    if next_due < now - period:
                        next_due = now + period  # fell behind: the device does not queue
                    if self.stream_remaining:
                        self.stream_remaining -= 1
                        if self.stream_remaining == 0:
                            self.streaming = False
        except _Superseded:
            pass
        except OSError as e:
            log.info("emulator: connection ended: %s", e)
        finally:
            with self._lock:
                if self._conn is conn:
                    self._conn = None
                    self.streaming = False
            _close(conn)

    def _stall(self, seconds: float, gen: int) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if not self._alive(gen):
                raise _Superseded
            time.sleep(0.01)

    def _send_profile(self, conn: socket.socket, gen: int) -> None:
        profile = self._make_profile()
        if profile is None:  # the scan source had nothing: nothing sent this turn
            return
        frame = P.encode_frame(profile)
        count = self.profile_count & 0xFFFF
        serial = self._serial
        self._serial += 1
        with self._lock:
            due = [f for f in self._faults if f.at <= serial]
            for f in due:
                if f.kind != "corrupt" or f.count <= 1:
                    self._faults.remove(f)
        corrupt = False
        for f in due:
            if f.kind == "garbage":
                conn.sendall(f.data)
                self.garbage_sent += len(f.data)
            elif f.kind == "corrupt":
                corrupt = True
                if f.count > 1:
                    f.count -= 1
                if f.what == "checksum":
                    frame = frame[:-1] + bytes((frame[-1] ^ 0x5A,))
                else:
                    i = 8 + (len(frame) - 9) // 2
                    frame = frame[:i] + bytes((frame[i] ^ 0x01,)) + frame[i + 1 :]
        for f in due:
            if f.kind in ("drop", "stall") and f.mid_frame:
                cut = max(1, min(len(frame) - 1, int(len(frame) * f.fraction)))
                conn.sendall(frame[:cut])
                self.partial_counts.append(count)
                if f.kind == "drop":
                    log.info("emulator: dropping the connection mid-frame (profile %d)", count)
                    self._drop(conn)
                    raise _Superseded
                log.info("emulator: stalling %.2f s mid-frame (profile %d)", f.seconds, count)
                self._stall(f.seconds, gen)
                conn.sendall(frame[cut:])
                return
            if f.kind == "drop":
                log.info("emulator: dropping the connection (before profile %d)", count)
                self._drop(conn)
                raise _Superseded
            if f.kind == "stall":
                log.info("emulator: stalling %.2f s (before profile %d)", f.seconds, count)
                self._stall(f.seconds, gen)
        conn.sendall(frame)
        (self.corrupt_counts if corrupt else self.sent_counts).append(count)

    def _drop(self, conn: socket.socket) -> None:
        with self._lock:
            if self._conn is conn:
                self._conn = None
            self.streaming = False
        try:
            conn.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        _close(conn)

    # -- device ----------------------------------------------------------------------------

    def clock_ms(self) -> int:
        return int((time.monotonic() - self._clock0) * 1000.0 + self._clock_offset) & 0xFFFF

    def status_byte(self) -> int:
        return (int(self.motor_mode) << 4) | int(self.sensor_mode)

    def _status_reply(self, code: int, sub: int, ret: int | None = None) -> bytes:
        out = bytes((code | 0x80, sub, 0, 0, 0, self.status_byte()))
        if ret is not None:
            out += P.words(ret)
        return out

    @staticmethod
    def _error(code: int, sub: int, err: int) -> bytes:
        return bytes((code | 0x80, sub)) + P.words(ERROR_REPLY_MARK, err)

    def _handle(self, p: bytes) -> bytes | None:
        code, sub = p[0], p[1]
        self.requests.append((code, sub))
        args = [int.from_bytes(p[i : i + 2], "big") for i in range(2, len(p) - 1, 2)]
        mode = self.sensor_mode
        S = P.SensorMode
        if code == P.STATUS_SERVICE:
            if sub == 0x01:
                item = args[0] if args else 0
                text = IDENTITY.get(item)
                if text is None:
                    return self._error(code, sub, ERR_BAD_PARAMETER)
                return bytes((0x81, 0x01)) + text.encode("ascii") + b"\0"
            if sub == 0x02:
                return self._status_reply(code, sub)
            if sub == 0x04:
                return bytes((0x81, 0x04)) + P.words(self.signal)
            if sub == 0x05:
                self.signal = (args[0] if args else 0) & 0xFF
                return bytes((0x81, 0x05)) + P.words(self.signal)
            return self._error(code, sub, ERR_UNKNOWN_SUBCODE)
        if code == P.CONFIG_SERVICE:
            if sub == 0x02:
                key = args[0] if args else -1
                if key == P.CONFIG_KEY_GLOBAL:
                    return bytes((0x82, 0x02)) + P.words(
                        key, self.sensor_id, self.flash_motor_hz, self.flash_step_ticks
                    )
                if key == P.CONFIG_KEY_ETHERNET:
                    return bytes((0x82, 0x02)) + P.words(
                        key, 192, 168, 1, 10, 255, 255, 255, 0, 192, 168, 1, 1, 0, 49152
                    )
                return self._error(code, sub, ERR_BAD_PARAMETER)
            if sub == 0x01:
                # SET_CONFIGURATION (flash). Global key only, in IDLE.
                if mode != S.IDLE:
                    return self._error(code, sub, ERR_WRONG_MODE)
                if len(args) < 4 or args[0] != P.CONFIG_KEY_GLOBAL:
                    return self._error(code, sub, ERR_NOT_SUPPORTED)
                sid, hz, ticks = args[1], args[2], args[3]
                if not 5 <= hz <= 20 or ticks < 2 or ticks % 2 or P.TICKS_PER_TURN % ticks:
                    return self._error(code, sub, ERR_BAD_PARAMETER)
                self.sensor_id, self.flash_motor_hz, self.flash_step_ticks = sid, hz, ticks
                self.flash_writes += 1
                return bytes((0x82, 0x01)) + P.words(P.CONFIG_KEY_GLOBAL)
            if sub in (0x03, 0x04):
                if mode == S.MEASURE:
                    return self._error(code, sub, ERR_WRONG_MODE)
                v = args[0] if args else 0
                now = self.clock_ms()
                if sub == 0x03:
                    self._clock_offset += (v - now) & 0xFFFF
                else:
                    self._clock_offset += v - 65536 if v >= 32768 else v
                return bytes((0x82, sub)) + P.words(self.clock_ms())
            if sub == 0x05:
                return bytes((0x82, 0x05)) + P.words(self.clock_ms())
            if sub == 0x0B:
                sector = args[0] if args else 0
                if sector >= P.MAX_SECTORS:
                    return self._error(code, sub, ERR_BAD_PARAMETER)
                func, stop = self._sector_table()[sector]
                return bytes((0x82, 0x0B)) + P.words(sector, func, stop)
            if sub in (0x09, 0x0A):
                return self._error(code, sub, ERR_NOT_SUPPORTED)
            return self._error(code, sub, ERR_UNKNOWN_SUBCODE)
        if code == P.MEASURE_SERVICE:
            if sub == 0x01:
                if mode != S.MEASURE or self.streaming:
                    return self._error(code, sub, ERR_WRONG_MODE)
                if len(args) < 2:
                    return self._error(code, sub, ERR_BAD_PARAMETER)
                n, fmt = args[0], args[1]
                if fmt & P.UNDEFINED_FORMAT_BITS:
                    return self._error(code, sub, ERR_BAD_PARAMETER)
                self.stream_format = fmt
                self.stream_remaining = n
                self.streaming = True
                self.profile_sent = 0
                return bytes((0x83, 0x01)) + P.words(fmt)
            if sub == 0x02:
                if mode != S.MEASURE:
                    return self._error(code, sub, ERR_WRONG_MODE)
                self.streaming = False
                return self._status_reply(code, sub)
            return self._error(code, sub, ERR_UNKNOWN_SUBCODE)
        if code == P.WORK_SERVICE:
            if sub == 0x01:
                self.streaming = False
                self.sensor_mode = S.IDLE
                self.motor_hz = 0
                return bytes((0x84, 0x01)) + P.words(args[0] if args else 0)
            if sub == 0x02:  # TRANS_IDLE
                if mode == S.MEASURE:
                    return self._status_reply(code, sub, TRANS_INVALID)
                self.sensor_mode = S.IDLE
                self.motor_hz = 0
                return self._status_reply(code, sub, 0)
            if sub == 0x03:  # TRANS_ROTATE
                if self.streaming:
                    return self._status_reply(code, sub, TRANS_INVALID)
                speed = args[0] if args else 0
                hz = self.flash_motor_hz if speed == 0 else speed
                if not 5 <= hz <= 20:
                    return self._status_reply(code, sub, TRANS_BAD_SPEED)
                self.motor_hz = hz
                self.sensor_mode = S.ROTATE
                return self._status_reply(code, sub, 0)
            if sub == 0x04:  # TRANS_MEASURE
                if mode == S.MEASURE:
                    return self._status_reply(code, sub, 0)
                if mode != S.ROTATE:
                    return self._status_reply(code, sub, TRANS_INVALID)
                err = self._check_measure()
                if err:
                    return self._status_reply(code, sub, err)
                self.sensor_mode = S.MEASURE
                return self._status_reply(code, sub, 0)
            return self._error(code, sub, ERR_UNKNOWN_SUBCODE)
        return self._error(code, sub, ERR_UNKNOWN_SERVICE)

    def _check_measure(self) -> int:
        """TRANS_MEASURE return code for the current speed, step and sectors."""
        step = self.flash_step_ticks
        if not self.sectors or len(self.sectors) > 4:
            return 3
        area_ticks = 0
        last_stop = -1
        for a, b in self.sectors:
            ta, tb = a * 16, b * 16
            if abs(ta - round(ta)) > 1e-9 or abs(tb - round(tb)) > 1e-9:
                return 4
            ta, tb = round(ta), round(tb)
            # A stop of 360 degrees is allowed: 0..360 at 0.125 is the device's 2,881 points.
            if not 0 <= ta <= tb <= P.TICKS_PER_TURN or ta <= last_stop:
                return 3
            if ta % step or tb % step:
                return 4
            if (tb - ta) // step + 1 > P.MAX_POINTS_PER_SECTOR:
                return 3
            last_stop = tb
            area_ticks += tb - ta + step
        if self.enforce_limits:
            area_ticks = min(area_ticks, P.TICKS_PER_TURN)
            peak = 360.0 * self.motor_hz / (step / 16.0)
            if peak > PEAK_PULSE_HZ + 1e-6:
                return 1
            if peak * area_ticks / P.TICKS_PER_TURN > MEAN_PULSE_HZ + 1e-6:
                return 2
        return 0

    def _sector_table(self) -> list[tuple[int, int]]:
        """GET_FUNCTION per sector 0..7: (function, stop angle ticks); contiguous sectors."""
        step = self.flash_step_ticks
        table: list[tuple[int, int]] = []
        pos = 0
        for a, b in self.sectors:
            ta, tb = int(round(a * 16)), int(round(b * 16))
            if ta > pos:
                table.append((P.SECTOR_NO_MEASUREMENT, ta - step))
            table.append((P.SECTOR_NORMAL_MEASUREMENT, tb))
            pos = tb + step
        if pos < P.TICKS_PER_TURN:
            table.append((P.SECTOR_NO_MEASUREMENT, P.TICKS_PER_TURN - step))
        table = table[: P.MAX_SECTORS]
        table += [(P.SECTOR_NOT_INITIALISED, 0)] * (P.MAX_SECTORS - len(table))
        return table

    def _beam_index(self, ta: int, tb: int, step: int) -> np.ndarray:
        key = (ta, tb, step)
        idx = self._index_cache.get(key)
        if idx is None:
            deg = (ta + step * np.arange((tb - ta) // step + 1)) / 16.0
            phi = np.radians(deg)
            phi = (phi + math.pi) % (2 * math.pi) - math.pi
            a0 = self._sim_angles[0]
            n = self._sim_angles.size
            sim_step = (self._sim_angles[-1] - a0) / max(n - 1, 1)
            idx = np.rint((phi - a0) / sim_step).astype(np.int64)
            full = abs(sim_step * n - 2 * math.pi) < 1e-6
            idx = idx % n if full else np.clip(idx, 0, n - 1)
            self._index_cache[key] = idx
        return idx

    def _next_sim_scan(self):
        if self._scan_source is not None:
            return self._scan_source()
        if self._external:
            return self._sim.step()
        s = self._sim.next_scan()
        if s is None:
            self._sim = self._load_simulator(self.scenario, self.seed)
            s = self._sim.next_scan()
        return s

    def _make_profile(self) -> bytes | None:
        s = self._next_sim_scan()
        if s is None:
            return None
        r = np.asarray(s.ranges, dtype=np.float64)
        labels = np.asarray(s.labels)
        rmax = self._range_max
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(r) | (r <= 0) | (r >= rmax) | (labels == -2)
        raw = np.clip(np.rint(np.where(bad, 0.0, r) * 256.0), 0, 65535).astype(np.uint16)
        raw[bad] = 0
        raw[~bad & (raw == 0)] = 1
        step = self.flash_step_ticks
        hz = max(self.motor_hz, 1)
        t_turn_ms = 1000.0 / hz
        now = self.clock_ms()
        table = self._sector_table()
        measuring = [k for k, (f, _) in enumerate(table) if f == P.SECTOR_NORMAL_MEASUREMENT]
        sectors = []
        for i, (a, b) in enumerate(self.sectors):
            ta, tb = int(round(a * 16)), int(round(b * 16))
            idx = self._beam_index(ta, tb, step)
            t0 = now + ta / P.TICKS_PER_TURN * t_turn_ms
            t1 = now + tb / P.TICKS_PER_TURN * t_turn_ms
            number = measuring[i] if i < len(measuring) else i
            sectors.append(
                {
                    "number": number,
                    "step_ticks": step,
                    "t_start_ms": int(t0) & 0xFFFF,
                    "start_ticks": ta,
                    "distances": raw[idx],
                    "directions": ta + step * np.arange(idx.size),
                    "echoes": np.where(raw[idx] > 0, 200, 0),
                    "t_end_ms": int(t1) & 0xFFFF,
                    "end_ticks": tb,
                }
            )
        self.profile_count = (self.profile_count + 1) & 0xFFFF
        self.profile_sent += 1
        return P.encode_profile(
            sectors,
            format=self.stream_format,
            profile_sent=self.profile_sent,
            profile_count=self.profile_count,
            layer=0,
            status=self.status_byte(),
        )


def _close(s: socket.socket) -> None:
    try:
        s.close()
    except OSError:
        pass
