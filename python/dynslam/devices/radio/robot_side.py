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

Sessions (:mod:`dynslam.devices.radio.session`, ``docs/command-link-session.md``): the endpoint starts
without one and executes nothing until the host has opened one. It answers each
:class:`~dynslam.devices.radio.frames.JoinRequest` with a :class:`~dynslam.devices.radio.frames.JoinAccept`
carrying a fresh nonce of its own (an *offer*: the old session, if any, stays in force), and
switches to an offered session when the first frame tagged with its key arrives; switching drops
every setpoint and path of the old session (the robot stands until the new host commands it).
A frame it cannot authenticate under its session or an offer is answered with a
:class:`~dynslam.devices.radio.frames.SessionReset` naming it (at most one each
``handshake_reply_interval_s``), which tells a host whose session the robot forgot (it
restarted) to join again. Nothing is kept on disk: after a restart every frame recorded before
it fails its tag.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from dynslam.devices.radio.airtime import DutyCycleBudget, DutyCycleExceeded, lora_airtime_s
from dynslam.devices.radio.frames import (
    HANDSHAKE_TYPES,
    Ack,
    AckResult,
    Counter,
    Deframer,
    Frame,
    FrameError,
    Heartbeat,
    JoinAccept,
    JoinRequest,
    Message,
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
from dynslam.devices.radio.polling import Poller
from dynslam.devices.radio.session import Session, new_nonce
from dynslam.geometry import rotate, wrap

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
    """What the robot's end counted."""

    received: int = 0  #: authentic session frames with a fresh counter
    executed: int = 0  #: commands executed (velocity, waypoints, stop)
    duplicates: int = 0  #: retries acknowledged again, not executed
    heartbeats: int = 0
    refused: int = 0  #: authentic commands answered with AckResult.REFUSED
    rejected: dict[str, int] = field(default_factory=_reasons)  #: by crc, mac, replay, malformed
    watchdog_trips: int = 0
    replies: int = 0
    replies_refused_by_budget: int = 0
    airtime_s: float = 0.0
    sessions: int = 0  #: sessions opened (the host's first frame under an offered key)
    join_requests: int = 0  #: authentic JoinRequests (retries and replays included)
    resets_sent: int = 0  #: SessionReset replies to frames no session authenticates
    #: JoinAccepts and SessionResets not sent because one had just been (see
    #: ``handshake_reply_interval_s``)
    handshake_replies_limited: int = 0


class RobotEndpoint:
    """The robot's end of the link. ``port``: a pyserial port (or anything with ``in_waiting``,
    ``read`` and ``write``); ``key``: the shared key; ``on_command(message)`` is called for every
    command executed (:class:`Velocity`, :class:`Waypoints`, :class:`Stop`) and
    ``on_watchdog()`` when the watchdog stops the robot; ``clock`` gives seconds.

    ``key`` is the long-term key: it tags only the session handshake; commands and replies are
    tagged with the session key (see the module). ``max_offers``: sessions offered and not yet
    taken up that are kept (the oldest is forgotten first: a flood of replayed JoinRequests
    cannot grow memory); ``handshake_reply_interval_s``: the shortest time between two
    JoinAccepts, and between two SessionResets (they answer frames anyone can send or replay, so
    they are rate-limited). ``budget``: a duty-cycle budget for the replies (none by default:
    the host accounts its own).

    Waypoint following (:meth:`velocity_for`): at most ``max_speed`` m/s and ``max_accel``
    m/s², decelerating to stop at the last point; ``max_omega`` rad/s; a point is reached within
    ``position_tolerance`` m (and ``heading_tolerance`` rad when it has a heading).
    """

    def __init__(self, port: Any, key: bytes, watchdog_s: float = 2.0,
                 on_command: Callable[[Message], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, *,
                 on_watchdog: Callable[[], None] | None = None,
                 budget: DutyCycleBudget | None = None, sf: int = 7, bw_hz: float = 125_000.0,
                 cr: int = 5, preamble: int = 8, max_speed: float = 0.5,
                 max_accel: float = 0.5, max_omega: float = 1.0,
                 position_tolerance: float = 0.05, heading_tolerance: float = 0.05,
                 max_offers: int = 4, handshake_reply_interval_s: float = 0.25) -> None:
        if watchdog_s <= 0:
            raise ValueError(f"watchdog_s must be positive, not {watchdog_s}")
        if max_offers < 1:
            raise ValueError(f"max_offers must be at least 1, not {max_offers}")
        self.port = port
        self._key = bytes(key)
        self.watchdog_s = float(watchdog_s)
        self.on_command = on_command
        self.on_watchdog = on_watchdog
        self.clock = clock
        self.budget = budget
        self._radio = (sf, bw_hz, cr, preamble)
        self.max_speed, self.max_accel, self.max_omega = max_speed, max_accel, max_omega
        self.position_tolerance, self.heading_tolerance = position_tolerance, heading_tolerance
        self.max_offers = int(max_offers)
        self.handshake_reply_interval_s = float(handshake_reply_interval_s)
        #: The session in force (None: none yet, nothing is executed).
        self._session: Session | None = None
        #: Sessions offered in JoinAccepts, by host nonce, oldest first.
        self._offers: OrderedDict[bytes, Session] = OrderedDict()
        #: Counter of the frames tagged with the long-term key (informational: see JoinRequest).
        self._handshake_counter = Counter()
        self._last_handshake_reply: dict[int, float] = {}
        self._deframer = Deframer()
        self._lock = threading.RLock()
        self.stats = RobotStats()
        #: What the robot does (see :class:`~dynslam.devices.radio.frames.Mode`).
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
    def session_id(self) -> bytes | None:
        """The public name of the session in force (:func:`~dynslam.devices.radio.session.session_id`),
        ``None`` before the first one."""
        with self._lock:
            return None if self._session is None else self._session.id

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
                    frame = decode_frame(item, self._keys_for, expect_from_robot=False)
                    msg = self._handle(frame, now)
                except FrameError as exc:
                    self.stats.rejected[exc.category] += 1
                    if exc.ref is not None and exc.ref[0] not in HANDSHAKE_TYPES:
                        # A session frame no session of ours authenticates: the host's, if
                        # we forgot its session (a restart); it can tell by the reference.
                        self._handshake_reply(SessionReset(exc.ref[1], exc.ref[2]), now)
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

    def _candidates(self) -> list[Session]:
        """The sessions a host frame may belong to: the one in force, then the offers."""
        first = [] if self._session is None else [self._session]
        return first + list(self._offers.values())

    def _keys_for(self, msg_type: int) -> Sequence[bytes]:
        if msg_type in HANDSHAKE_TYPES:
            return (self._key,)
        return [s.key for s in self._candidates()]

    def _handle(self, frame: Frame, now: float) -> Message | None:
        msg = frame.message
        if isinstance(msg, JoinRequest):
            self._on_join_request(msg, now)
            return None
        session = self._candidates()[frame.key_index]
        if session is not self._session:
            self._begin(session)
        kind = session.guard.check(frame)  # raises FrameError("replay")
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

    def _on_join_request(self, msg: JoinRequest, now: float) -> None:
        self.stats.join_requests += 1
        if self._session is not None and msg.host_nonce == self._session.host_nonce:
            return  # the host has this session already (its request came late, or was replayed)
        offer = self._offers.get(msg.host_nonce)
        if offer is None:
            # A fresh nonce of ours for every new host nonce: a replayed JoinRequest opens a
            # session nobody can use, never an old one.
            offer = Session.derive(self._key, msg.host_nonce, new_nonce())
            self._offers[msg.host_nonce] = offer
            while len(self._offers) > self.max_offers:
                self._offers.popitem(last=False)
        # A retry of the request gets the same nonce again, so the host cannot end up with a
        # key of an offer the robot has replaced.
        self._handshake_reply(JoinAccept(offer.host_nonce, offer.robot_nonce), now)

    def _begin(self, session: Session) -> None:
        """Switch to ``session`` (its key just authenticated a frame of the host's)."""
        self._session = session
        self._offers.clear()
        self.stats.sessions += 1
        # Nothing of the old session's host stands: stop as at power-up.
        self.setpoint = ZERO
        self._clear_path()
        self._out_world = (0.0, 0.0)
        if self.mode in (Mode.VELOCITY, Mode.WAYPOINTS):
            self.mode = Mode.IDLE
        self.last_command = (0, 0)
        self._last_result = {}

    def _handshake_reply(self, msg: JoinAccept | SessionReset, now: float) -> None:
        last = self._last_handshake_reply.get(msg.TYPE)
        if last is not None and now - last < self.handshake_reply_interval_s:
            self.stats.handshake_replies_limited += 1
            return
        self._last_handshake_reply[msg.TYPE] = now
        if isinstance(msg, SessionReset):
            self.stats.resets_sent += 1
        self._send(encode_frame(msg, self._handshake_counter.next(), self._key), now)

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

    def _status(self, in_reply_to: int) -> Status:
        v = self.velocity if self.velocity is not None else self._current_body_velocity()
        return Status(in_reply_to, self.pose[0], self.pose[1], self.pose[2], v.vx, v.vy, v.omega,
                      self.mode, self.battery_pct, self.last_command[0], self.last_command[1],
                      self.watchdog_stopped, max(len(self.path) - self.path_index, 0))

    def _current_body_velocity(self) -> Twist:
        if self.mode == Mode.VELOCITY:
            return self.setpoint
        if self.mode == Mode.WAYPOINTS:
            vx, vy = rotate(-self.pose[2], self._out_world)
            return Twist(float(vx), float(vy), 0.0)
        return ZERO

    def _reply(self, msg: Message, now: float) -> None:
        """Answer in the session in force (only its frames get here)."""
        assert self._session is not None
        self._send(encode_frame(msg, self._session.counter.next(), self._session.key), now)

    def _send(self, data: bytes, now: float) -> None:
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
            heading_ok = wth is None or abs(float(wrap(wth - th))) <= self.heading_tolerance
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
            omega = max(-self.max_omega, min(self.max_omega, 2.0 * float(wrap(wth - th))))
        vx, vy = rotate(-th, target)
        return Twist(float(vx), float(vy), omega)

    # -- optional thread ---------------------------------------------------------------------------

    def start(self, interval_s: float = 0.01) -> None:
        """Poll in a background thread (real-time use)."""
        self._poller.start(interval_s)

    def close(self) -> None:
        """Stop the thread (if any). The port stays open: it is the caller's."""
        self._poller.stop()
