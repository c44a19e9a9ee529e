"""The robot's end of the LoRa command link (reference implementation; the simulator's robot).

:class:`RobotEndpoint` reads frames from its serial port, rejects every frame whose CRC, tag or
counter does not check (counting them by reason), executes the commands, answers them, and stops
by itself when it has heard nothing valid for ``watchdog_s`` seconds::

    endpoint = RobotEndpoint(serial.serial_for_url("lorasim://test?side=robot"), key,
                             watchdog_s=1.0)
    # each simulation tick:
    endpoint.poll(now)
    vx, vy, omega = endpoint.velocity_for(pose, now)   # body frame; waypoints followed here

Velocities are in the robot's body frame (x forward, y left, omega counter-clockwise);
waypoints and the pose in the frame the robot's pose is given in (:meth:`update_state` or
:meth:`velocity_for`).

What feeds the watchdog: an authentic frame with a *fresh* counter. A retry (same counter) is
acknowledged again but neither executed nor counted as "heard" (else an eavesdropper replaying
the last heartbeat could keep a robot going whose host is gone).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from dynslam.robot.airtime import DutyCycleBudget, DutyCycleExceeded, lora_airtime_s
from dynslam.robot.frames import (
    Ack,
    AckResult,
    Counter,
    Deframer,
    Frame,
    FrameError,
    Heartbeat,
    Message,
    Mode,
    ReplayGuard,
    Status,
    StatusRequest,
    Stop,
    Velocity,
    Waypoints,
    decode_frame,
    encode_frame,
)
from dynslam.robot.polling import Poller

__all__ = ["RobotEndpoint", "RobotStats", "Twist"]


class Twist(NamedTuple):
    """A holonomic velocity in the body frame: vx forward, vy left (m/s), omega CCW (rad/s)."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0


ZERO = Twist()


def _reasons() -> dict[str, int]:
    return {"crc": 0, "mac": 0, "replay": 0, "malformed": 0}


@dataclass
class RobotStats:
    received: int = 0  #: authentic frames with a fresh counter
    executed: int = 0  #: commands executed (velocity, waypoints, stop)
    duplicates: int = 0  #: retries acknowledged again, not executed
    heartbeats: int = 0
    refused: int = 0  #: authentic commands answered with AckResult.REFUSED
    rejected: dict[str, int] = field(default_factory=_reasons)  #: by crc, mac, replay, malformed
    watchdog_trips: int = 0
    replies: int = 0
    replies_refused_by_budget: int = 0
    airtime_s: float = 0.0


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class RobotEndpoint:
    """The robot's end of the link. ``port``: a pyserial port (or anything with ``in_waiting``,
    ``read`` and ``write``); ``key``: the shared key; ``on_command(message)`` is called for every
    command executed (:class:`Velocity`, :class:`Waypoints`, :class:`Stop`) and
    ``on_watchdog()`` when the watchdog stops the robot; ``clock`` gives seconds.

    ``rx_state_path``: a file keeping the highest host counter accepted, so that frames recorded
    before a restart cannot be replayed after it; ``counter``: this end's frame counter (give a
    :class:`~dynslam.robot.frames.FileCounter` on a real robot). ``budget``: a duty-cycle budget
    for the replies (none by default: the host accounts its own).

    Waypoint following (:meth:`velocity_for`): at most ``max_speed`` m/s and ``max_accel``
    m/s², decelerating to stop at the last point; ``max_omega`` rad/s; a point is reached within
    ``position_tolerance`` m (and ``heading_tolerance`` rad when it has a heading).
    """

    def __init__(self, port: Any, key: bytes, watchdog_s: float = 2.0,
                 on_command: Callable[[Message], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, *,
                 on_watchdog: Callable[[], None] | None = None, counter: Counter | None = None,
                 rx_state_path: str | os.PathLike[str] | None = None,
                 budget: DutyCycleBudget | None = None, sf: int = 7, bw_hz: float = 125_000.0,
                 cr: int = 5, preamble: int = 8, max_speed: float = 0.5,
                 max_accel: float = 0.5, max_omega: float = 1.0,
                 position_tolerance: float = 0.05, heading_tolerance: float = 0.05) -> None:
        if watchdog_s <= 0:
            raise ValueError(f"watchdog_s must be positive, not {watchdog_s}")
        self.port = port
        self._key = bytes(key)
        self.watchdog_s = float(watchdog_s)
        self.on_command = on_command
        self.on_watchdog = on_watchdog
        self.clock = clock
        self.counter = counter or Counter()
        self.budget = budget
        self._radio = (sf, bw_hz, cr, preamble)
        self.max_speed, self.max_accel, self.max_omega = max_speed, max_accel, max_omega
        self.position_tolerance, self.heading_tolerance = position_tolerance, heading_tolerance
        self._rx_path = Path(rx_state_path) if rx_state_path is not None else None
        last = 0
        if self._rx_path is not None and self._rx_path.exists():
            last = int(self._rx_path.read_text(encoding="ascii").strip() or 0)
        self.guard = ReplayGuard(last)
        self._deframer = Deframer()
        self._lock = threading.RLock()
        self.stats = RobotStats()
        #: What the robot does (see :class:`~dynslam.robot.frames.Mode`).
        self.mode = Mode.IDLE
        #: The commanded velocity in the body frame (zero unless in velocity mode).
        self.setpoint = ZERO
        self.watchdog_stopped = False
        self.last_heard = clock()
        self.last_command = (0, 0)  # (counter, type)
        self._last_result: dict[int, AckResult] = {}
        self.pose = (0.0, 0.0, 0.0)
        self.velocity: Twist | None = None  # measured, from update_state
        self.battery_pct: int | None = None
        self.path: list[tuple[float, float, float | None]] = []
        self.path_index = 0
        self.path_id: int | None = None
        self._next_chunk = 0
        self.path_complete = False
        self._out_world = (0.0, 0.0)
        self._out_time: float | None = None
        self._poller = Poller(self.poll, "lora-robot")

    # -- the state the simulation or the robot's firmware gives ---------------------------------

    def update_state(self, pose: tuple[float, float, float] | None = None,
                     velocity: tuple[float, float, float] | None = None,
                     battery_pct: int | None = None) -> None:
        """The robot's pose (x, y, theta), measured body velocity and battery, for status."""
        with self._lock:
            if pose is not None:
                self.pose = (float(pose[0]), float(pose[1]), float(pose[2]))
            if velocity is not None:
                self.velocity = Twist(*map(float, velocity))
            if battery_pct is not None:
                self.battery_pct = int(battery_pct)

    @property
    def moving(self) -> bool:
        """Whether the robot has something to do that the watchdog guards."""
        return (self.mode == Mode.VELOCITY and self.setpoint != ZERO) or \
            self.mode == Mode.WAYPOINTS

    # -- the loop --------------------------------------------------------------------------------

    def poll(self, now: float | None = None) -> list[Message]:
        """Read what the port holds, handle every frame, check the watchdog. Returns the
        commands executed."""
        with self._lock:
            now = self.clock() if now is None else now
            executed: list[Message] = []
            n = self.port.in_waiting
            data = self.port.read(n) if n else b""
            for item in self._deframer.feed(data) if data else []:
                if isinstance(item, FrameError):
                    self.stats.rejected[item.category] += 1
                    continue
                try:
                    frame = decode_frame(item, self._key, expect_from_robot=False)
                    msg = self._handle(frame, now)
                except FrameError as exc:
                    self.stats.rejected[exc.category] += 1
                    continue
                if msg is not None:
                    executed.append(msg)
            self._check_watchdog(now)
            return executed

    def _check_watchdog(self, now: float) -> None:
        if self.moving and now - self.last_heard > self.watchdog_s:
            self.setpoint = ZERO
            self.mode = Mode.WATCHDOG_STOP
            self.watchdog_stopped = True
            self.path = []
            self.path_index = 0
            self._out_world = (0.0, 0.0)
            self.stats.watchdog_trips += 1
            if self.on_watchdog is not None:
                self.on_watchdog()

    def _handle(self, frame: Frame, now: float) -> Message | None:
        kind = self.guard.check(frame)  # raises FrameError("replay")
        msg = frame.message
        if kind == "duplicate":
            self.stats.duplicates += 1
            if isinstance(msg, StatusRequest):
                self._reply(self._status(frame.counter), now)
            elif not isinstance(msg, Heartbeat):
                self._reply(Ack(frame.counter, AckResult.DUPLICATE
                                if self._last_result.get(frame.counter) != AckResult.REFUSED
                                else AckResult.REFUSED), now)
            return None
        self.stats.received += 1
        self.last_heard = now
        if self._rx_path is not None:
            self._store_rx(frame.counter)
        if isinstance(msg, Heartbeat):
            self.stats.heartbeats += 1
            if self.mode == Mode.WATCHDOG_STOP:
                self._reply(self._status(frame.counter), now)
            return None
        if isinstance(msg, StatusRequest):
            self._reply(self._status(frame.counter), now)
            return None
        result = self._execute(msg, now)
        self._last_result = {frame.counter: result}
        if result == AckResult.OK:
            self.last_command = (frame.counter, msg.TYPE)
            self.stats.executed += 1
        else:
            self.stats.refused += 1
        self._reply(Ack(frame.counter, result), now)
        if result == AckResult.OK:
            if self.on_command is not None:
                self.on_command(msg)
            return msg
        return None

    def _execute(self, msg: Message, now: float) -> AckResult:
        if isinstance(msg, Velocity):
            self.mode = Mode.VELOCITY
            self.setpoint = Twist(msg.vx, msg.vy, msg.omega)
            self._clear_path()
        elif isinstance(msg, Stop):
            self.mode = Mode.STOPPED
            self.setpoint = ZERO
            self._clear_path()
            self._out_world = (0.0, 0.0)
        elif isinstance(msg, Waypoints):
            if msg.chunk == 0:
                self._clear_path()
                self.path_id = msg.path_id
            elif msg.path_id != self.path_id or msg.chunk != self._next_chunk or \
                    self.path_complete:
                return AckResult.REFUSED
            self.path.extend(msg.points)
            self._next_chunk = msg.chunk + 1
            self.path_complete = msg.last
            self.mode = Mode.WAYPOINTS
            self.setpoint = ZERO
        else:  # an Ack or Status cannot get here (direction checked), nor anything else
            return AckResult.REFUSED
        self.watchdog_stopped = False
        return AckResult.OK

    def _clear_path(self) -> None:
        self.path = []
        self.path_index = 0
        self.path_id = None
        self._next_chunk = 0
        self.path_complete = False

    def _store_rx(self, counter: int) -> None:
        assert self._rx_path is not None
        tmp = self._rx_path.with_name(self._rx_path.name + ".tmp")
        with open(tmp, "w", encoding="ascii") as fh:
            fh.write(f"{counter}\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self._rx_path)

    def _status(self, in_reply_to: int) -> Status:
        v = self.velocity if self.velocity is not None else self._current_body_velocity()
        return Status(in_reply_to, self.pose[0], self.pose[1], self.pose[2], v.vx, v.vy, v.omega,
                      self.mode, self.battery_pct, self.last_command[0], self.last_command[1],
                      self.watchdog_stopped, max(len(self.path) - self.path_index, 0))

    def _current_body_velocity(self) -> Twist:
        if self.mode == Mode.VELOCITY:
            return self.setpoint
        if self.mode == Mode.WAYPOINTS:
            c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
            wx, wy = self._out_world
            return Twist(c * wx + s * wy, -s * wx + c * wy, 0.0)
        return ZERO

    def _reply(self, msg: Message, now: float) -> None:
        data = encode_frame(msg, self.counter.next(), self._key)
        air = lora_airtime_s(len(data), *self._radio)
        if self.budget is not None:
            try:
                self.budget.charge(air, now)
            except DutyCycleExceeded:
                self.stats.replies_refused_by_budget += 1
                return
        self.port.write(data)
        self.stats.replies += 1
        self.stats.airtime_s += air

    # -- waypoint following ------------------------------------------------------------------------

    def velocity_for(self, pose: tuple[float, float, float], now: float | None = None) -> Twist:
        """The body-frame velocity to drive now, given the robot's pose (x, y, theta): the
        setpoint in velocity mode, the waypoint follower's output in waypoint mode, zero
        otherwise. Also records ``pose`` for status replies and checks the watchdog."""
        with self._lock:
            now = self.clock() if now is None else now
            self.pose = (float(pose[0]), float(pose[1]), float(pose[2]))
            self._check_watchdog(now)
            if self.mode == Mode.VELOCITY:
                self._out_time = now
                return self.setpoint
            if self.mode != Mode.WAYPOINTS:
                self._out_world = (0.0, 0.0)
                self._out_time = now
                return ZERO
            return self._follow(now)

    def _follow(self, now: float) -> Twist:
        x, y, th = self.pose
        path = self.path
        dt = 0.0 if self._out_time is None else min(max(now - self._out_time, 0.0), 0.5)
        out_speed = math.hypot(*self._out_world)

        def stop_point(i: int) -> bool:  # the robot halts there: a heading to take, or the end
            return i == len(path) - 1 or path[i][2] is not None

        while self.path_index < len(path):
            wx, wy, wth = path[self.path_index]
            d = math.hypot(wx - x, wy - y)
            heading_ok = wth is None or abs(_wrap(wth - th)) <= self.heading_tolerance
            halted = out_speed <= self.max_accel * max(dt, 1e-3) + 1e-9
            if d <= self.position_tolerance and heading_ok and \
                    (halted or not stop_point(self.path_index)):
                self.path_index += 1
                continue
            break
        if self.path_index >= len(path):
            if self.path_complete:
                self.mode = Mode.IDLE
                self._clear_path()
            self._out_world = (0.0, 0.0)
            self._out_time = now
            return ZERO
        wx, wy, wth = path[self.path_index]
        dx, dy = wx - x, wy - y
        d = math.hypot(dx, dy)
        remaining = d
        px, py = wx, wy
        i = self.path_index
        while not stop_point(i):
            i += 1
            qx, qy, _ = path[i]
            remaining += math.hypot(qx - px, qy - py)
            px, py = qx, qy
        # Decelerate at max_accel to stop halfway into the tolerance of the next stop point.
        speed = min(self.max_speed,
                    math.sqrt(2.0 * self.max_accel * max(remaining - 0.5 * self.position_tolerance,
                                                         0.0)))
        target = (speed * dx / d, speed * dy / d) if d > 1e-9 else (0.0, 0.0)
        ox, oy = self._out_world
        ddx, ddy = target[0] - ox, target[1] - oy
        step = math.hypot(ddx, ddy)
        max_step = self.max_accel * dt
        if step > max_step:
            scale = max_step / step if step > 0 else 0.0
            target = (ox + ddx * scale, oy + ddy * scale)
        self._out_world = target
        self._out_time = now
        omega = 0.0
        if wth is not None:
            omega = max(-self.max_omega, min(self.max_omega, 2.0 * _wrap(wth - th)))
        c, s = math.cos(th), math.sin(th)
        return Twist(c * target[0] + s * target[1], -s * target[0] + c * target[1], omega)

    # -- optional thread ---------------------------------------------------------------------------

    def start(self, interval_s: float = 0.01) -> None:
        """Poll in a background thread (real-time use)."""
        self._poller.start(interval_s)

    def close(self) -> None:
        """Stop the thread (if any). The port stays open: it is the caller's."""
        self._poller.stop()
