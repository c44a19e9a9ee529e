"""The command link across restarts: the session handshake (docs/command-link-session.md).

Replay protection must not depend on either side's disk: a frame recorded before a robot or a
host restart must not be executed after it, a restarted host must regain control, and a man in
the middle who drops, reorders or replays handshake frames must neither leave the two ends with
different session keys nor make the robot move on a stale frame. All on a virtual clock."""

from __future__ import annotations

import os
import random
import struct
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import pytest
import serial

from dynslam.devices.radio import lorasim
import dynslam.devices.radio  # noqa: F401  (registers lorasim://)
from dynslam.devices.radio.frames import (
    HANDSHAKE_TYPES,
    JoinAccept,
    JoinRequest,
    FrameError,
    Mode,
    SessionReset,
    Status,
    StatusRequest,
    Velocity,
    cobs_decode,
    decode_frame,
    encode_frame,
)
from dynslam.devices.radio.link import CommandLink
from dynslam.devices.radio.robot_side import RobotEndpoint, Twist
from dynslam.devices.radio.session import hkdf_sha256, session_id, session_key

KEY = os.urandom(32)
DT = 0.005


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def frame_type(frame: bytes) -> int:
    return cobs_decode(frame.rstrip(b"\x00"))[1]


def velocity_of(frame: bytes) -> float | None:
    """vx of a Velocity frame, read without its key (what an eavesdropper sees)."""
    raw = cobs_decode(frame.rstrip(b"\x00"))
    return struct.unpack_from("<h", raw, 6)[0] / 1000.0 if raw[1] == Velocity.TYPE else None


class Tap:
    """A port wrapper recording what this end writes (an eavesdropper's recording)."""

    def __init__(self, port: Any) -> None:
        self.port = port
        self.written: list[bytes] = []

    @property
    def in_waiting(self) -> int:
        return self.port.in_waiting

    def read(self, n: int) -> bytes:
        return self.port.read(n)

    def write(self, data: bytes) -> int:
        self.written.append(bytes(data))
        return self.port.write(data)

    def close(self) -> None:
        self.port.close()


class Radio:
    """A host and a robot over ``lorasim://name``, either end restartable."""

    def __init__(self, name: str, opts: str = "", *, seed: int = 1, watchdog_s: float = 2.0,
                 link_kw: dict | None = None) -> None:
        lorasim.reset(name)
        self.name, self.opts, self.seed = name, opts, seed
        self.clock = Clock()
        self.channel = lorasim.channel(name)
        self.channel.set_clock(self.clock)
        self.watchdog_s = watchdog_s
        self.link_kw = link_kw or {}
        self.executed: list[Any] = []
        self.link = self._host()
        self.robot = self._robot()

    def _host(self) -> CommandLink:
        self.host_port = Tap(serial.serial_for_url(
            f"lorasim://{self.name}?side=host&{self.opts}&seed={self.seed}"))
        return CommandLink(self.host_port, KEY, clock=self.clock, seed=self.seed, **self.link_kw)

    def _robot(self) -> RobotEndpoint:
        self.robot_port = Tap(serial.serial_for_url(
            f"lorasim://{self.name}?side=robot&{self.opts}&seed={self.seed + 1000}"))
        return RobotEndpoint(self.robot_port, KEY, watchdog_s=self.watchdog_s,
                             on_command=self.executed.append, clock=self.clock)

    def restart_robot(self) -> RobotEndpoint:
        """Power-cycle the robot: a new endpoint, nothing kept (there is no disk to keep)."""
        self.robot_port.close()
        self.robot = self._robot()
        return self.robot

    def restart_host(self) -> CommandLink:
        """The host crashes (no stop, no goodbye) and comes back: a new link."""
        self.host_port.close()
        self.link = self._host()
        return self.link

    def run(self, seconds: float, until: Callable[[], bool] | None = None, *,
            host: bool = True) -> bool:
        end = self.clock.t + seconds
        while self.clock.t < end:
            self.clock.t += DT
            if host:
                self.link.poll()
            self.robot.poll()
            if until is not None and until():
                return True
        return until is None

    def join(self, seconds: float = 15.0) -> None:
        assert self.run(seconds, until=lambda: self.link.session_established), "no session"
        assert self.link.session_id == self.robot.session_id is not None

    def command(self, vx: float, seconds: float = 10.0) -> Any:
        p = self.link.send_velocity(vx, 0.0, 0.0)
        assert p is not None
        self.run(seconds, until=lambda: p.done)
        return p


# ---------------------------------------------------------------------------------------------
# The key schedule


def test_session_key_is_hkdf_sha256_of_the_key_and_both_nonces() -> None:
    # RFC 5869, test case 1.
    okm = hkdf_sha256(bytes([0x0B] * 22), bytes(range(13)), bytes(range(0xF0, 0xFA)), 42)
    assert okm.hex() == ("3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf3400"
                         "7208d5b887185865")
    h, r = os.urandom(16), os.urandom(16)
    k = session_key(KEY, h, r)
    assert k == hkdf_sha256(KEY, h + r, b"dynslam-lora/1 session key") and len(k) == 32
    # Each nonce, and the long-term key, changes the session key; the id follows the key.
    others = {session_key(KEY, os.urandom(16), r), session_key(KEY, h, os.urandom(16)),
              session_key(os.urandom(32), h, r)}
    assert k not in others and len(others) == 3
    assert session_id(k) == session_id(bytes(k)) and session_id(k) not in map(session_id, others)
    with pytest.raises(ValueError, match="16 bytes"):
        session_key(KEY, h[:8], r)


# ---------------------------------------------------------------------------------------------
# No session, no motion


def test_the_robot_executes_nothing_before_a_session() -> None:
    radio = Radio("s-none")
    robot = radio.robot
    # Commands tagged with the long-term key itself (what the link sent before sessions), with
    # any counter: none is executed, each is answered by a session reset.
    for counter in (1, 2, 10**6):
        radio.host_port.port.write(encode_frame(Velocity(0.4, 0, 0), counter, KEY))
        radio.run(0.5, host=False)
    assert robot.stats.executed == 0 and robot.session_id is None
    assert robot.mode == Mode.IDLE and robot.velocity_for((0, 0, 0)) == Twist()
    assert robot.stats.rejected["mac"] == 3 and robot.stats.resets_sent == 3
    resets = [decode_frame(f, KEY).message for f in radio.robot_port.written]
    assert [type(m) for m in resets] == [SessionReset] * 3 and resets[2].counter == 10**6


def test_the_link_waits_for_the_session_and_joins_by_itself() -> None:
    radio = Radio("s-wait")
    p = radio.link.send_velocity(0.3, 0, 0)  # handed over before any session: waits
    radio.run(5.0, until=lambda: p.done)
    assert p.ok and p.attempts == 1 and radio.robot.setpoint == Twist(0.3, 0, 0)
    st = radio.link.stats
    assert st.sessions == 1 and st.join_requests == 1 and st.confirm_attempts == 1
    kinds = [frame_type(f) for f in radio.host_port.written]
    assert kinds == [JoinRequest.TYPE, StatusRequest.TYPE, Velocity.TYPE]
    # The handshake's frames: tagged with the long-term key; the rest: not.
    with pytest.raises(FrameError, match="authentication tag"):
        decode_frame(radio.host_port.written[2], KEY)
    assert isinstance(decode_frame(radio.robot_port.written[0], KEY).message, JoinAccept)
    assert radio.link.session_id == radio.robot.session_id


# ---------------------------------------------------------------------------------------------
# Restarts


def test_a_frame_captured_before_a_robot_restart_and_replayed_after_it_is_not_executed() -> None:
    radio = Radio("s-robot-restart")
    radio.join()
    assert radio.command(0.4).ok and radio.robot.setpoint.vx == pytest.approx(0.4)
    captured = [f for f in radio.host_port.written if velocity_of(f) == 0.4]
    assert len(captured) == 1
    everything = list(radio.host_port.written)  # the handshake too
    old_session = radio.robot.session_id
    robot = radio.restart_robot()
    # The host is quiet (it would learn of the restart from its next frame: see below).
    radio.run(0.5, host=False)  # what was on the air has gone (to the closed port)
    radio.host_port.port.write(captured[0])  # replayed once
    radio.run(1.0, host=False)
    assert robot.stats.executed == 0 and robot.setpoint == Twist() and robot.mode == Mode.IDLE
    assert robot.velocity_for((0, 0, 0)) == Twist()
    assert robot.stats.rejected["mac"] == 1
    # Replaying all of it, the old JoinRequest and key confirmation included, opens nothing.
    for frame in everything:
        radio.host_port.port.write(frame)
        radio.run(0.3, host=False)
    assert robot.stats.executed == 0 and robot.setpoint == Twist()
    assert robot.session_id is None and old_session is not None
    assert radio.executed == [Velocity(0.4, 0, 0)]  # the one before the restart, only
    # The host hears the robot's session resets (they name its frames): it joins again.
    assert radio.run(5.0, until=lambda: radio.link.session_established
                     and radio.link.stats.session_resets == 1)
    assert radio.link.session_id == robot.session_id


def test_the_host_rejoins_when_the_robot_restarted_and_regains_control() -> None:
    radio = Radio("s-rejoin", link_kw={"heartbeat_s": 0.6})
    radio.join()
    first = radio.link.session_id
    assert radio.command(0.4).ok
    radio.run(2.0)  # moving, heartbeats flowing
    assert radio.link.robot_active and radio.link.stats.heartbeats >= 2
    robot = radio.restart_robot()
    # The next heartbeat is answered by a session reset: the host joins again by itself.
    assert radio.run(5.0, until=lambda: radio.link.stats.session_resets == 1)
    assert radio.run(5.0, until=lambda: radio.link.session_established)
    assert radio.link.session_id == robot.session_id != first
    # It stands (a restart drops the setpoint): the link says so, as for a watchdog stop, and
    # does not suppress the same setpoint sent again.
    assert robot.setpoint == Twist() and not radio.link.robot_active
    assert radio.link.stats.watchdog_stops_seen == 1
    p = radio.command(0.4)
    assert p.ok and p.attempts == 1 and robot.setpoint.vx == pytest.approx(0.4)


def test_a_command_sent_while_the_robot_restarted_is_delivered_in_the_new_session() -> None:
    radio = Radio("s-inflight")
    radio.join()
    assert radio.command(0.0).ok  # standing: no heartbeats
    robot = radio.restart_robot()
    radio.run(1.0)  # the host is idle: it does not know yet
    assert radio.link.session_established
    t0 = radio.clock.t
    p = radio.command(0.2)
    # Attempt 1 is rejected (reset), the handshake runs, attempt 2 goes in the new session.
    assert p.ok and p.attempts == 2 and radio.clock.t - t0 < 3.0
    assert robot.setpoint.vx == pytest.approx(0.2) and robot.stats.executed == 1
    assert radio.link.stats.session_resets == 1 and radio.link.stats.failed == 0


def test_a_restarted_host_regains_control_and_its_old_frames_are_dead() -> None:
    radio = Radio("s-host-restart")
    radio.join()
    assert radio.command(0.4).ok
    radio.run(1.0)
    old_frames = list(radio.host_port.written)
    robot = radio.robot
    assert robot.setpoint.vx == pytest.approx(0.4)
    link = radio.restart_host()  # in-memory counters only: everything starts again from 0
    radio.join()
    # Taking up the new session stopped the robot (before its watchdog would have).
    assert robot.setpoint == Twist() and robot.stats.watchdog_trips == 0
    assert robot.stats.sessions == 2 and link.stats.join_requests <= link.retries + 1
    p = radio.command(0.3)
    assert p.ok and p.attempts == 1 and robot.setpoint.vx == pytest.approx(0.3)
    # The old host's frames, replayed, all of them: nothing moves, the session stays.
    sid, executed = robot.session_id, robot.stats.executed
    for frame in old_frames:
        radio.host_port.port.write(frame)
        radio.run(0.3)
    assert robot.session_id == sid == link.session_id
    assert robot.stats.executed == executed and robot.setpoint.vx == pytest.approx(0.3)
    assert link.stats.session_resets == 0  # the resets they drew are not about its frames
    assert radio.command(0.25).ok


# ---------------------------------------------------------------------------------------------
# Loss


def test_the_handshake_completes_under_20_percent_loss() -> None:
    seeds = range(200)
    times, requests, failures = [], 0, 0
    for seed in seeds:
        radio = Radio(f"s-loss-{seed}", "loss=0.2", seed=seed)
        radio.join(30.0)
        times.append(radio.clock.t)
        requests += radio.link.stats.join_requests
        failures += radio.link.stats.join_failures
        # A round whose confirmation was lost may have been taken up by the robot, then
        # superseded by the next one.
        assert 1 <= radio.robot.stats.sessions <= 1 + radio.link.stats.join_failures
        lorasim.reset(radio.name)
    assert max(times) < 15.0
    assert requests > 1.3 * len(seeds)  # the loss was real: many requests were retried
    assert failures >= 1  # and some rounds failed outright, yet the next one got through


def test_a_command_follows_a_lossy_handshake() -> None:
    for seed in range(10):
        radio = Radio(f"s-loss-cmd-{seed}", "loss=0.2", seed=seed)
        p = radio.link.send_velocity(0.2, 0, 0)
        radio.run(30.0, until=lambda: p.done)
        assert p.ok and radio.executed == [Velocity(0.2, 0, 0)]
        lorasim.reset(radio.name)


# ---------------------------------------------------------------------------------------------
# A man in the middle


class Mitm:
    """The host and the robot talk only through this: every frame one of them writes goes to
    ``policy(direction, frame)`` (direction ``"up"``: host to robot), which gives the extra
    delays after which copies of it arrive (none: dropped); :meth:`inject` sends a frame of
    the attacker's. One way takes ``delay`` seconds."""

    def __init__(self, clock: Clock, delay: float = 0.12) -> None:
        self.clock = clock
        self.delay = delay
        self.policy: Callable[[str, bytes], list[float]] = lambda d, f: [0.0]
        self.seen: dict[str, list[bytes]] = {"up": [], "down": []}
        self._air: list[tuple[float, int, str, bytes]] = []
        self._seq = 0
        self.host = _End(self, "up", "down")
        self.robot = _End(self, "down", "up")

    def inject(self, direction: str, frame: bytes, after: float = 0.0) -> None:
        self._seq += 1
        self._air.append((self.clock() + self.delay + after, self._seq, direction, frame))

    def _sent(self, direction: str, frame: bytes) -> None:
        self.seen[direction].append(frame)
        for extra in self.policy(direction, frame):
            self.inject(direction, frame, extra)

    def _arrived(self, direction: str) -> bytes:
        now = self.clock()
        due = sorted(a for a in self._air if a[2] == direction and a[0] <= now)
        for a in due:
            self._air.remove(a)
        return b"".join(a[3] for a in due)


class _End:
    def __init__(self, mitm: Mitm, out: str, into: str) -> None:
        self.mitm, self.out, self.into = mitm, out, into
        self.rx = bytearray()
        self.on_write: Callable[[bytes], None] | None = None

    @property
    def in_waiting(self) -> int:
        self.rx += self.mitm._arrived(self.into)
        return len(self.rx)

    def read(self, n: int) -> bytes:
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out

    def write(self, data: bytes) -> int:
        if self.on_write is not None:
            self.on_write(bytes(data))
        self.mitm._sent(self.out, bytes(data))
        return len(data)


class Middle:
    """A host and a robot through a :class:`Mitm`; the host restartable."""

    def __init__(self) -> None:
        self.clock = Clock()
        self.mitm = Mitm(self.clock)
        self.executed: list[tuple[float, bytes | None]] = []  # (vx, robot session) per command
        self.robot = RobotEndpoint(self.mitm.robot, KEY, watchdog_s=2.0, clock=self.clock,
                                   on_command=self._executed)
        self.links: list[CommandLink] = []
        self.sent_in: dict[float, set[bytes]] = defaultdict(set)  # vx -> sessions sent in
        self.mitm.host.on_write = self._host_wrote
        self.new_host()

    def new_host(self) -> CommandLink:
        self.link = CommandLink(self.mitm.host, KEY, clock=self.clock, seed=len(self.links))
        self.links.append(self.link)
        return self.link

    def _host_wrote(self, frame: bytes) -> None:
        vx = velocity_of(frame)
        if vx is not None:
            self.sent_in[vx].add(self.link.session_id)

    def _executed(self, msg: Any) -> None:
        self.executed.append((msg.vx, self.robot.session_id))

    def check(self) -> None:
        """The invariants: an open session is the robot's session; the robot executes only
        what the host sent in the session it is in, and never twice."""
        if self.link.session_established:
            assert self.link.session_id == self.robot.session_id
        if self.executed:
            vx, sid = self.executed[-1]
            assert sid in self.sent_in[vx], f"{vx} executed in a session it was not sent in"
            assert [v for v, _ in self.executed].count(vx) == 1, f"{vx} executed twice"

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        end = self.clock.t + seconds
        while self.clock.t < end:
            self.clock.t += DT
            self.link.poll()
            self.robot.poll()
            self.check()
            if until is not None and until():
                return True
        return until is None

    def join(self, seconds: float = 20.0) -> None:
        assert self.run(seconds, until=lambda: self.link.session_established), "no session"


def _of(kind: int) -> Callable[[bytes], bool]:
    return lambda frame: frame_type(frame) == kind


@pytest.mark.parametrize(("direction", "kind", "n"), [
    ("up", JoinRequest.TYPE, 3),  # every attempt but the last of the first round
    ("up", JoinRequest.TYPE, 4),  # the whole first round: it fails, the next gets through
    ("down", JoinAccept.TYPE, 4),
    ("up", StatusRequest.TYPE, 3),  # the key confirmation
    ("down", Status.TYPE, 4),  # its answer: the robot took up the session, the host did not
])
def test_a_man_in_the_middle_dropping_handshake_frames(direction: str, kind: int,
                                                       n: int) -> None:
    mid = Middle()
    dropped = []

    def policy(d: str, frame: bytes) -> list[float]:
        if d == direction and frame_type(frame) == kind and len(dropped) < n:
            dropped.append(frame)
            return []
        return [0.0]

    mid.mitm.policy = policy
    mid.join()
    assert len(dropped) == n and mid.link.session_id == mid.robot.session_id
    mid.link.send_velocity(0.2, 0, 0)
    assert mid.run(5.0, until=lambda: mid.robot.setpoint.vx == pytest.approx(0.2))


def test_a_man_in_the_middle_reordering_handshake_frames() -> None:
    mid = Middle()
    held: list[tuple[str, bytes]] = []

    def policy(d: str, frame: bytes) -> list[float]:
        # The first JoinRequest and the first JoinAccept are held back a long time: their
        # retries overtake them.
        kind = frame_type(frame)
        if kind in (JoinRequest.TYPE, JoinAccept.TYPE) and not any(
                frame_type(f) == kind for _, f in held):
            held.append((d, frame))
            return [3.0]
        return [0.0]

    mid.mitm.policy = policy
    mid.join()
    sid = mid.link.session_id
    assert len(held) == 2 and mid.robot.session_id == sid
    mid.run(4.0)  # the held frames arrive, late: nothing changes
    assert mid.link.session_id == mid.robot.session_id == sid
    assert mid.robot.stats.sessions == 1 and mid.link.stats.sessions == 1
    assert mid.link.stats.stale_replies >= 1  # the late JoinAccept, ignored


def test_a_man_in_the_middle_replaying_an_old_handshake() -> None:
    mid = Middle()
    mid.join()
    mid.link.send_velocity(0.1, 0, 0)
    assert mid.run(5.0, until=lambda: mid.robot.setpoint.vx == pytest.approx(0.1))
    old_up = list(mid.mitm.seen["up"])  # JoinRequest, confirmation, the velocity
    old_down = list(mid.mitm.seen["down"])  # JoinAccept, Status, Ack
    old_sid = mid.robot.session_id
    link = mid.new_host()  # the host restarts: a new session
    # While it joins, the attacker replays the old JoinAccept to it, and the old JoinRequest
    # and key confirmation to the robot, over and over.
    accept = next(filter(_of(JoinAccept.TYPE), old_down))
    for k in range(10):
        mid.mitm.inject("down", accept, after=0.1 * k)
        for frame in old_up[:2]:
            mid.mitm.inject("up", frame, after=0.1 * k + 0.05)
    mid.join()
    sid = link.session_id
    assert sid != old_sid and mid.robot.session_id == sid
    assert link.stats.stale_replies >= 1
    # The old session cannot be re-opened: the robot answers the old request with a new nonce
    # of its own, so the old confirmation fails its tag; nor do the old commands move it.
    for frame in old_up * 3:
        mid.mitm.inject("up", frame)
        mid.run(0.3)
    assert mid.robot.session_id == sid and mid.robot.setpoint == Twist()
    replies = [decode_frame(f, KEY).message for f in mid.mitm.seen["down"]
               if frame_type(f) == JoinAccept.TYPE]
    old_nonce = decode_frame(accept, KEY).message.robot_nonce
    assert sum(m.robot_nonce == old_nonce for m in replies) == 1  # only the original
    mid.link.send_velocity(0.3, 0, 0)
    assert mid.run(5.0, until=lambda: mid.robot.setpoint.vx == pytest.approx(0.3))


@pytest.mark.parametrize("seed", range(12))
def test_a_man_in_the_middle_at_random(seed: int) -> None:
    """Drops, duplicates, long delays (reordering) and replays of anything seen before (earlier
    sessions included), across two host restarts; the invariants of :meth:`Middle.check` hold
    at every step, and once the attacker stops the host regains control."""
    rng = random.Random(seed)
    mid = Middle()

    def policy(d: str, frame: bytes) -> list[float]:
        handshake = frame_type(frame) in HANDSHAKE_TYPES | {StatusRequest.TYPE, Status.TYPE}
        x = rng.random() * (1.0 if handshake else 2.0)  # the handshake is hit twice as often
        if x < 0.2:
            return []
        if x < 0.3:
            return [0.0, rng.uniform(0.0, 2.0)]
        if x < 0.45:
            return [rng.uniform(0.2, 2.0)]
        return [0.0]

    mid.mitm.policy = policy
    vx = 0.0
    next_command = 1.0
    for restart_at in (10.0, 20.0, 30.0):
        while mid.clock.t < restart_at:
            mid.run(0.05)
            if rng.random() < 0.1:  # a replay of anything seen so far
                d = rng.choice(("up", "down"))
                if mid.mitm.seen[d]:
                    mid.mitm.inject(d, rng.choice(mid.mitm.seen[d]))
            if mid.clock.t >= next_command:
                vx = round(vx + 0.001, 3)  # every command distinct
                mid.link.send_velocity(vx, 0, 0)
                next_command += 1.0
        if restart_at < 30.0:
            mid.new_host()
    # The attacker leaves: control comes back.
    mid.mitm.policy = lambda d, f: [0.0]
    mid.run(3.0)  # what it still had on the air arrives
    mid.join(30.0)
    p = mid.link.send_velocity(0.45, 0, 0)
    assert mid.run(15.0, until=lambda: p.done) and p.ok
    assert mid.robot.setpoint.vx == pytest.approx(0.45)
    assert mid.robot.stats.sessions >= 3 and len(mid.executed) >= 3
