"""The host's end of the LoRa command link.

:class:`CommandLink` sends commands to the robot one at a time (stop-and-wait), each
acknowledged and retried: up to ``retries`` times after a time-out drawn uniformly from
``[t, 2t]``, where ``t`` is twice the round-trip airtime (command plus reply) plus the UART
time of both frames (an E32 adds it; about 0.35 s for a velocity command at SF7). A retry repeats
the frame byte for byte (same counter), so the robot acknowledges it again without executing it
twice.

Setpoints are sent when they change, not streamed: :meth:`send_velocity` with the values the
robot already has (or is being sent) sends nothing and returns ``None``. While the robot is
believed to be moving the link sends a :class:`~dynslam.devices.radio.frames.Heartbeat` whenever it has
sent nothing for ``heartbeat_s`` (keep it at most a third of the robot's watchdog time); it
sends none while the robot is stopped, idle, or in an unknown state (a command that failed): the
robot's watchdog then stops it, which is the safe outcome.

Every transmission is charged to a :class:`~dynslam.devices.radio.airtime.DutyCycleBudget` (10 % of a
sliding hour by default). A command that does not fit raises
:class:`~dynslam.devices.radio.airtime.DutyCycleExceeded` when it is handed over, or fails (its
:class:`Pending` says ``"duty cycle"``) if a retry does not fit; ``budget_exhausted`` is then
set. When a :meth:`stop` does not fit, the link also stops its heartbeats, so the robot stops by
its watchdog.

Sessions (:mod:`dynslam.devices.radio.session`, ``docs/command-link-session.md``): commands go out only
in a session opened with the robot by a handshake, which the link runs by itself as soon as it
is polled, again whenever the robot says it lost the session (a
:class:`~dynslam.devices.radio.frames.SessionReset` naming a frame of the link's current session: the
robot restarted), and after a failed attempt (after a back-off). Commands handed over meanwhile
wait in the queue; a command in flight when the robot reports the reset is sent again in the
new session (the robot did not execute it: it could not authenticate it). A handshake round is
:class:`~dynslam.devices.radio.frames.JoinRequest` (up to ``retries`` retries, same nonce) then a status
request under the new key (up to ``retries`` retries) whose status reply confirms the key; when
a round fails the queued commands fail with the reason, and the next round starts
``join_backoff_s`` later (doubling up to ``join_backoff_max_s``). Nothing is kept on disk: a
restarted host simply opens a new session.

Two ways to drive it: call :meth:`poll` often (every few ms; with an injected ``clock`` for a
simulation, deterministic and faster than real time), or :meth:`start` a background thread and
wait on the :class:`Pending` each send returns.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from dynslam.devices.radio.airtime import DutyCycleBudget, DutyCycleExceeded, lora_airtime_s, uart_time_s
from dynslam.devices.radio.frames import (
    HANDSHAKE_TYPES,
    NONCE_BYTES,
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
    frame_ref,
)
from dynslam.devices.radio.polling import Poller
from dynslam.devices.radio.session import Session, new_nonce
from dynslam.errors import DynslamError

__all__ = ["CommandLink", "LinkError", "LinkStats", "Pending", "LATENCY_SAMPLES"]

#: Latencies :class:`LinkStats` keeps (the latest): a day of commands at 5 Hz would be 432 000.
LATENCY_SAMPLES = 10_000

#: Frame sizes on the wire of the replies, for the time-outs.
_ACK_BYTES = len(encode_frame(Ack(1), 1, b"k" * 16))  # 23
_STATUS_BYTES = len(encode_frame(Status(1, 0, 0, 0, 0, 0, 0, Mode.IDLE, None, 0, 0, False, 0), 1,
                                 b"k" * 16))  # 47
_ACCEPT_BYTES = len(encode_frame(JoinAccept(b"\x01" * NONCE_BYTES, b"\x01" * NONCE_BYTES), 1,
                                 b"k" * 16))  # 50
#: Frames of the current session remembered, so that a SessionReset can be matched to one.
_REFS_KEPT = 16


class LinkError(DynslamError):
    """The link cannot be used (closed)."""


def _reasons() -> dict[str, int]:
    return {"crc": 0, "mac": 0, "replay": 0, "malformed": 0}


@dataclass
class LinkStats:
    """What the host's end counted."""

    commands: int = 0  #: reliable commands handed to the link (coalesced ones count once)
    sent: int = 0  #: frames written: first tries, retries, heartbeats, handshake frames
    retries: int = 0
    acked: int = 0  #: commands acknowledged (including status requests answered)
    failed: int = 0  #: commands given up (no ack after all retries, refused, duty cycle)
    preempted: int = 0  #: commands dropped for a stop (queued, or in flight): not failures
    refused: int = 0  #: of which acknowledged with AckResult.REFUSED
    heartbeats: int = 0
    suppressed: int = 0  #: setpoints not sent because unchanged
    coalesced: int = 0  #: queued velocity setpoints replaced by a newer one
    rejected: dict[str, int] = field(default_factory=_reasons)  #: replies: crc, mac, replay, malformed
    #: authentic replies to nothing in flight (late acks, JoinAccepts for another nonce,
    #: SessionResets for frames not of the current session)
    stale_replies: int = 0
    statuses: int = 0
    #: status replies saying the robot's watchdog stopped it, and session resets while the
    #: robot was believed to move (it restarted, so it dropped its setpoint just the same)
    watchdog_stops_seen: int = 0
    #: First send to ack, per command: the latest LATENCY_SAMPLES of them, so that a link up
    #: for days does not grow without bound.
    latencies_s: deque[float] = field(default_factory=lambda: deque(maxlen=LATENCY_SAMPLES))
    airtime_s: float = 0.0  #: this end's airtime
    budget_refusals: int = 0
    sessions: int = 0  #: sessions opened (confirmed by the robot)
    join_requests: int = 0  #: JoinRequest frames written (retries included)
    confirm_attempts: int = 0  #: status requests written to confirm a session key
    join_failures: int = 0  #: handshake rounds given up
    session_resets: int = 0  #: sessions the robot said it lost (it restarted)


class Pending:
    """A command handed to the link. ``done`` once acknowledged (``ok``) or given up
    (``error`` says why). ``result`` is the :class:`Ack`, or the :class:`Status` answering a
    status request. A queued velocity setpoint replaced by a newer one shares its Pending."""

    def __init__(self, message: Message, now: float) -> None:
        self.message = message
        self.created = now
        self.counter = 0
        #: Frames written for it, in all sessions.
        self.attempts = 0
        #: Of those, in the current session (the retry limit applies per session).
        self.session_attempts = 0
        self.first_sent: float | None = None
        self.deadline = 0.0
        self.frame = b""
        self.ok = False
        self.error: str | None = None
        self.result: Ack | Status | None = None
        self.latency_s: float | None = None
        self._event = threading.Event()

    @property
    def done(self) -> bool:
        """Acknowledged or given up."""
        return self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until done (another thread must be polling: :meth:`CommandLink.start`)."""
        return self._event.wait(timeout)

    def _finish(self, ok: bool, error: str | None = None) -> None:
        self.ok = ok
        self.error = error
        self._event.set()

    def __repr__(self) -> str:
        state = "ok" if self.ok else (self.error or "pending")
        return f"Pending({self.message!r}, counter={self.counter}, attempts={self.attempts}, {state})"


@dataclass
class _Join:
    """One handshake round: JoinRequests (same nonce on retries), then the confirmation."""

    round: int  #: the JoinRequests' counter field
    host_nonce: bytes = b""
    frame: bytes = b""  #: the frame retried: the JoinRequest, then the status request
    requests: int = 0
    confirms: int = 0
    deadline: float = 0.0
    session: Session | None = None  #: derived when the JoinAccept arrived
    confirm_counter: int = 0


class CommandLink:
    """The host's end of the link over ``port`` (a pyserial port: ``serial.serial_for_url(
    "/dev/ttyUSB0", 9600)`` or ``"lorasim://name?side=host"``); ``key`` is the long-term key
    (it tags the session handshake; commands are tagged with the session key).

    ``sf``, ``bw_hz``, ``cr``, ``preamble``: the radio's settings (for the airtime);
    ``baudrate``: the modem's UART speed; ``ack_timeout_s``: override ``t``; ``seed``: of the
    time-out randomisation; ``join_backoff_s`` / ``join_backoff_max_s``: the wait after a
    failed handshake round, doubling from the first to the second.
    """

    def __init__(self, port: Any, key: bytes, *, clock: Callable[[], float] = time.monotonic,
                 retries: int = 3, ack_timeout_s: float | None = None, heartbeat_s: float = 0.6,
                 budget: DutyCycleBudget | None = None,
                 sf: int = 7, bw_hz: float = 125_000.0, cr: int = 5, preamble: int = 8,
                 baudrate: int = 9600, seed: int | None = None, join_backoff_s: float = 1.0,
                 join_backoff_max_s: float = 8.0) -> None:
        self.port = port
        self._key = bytes(key)
        self.clock = clock
        self.retries = int(retries)
        self.ack_timeout_s = ack_timeout_s
        self.heartbeat_s = float(heartbeat_s)
        self.budget = budget if budget is not None else DutyCycleBudget(0.10, 3600.0, clock)
        self.radio = (sf, bw_hz, cr, preamble)
        self.baudrate = baudrate
        self.join_backoff_s = float(join_backoff_s)
        self.join_backoff_max_s = float(join_backoff_max_s)
        self._rng = random.Random(seed)
        #: The session in use (established) or being confirmed (``_join`` set); None: none.
        self._session: Session | None = None
        self._established = False
        self._join: _Join | None = None
        self._join_rounds = Counter()  # the JoinRequests' counter field
        self._failed_rounds = 0  # in a row, for the back-off
        self._next_join_at = -math.inf
        #: (counter, tag) of the frames written in the current session, for SessionResets.
        self._refs: deque[tuple[int, bytes]] = deque(maxlen=_REFS_KEPT)
        self._session_event = threading.Event()
        self._deframer = Deframer()
        self._lock = threading.RLock()
        self._queue: deque[Pending] = deque()
        self._inflight: Pending | None = None
        #: The setpoint last asked for (queued, in flight or acknowledged); None: unknown.
        self._wanted: Message | None = None
        #: Whether the robot is believed to be moving (heartbeats are sent only then).
        self.robot_active = False
        self._silenced = False
        self._last_tx = -1e18
        self._path_id = 0
        self.stats = LinkStats()
        self.robot_status: Status | None = None
        self.budget_exhausted = False
        self._poller = Poller(self.poll, "lora-link")
        self._closed = False

    # -- airtime -----------------------------------------------------------------------------------

    def airtime_s(self, n_bytes: int) -> float:
        """Airtime of a frame of ``n_bytes`` on this link's radio settings."""
        return lora_airtime_s(n_bytes, *self.radio)

    def timeout_base_s(self, message: Message) -> float:
        """``t`` for a message: twice the round-trip airtime plus the UART time of both frames."""
        if self.ack_timeout_s is not None:
            return self.ack_timeout_s
        out = len(encode_frame(message, 1, self._key))
        back = (_STATUS_BYTES if isinstance(message, StatusRequest)
                else _ACCEPT_BYTES if isinstance(message, JoinRequest) else _ACK_BYTES)
        air = self.airtime_s(out) + self.airtime_s(back)
        return 2.0 * air + 2.0 * (uart_time_s(out, self.baudrate) + uart_time_s(back, self.baudrate))

    # -- commands ----------------------------------------------------------------------------------

    def send_velocity(self, vx: float, vy: float, omega: float) -> Pending | None:
        """Set the body-frame velocity (m/s forward, m/s left, rad/s CCW). ``None`` if the robot
        has (or is being sent) these values already (after quantisation to mm/s, mrad/s)."""
        msg = Velocity(vx, vy, omega).quantized()
        with self._lock:
            if msg == self._wanted:
                self.stats.suppressed += 1
                return None
            self._check_budget(msg)
            self._wanted = msg
            for p in self._queue:
                if isinstance(p.message, Velocity):
                    p.message = msg
                    self.stats.coalesced += 1
                    return p
            return self._enqueue(msg)

    def send_waypoints(self, points: Iterable[Sequence[float] | tuple[float, float, float | None]],
                       path_id: int | None = None) -> list[Pending]:
        """Send a path of (x, y) or (x, y, theta) points (world/odometry frame of the robot's
        pose; theta ``None``: any heading), split into as many frames as it needs (9 points a
        frame, 6 with headings). The robot starts on the first chunk; if a chunk fails, the
        rest of the path is dropped."""
        pts = [(float(p[0]), float(p[1]), None if len(p) < 3 or p[2] is None else float(p[2]))
               for p in points]
        has_theta = any(p[2] is not None for p in pts)
        per = Waypoints.max_points(has_theta)
        chunks = [pts[i:i + per] for i in range(0, len(pts), per)] or [[]]
        if len(chunks) > 256:
            raise FrameError(f"a path of {len(pts)} points needs {len(chunks)} chunks; at most "
                             f"256", "range")
        with self._lock:
            if path_id is None:
                self._path_id = (self._path_id + 1) & 0xFFFF
                path_id = self._path_id
            msgs = [Waypoints(path_id, i, i == len(chunks) - 1, tuple(c))
                    for i, c in enumerate(chunks)]
            for m in msgs:
                m.pack()  # range errors now, not in poll()
            self._check_budget(msgs[0])
            self._wanted = msgs[-1]
            return [self._enqueue(m) for m in msgs]

    def stop(self) -> Pending:
        """Stop the robot: pre-empts the command in flight and drops the queue."""
        msg = Stop()
        with self._lock:
            try:
                self._check_budget(msg)
            except DutyCycleExceeded:
                self._silenced = True  # no heartbeats: the robot's watchdog stops it
                raise
            if (self._inflight is not None and isinstance(self._inflight.message, Stop)
                    and not self._queue):
                return self._inflight  # a stop is already on its way
            if (self._inflight is None and len(self._queue) == 1
                    and isinstance(self._queue[0].message, Stop)):
                return self._queue[0]  # one waits for the session already
            now = self.clock()
            # Emptied first: failing a path's chunk drops its other chunks from the queue.
            dropped = list(self._queue)
            self._queue.clear()
            for p in dropped:
                self._fail(p, "superseded by stop", preempted=True)
            if self._inflight is not None and not isinstance(self._inflight.message, Stop):
                self._fail(self._inflight, "pre-empted by stop", preempted=True)
                self._inflight = None
            self._wanted = msg
            return self._enqueue(msg, now)

    def request_status(self) -> Pending:
        """Ask for the robot's :class:`Status`; its ``result`` holds it (also
        :attr:`robot_status`)."""
        msg = StatusRequest()
        with self._lock:
            self._check_budget(msg)
            return self._enqueue(msg)

    def _check_budget(self, msg: Message) -> None:
        if self._closed:
            raise LinkError("the link is closed")
        air = self.airtime_s(len(encode_frame(msg, 1, self._key)))
        now = self.clock()
        if not self.budget.can_send(air, now):
            self.budget_exhausted = True
            self.stats.budget_refusals += 1
            wait = self.budget.retry_after_s(air, now)
            used = self.budget.used_s(now)
            raise DutyCycleExceeded(
                f"duty cycle: sending {type(msg).__name__} ({air * 1e3:.1f} ms on air) would "
                f"exceed {self.budget.fraction:.1%} of {self.budget.window_s:g} s "
                f"({used:.2f} of {self.budget.allowed_s:.2f} s used); fits in {wait:.1f} s",
                airtime_s=air, used_s=used, allowed_s=self.budget.allowed_s, retry_after_s=wait)

    def _enqueue(self, msg: Message, now: float | None = None) -> Pending:
        now = self.clock() if now is None else now
        p = Pending(msg, now)
        self.stats.commands += 1
        if isinstance(msg, Stop):
            self._queue.appendleft(p)
        else:
            self._queue.append(p)
        self._silenced = False
        self._pump(now)
        return p

    # -- the loop ----------------------------------------------------------------------------------

    def poll(self, now: float | None = None) -> None:
        """Read replies, run the session handshake if there is no session, retry or give up on
        the command in flight, send the next one, send a heartbeat if due. Never raises for
        radio trouble (see :attr:`stats`)."""
        with self._lock:
            now = self.clock() if now is None else now
            n = self.port.in_waiting
            data = self.port.read(n) if n else b""
            for item in self._deframer.feed(data) if data else []:
                if isinstance(item, FrameError):
                    self.stats.rejected[item.category] += 1
                    continue
                try:
                    frame = decode_frame(item, self._keys_for, expect_from_robot=True)
                    if frame.message.TYPE not in HANDSHAKE_TYPES:
                        assert self._session is not None  # no key to authenticate it otherwise
                        self._session.guard.check(frame)
                except FrameError as exc:
                    self.stats.rejected[exc.category] += 1
                    continue
                self._on_frame(frame, now)
            if self._closed:
                return
            self._join_tick(now)
            p = self._inflight
            if p is not None and now >= p.deadline:
                if p.session_attempts <= self.retries:
                    self.stats.retries += 1
                    self._transmit(p, now)
                else:
                    self._inflight = None
                    self._fail(p, f"no acknowledgement after {p.attempts} attempts")
            self._pump(now)
            if (self._established and self._inflight is None and not self._queue
                    and self.robot_active and not self._silenced
                    and now - self._last_tx >= self.heartbeat_s):
                self._heartbeat(now)

    def _pump(self, now: float) -> None:
        while self._established and self._inflight is None and self._queue:
            p = self._queue.popleft()
            try:
                p.frame = self._encode(p.message)
            except FrameError as exc:
                self._fail(p, str(exc))
                continue
            p.counter = frame_ref(p.frame)[0]
            p.session_attempts = 0
            self._inflight = p
            self._transmit(p, now)

    def _encode(self, message: Message) -> bytes:
        """A frame of the current session (remembered for SessionResets)."""
        assert self._session is not None
        data = encode_frame(message, self._session.counter.next(), self._session.key)
        self._refs.append(frame_ref(data))
        return data

    def _transmit(self, p: Pending, now: float) -> None:
        if not self._write(p.frame, now):
            if self._inflight is p:
                self._inflight = None
            self._fail(p, "duty cycle")
            return
        p.attempts += 1
        p.session_attempts += 1
        if p.first_sent is None:
            p.first_sent = now
        t = self.timeout_base_s(p.message)
        p.deadline = now + self._rng.uniform(t, 2.0 * t)

    def _write(self, data: bytes, now: float) -> bool:
        air = self.airtime_s(len(data))
        try:
            self.budget.charge(air, now)
        except DutyCycleExceeded:
            self.budget_exhausted = True
            self.stats.budget_refusals += 1
            return False
        self.port.write(data)  # one write() per frame: one E32 packet
        self.stats.sent += 1
        self.stats.airtime_s += air
        self._last_tx = now
        return True

    def _heartbeat(self, now: float) -> None:
        try:
            data = self._encode(Heartbeat())
        except FrameError:
            return
        if self._write(data, now):
            self.stats.heartbeats += 1
        else:
            self._last_tx = now  # try again a heartbeat period later

    def _fail(self, p: Pending, why: str, preempted: bool = False) -> None:
        self._count_dropped(preempted)
        if why == "refused":
            self.stats.refused += 1
        if isinstance(p.message, (Velocity, Waypoints, Stop)):
            # Unknown robot state: no heartbeats (the robot stops by itself if it moves), and
            # the next setpoint is sent even if it equals the last one.
            self._wanted = None
            self.robot_active = False
            if isinstance(p.message, Waypoints):  # drop the rest of the path
                rest = [q for q in self._queue if isinstance(q.message, Waypoints)
                        and q.message.path_id == p.message.path_id]
                for q in rest:
                    self._queue.remove(q)
                    self._count_dropped(preempted)
                    q._finish(False, "an earlier chunk of the path failed")
        p._finish(False, why)

    def _count_dropped(self, preempted: bool) -> None:
        if preempted:
            self.stats.preempted += 1
        else:
            self.stats.failed += 1

    def _complete(self, p: Pending, result: Ack | Status, now: float) -> None:
        self._inflight = None
        p.result = result
        p.latency_s = now - (p.first_sent if p.first_sent is not None else p.created)
        self.stats.acked += 1
        self.stats.latencies_s.append(p.latency_s)
        msg = p.message
        if isinstance(msg, Velocity):
            self.robot_active = (msg.vx, msg.vy, msg.omega) != (0.0, 0.0, 0.0)
        elif isinstance(msg, Waypoints):
            self.robot_active = True
        elif isinstance(msg, Stop):
            self.robot_active = False
        p._finish(True)

    # -- the session ----------------------------------------------------------------------------

    @property
    def session_established(self) -> bool:
        """Whether a session is open (confirmed by the robot): commands go out."""
        with self._lock:
            return self._established

    @property
    def session_id(self) -> bytes | None:
        """The public name of the open session (:func:`~dynslam.devices.radio.session.session_id`;
        the robot's :attr:`~dynslam.devices.radio.RobotEndpoint.session_id` is the same), or None."""
        with self._lock:
            return self._session.id if self._established and self._session else None

    def wait_session(self, timeout: float | None = None) -> bool:
        """Block until a session is open (another thread must be polling: :meth:`start`)."""
        return self._session_event.wait(timeout)

    def _keys_for(self, msg_type: int) -> tuple[bytes, ...]:
        if msg_type in HANDSHAKE_TYPES:
            return (self._key,)
        return () if self._session is None else (self._session.key,)

    def _join_tick(self, now: float) -> None:
        """Start, retry or give up the handshake round (nothing to do in a session)."""
        if self._established:
            return
        j = self._join
        if j is None:
            if now >= self._next_join_at:
                self._start_round(now)
            return
        if now < j.deadline:
            return
        if j.session is None:
            if j.requests <= self.retries:
                self._send_join(j, now)
            else:
                self._round_failed(now, f"no JoinAccept after {j.requests} JoinRequests")
        elif j.confirms <= self.retries:
            self._send_join(j, now)
        else:
            self._round_failed(now, f"the session was not confirmed after {j.confirms} "
                               f"status requests")

    def _start_round(self, now: float) -> None:
        self._session = None
        self._refs.clear()
        self._join = _Join(self._join_rounds.next())
        self._request(self._join, now)

    def _request(self, j: _Join, now: float) -> None:
        """(Re)start the request phase of round ``j`` with a fresh nonce."""
        j.host_nonce = new_nonce()
        j.session = None
        j.confirms = 0
        j.frame = encode_frame(JoinRequest(j.host_nonce), j.round, self._key)
        self._send_join(j, now)

    def _send_join(self, j: _Join, now: float) -> None:
        """Write the round's current frame (JoinRequest, or the confirming status request)."""
        if not self._write(j.frame, now):
            self._round_failed(now, "duty cycle")
            return
        if j.session is None:
            j.requests += 1
            self.stats.join_requests += 1
            t = self.timeout_base_s(JoinRequest(j.host_nonce))
        else:
            j.confirms += 1
            self.stats.confirm_attempts += 1
            t = self.timeout_base_s(StatusRequest())
        j.deadline = now + self._rng.uniform(t, 2.0 * t)

    def _round_failed(self, now: float, why: str) -> None:
        self._join = None
        self._session = None
        self._refs.clear()
        self.stats.join_failures += 1
        self._failed_rounds += 1
        self._next_join_at = now + min(self.join_backoff_s * 2 ** (self._failed_rounds - 1),
                                       self.join_backoff_max_s)
        dropped = list(self._queue)
        self._queue.clear()
        for p in dropped:
            self._fail(p, f"no session with the robot: {why}")

    def _on_frame(self, frame: Frame, now: float) -> None:
        msg = frame.message
        j = self._join
        if isinstance(msg, JoinAccept):
            if j is None or j.session is not None or msg.host_nonce != j.host_nonce:
                self.stats.stale_replies += 1  # a late duplicate, or a replay
                return
            j.session = Session.derive(self._key, msg.host_nonce, msg.robot_nonce,
                                       max_duplicates=0)
            self._session = j.session
            j.frame = self._encode(StatusRequest())
            j.confirm_counter = frame_ref(j.frame)[0]
            self._send_join(j, now)
        elif isinstance(msg, SessionReset):
            if (msg.counter, msg.tag) not in self._refs:
                self.stats.stale_replies += 1  # not about a frame of ours in this session
            elif j is not None:
                # Our confirmation did not authenticate at the robot (it forgot the offer, or
                # restarted): ask again with a fresh nonce, within the round's attempts.
                if j.requests <= self.retries:
                    self._refs.clear()
                    self._session = None
                    self._request(j, now)
                else:
                    self._round_failed(now, "the robot did not take up the session")
            else:
                self._lose_session(now)
        elif j is not None:
            if isinstance(msg, Status) and msg.in_reply_to == j.confirm_counter:
                self._established_by(msg)
            else:
                self.stats.stale_replies += 1
        else:
            self._on_reply(msg, now)

    def _established_by(self, status: Status) -> None:
        """The robot answered under the new key: the session is open."""
        self._join = None
        self._established = True
        self._failed_rounds = 0
        self._next_join_at = -math.inf
        self.stats.sessions += 1
        self.stats.statuses += 1
        self.robot_status = status
        # The robot dropped every setpoint when it took up the session.
        self.robot_active = False
        if not self._queue:
            self._wanted = None
        self._session_event.set()

    def _lose_session(self, now: float) -> None:
        """The robot lost the session (it restarted): join again, then resend what it missed."""
        self._established = False
        self._session = None
        self._refs.clear()
        self._session_event.clear()
        self.stats.session_resets += 1
        p = self._inflight
        if p is not None:
            # Not executed (the robot could not authenticate it): it goes first next session.
            self._inflight = None
            self._queue.appendleft(p)
        if self.robot_active:
            # It stands now, as after a watchdog stop: the caller must resend its setpoint.
            self.stats.watchdog_stops_seen += 1
            self.robot_active = False
        if not self._queue and not isinstance(self._wanted, Stop):
            self._wanted = None
        self._next_join_at = now

    def _on_reply(self, msg: Message, now: float) -> None:
        p = self._inflight
        if isinstance(msg, Ack):
            if p is None or msg.acked != p.counter or isinstance(p.message, StatusRequest):
                self.stats.stale_replies += 1
                return
            if msg.result == AckResult.REFUSED:
                self._inflight = None
                self._fail(p, "refused")
                return
            self._complete(p, msg, now)
        elif isinstance(msg, Status):
            self.stats.statuses += 1
            self.robot_status = msg
            if msg.watchdog_stopped and msg.mode == Mode.WATCHDOG_STOP:
                self.stats.watchdog_stops_seen += 1
                self.robot_active = False
                # The robot dropped its setpoint: the same one must be sent again if asked for
                # (unless a setpoint is already on its way).
                if not self._queue and p is None and not isinstance(self._wanted, Stop):
                    self._wanted = None
            elif msg.mode in (Mode.IDLE, Mode.STOPPED) and p is None and not self._queue:
                self.robot_active = False
            if p is not None and isinstance(p.message, StatusRequest) and msg.in_reply_to == p.counter:
                self._complete(p, msg, now)

    # -- threads and helpers -----------------------------------------------------------------------

    @property
    def in_flight(self) -> Pending | None:
        """The command sent and not yet acknowledged."""
        return self._inflight

    @property
    def idle(self) -> bool:
        """Nothing queued or in flight."""
        with self._lock:
            return self._inflight is None and not self._queue

    def duty_cycle(self, now: float | None = None) -> float:
        """Share of the budget's window this end spent on air."""
        return self.budget.fraction_used(now)

    def wait(self, pending: Pending, timeout: float | None = None) -> bool:
        """Wait for ``pending`` in real time: on its event if the thread runs, else by polling."""
        if self._poller.running:
            return pending.wait(timeout)
        end = None if timeout is None else time.monotonic() + timeout
        while not pending.done:
            if end is not None and time.monotonic() >= end:
                return False
            self.poll()
            time.sleep(0.002)
        return True

    def start(self, interval_s: float = 0.005) -> None:
        """Poll in a background thread."""
        self._poller.start(interval_s)

    def close(self) -> None:
        """Stop the thread and heartbeats (the robot's watchdog stops it if it moves); fail
        what is pending. The port stays open: it is the caller's."""
        self._poller.stop()
        with self._lock:
            self._closed = True
            self._join = None
            self.robot_active = False
            for p in list(self._queue) + ([self._inflight] if self._inflight else []):
                self._fail(p, "link closed")
            self._queue.clear()
            self._inflight = None

    def __enter__(self) -> CommandLink:
        """The link itself; :meth:`close` on exit."""
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
