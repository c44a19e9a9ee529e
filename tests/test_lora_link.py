"""LoRa command link end to end over the simulated modem (``lorasim://``): delivery, retries,
duplicates, faults (loss, corruption, replay, wrong key, silence), watchdog, duty cycle.

All but two tests run on a virtual clock, polled in small steps: deterministic and fast. The
session handshake itself (restarts, loss, a man in the middle) is tested in
tests/test_lora_session.py; here each rig opens its session first and then forgets the
handshake's counts, so that the figures are those of the commands."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

import pytest
import serial

from dynslam.devices.radio import lorasim
import dynslam.devices.radio  # noqa: F401  (registers lorasim://)
from dynslam.devices.radio.airtime import DutyCycleBudget, DutyCycleExceeded, lora_airtime_s
from dynslam.devices.radio.frames import Heartbeat, Mode, Velocity, encode_frame
from dynslam.devices.radio.link import CommandLink, LinkStats
from dynslam.devices.radio.robot_side import RobotEndpoint, RobotStats, Twist

KEY = os.urandom(32)
DT = 0.005


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Tap:
    """A port wrapper that records what is written (an eavesdropper's recording)."""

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


class Rig:
    def __init__(self, name: str, host_opts: str = "", robot_opts: str = "", *,
                 link_kw: dict | None = None, robot_kw: dict | None = None) -> None:
        lorasim.reset(name)
        self.clock = Clock()
        self.channel = lorasim.channel(name)
        self.channel.set_clock(self.clock)
        self.host_port = Tap(serial.serial_for_url(f"lorasim://{name}?side=host&{host_opts}"))
        self.robot_port = serial.serial_for_url(f"lorasim://{name}?side=robot&{robot_opts}")
        self.commands: list = []
        self.link = CommandLink(self.host_port, KEY, clock=self.clock, seed=7,
                                **(link_kw or {}))
        kw = {"watchdog_s": 2.0, **(robot_kw or {})}
        self.robot = RobotEndpoint(self.robot_port, KEY, on_command=self.commands.append,
                                   clock=self.clock, **kw)
        self.host_polling = True
        assert self.run(30.0, until=lambda: self.link.session_established), "no session"
        self.handshake_stats = (self.link.stats, self.robot.stats)
        self.link.stats = LinkStats()
        self.robot.stats = RobotStats()
        self.host_port.written.clear()

    def run(self, seconds: float = 10.0, until: Callable[[], bool] | None = None) -> bool:
        end = self.clock.t + seconds
        while self.clock.t < end:
            self.clock.t += DT
            if self.host_polling:
                self.link.poll()
            self.robot.poll()
            if until is not None and until():
                return True
        return until is None


# ---------------------------------------------------------------------------------------------
# The simulated modem


def test_lorasim_is_a_pyserial_url() -> None:
    assert "dynslam.devices.radio" in serial.protocol_handler_packages
    lorasim.reset("url")
    a = serial.serial_for_url("lorasim://url?loss=0.1&sf=9&seed=3&delay=0.01&corrupt=0.001")
    b = serial.serial_for_url("lorasim://url")
    assert isinstance(a, lorasim.LoraSimSerial)
    assert (a.side, b.side) == ("host", "robot")
    with pytest.raises(serial.SerialException, match="both ends already open"):
        serial.serial_for_url("lorasim://url")
    with pytest.raises(serial.SerialException, match="unknown option 'los'"):
        serial.serial_for_url("lorasim://other?los=0.2")
    with pytest.raises(serial.SerialException, match="loss must be in"):
        serial.serial_for_url("lorasim://other?loss=2")
    a.close()
    b.close()
    c = serial.serial_for_url("lorasim://url?side=robot")  # reopen after close
    assert c.side == "robot"
    c.close()


def test_lorasim_packets_and_timing() -> None:
    lorasim.reset("timing")
    clock = Clock()
    lorasim.channel("timing").set_clock(clock)
    a = serial.serial_for_url("lorasim://timing?side=host")
    b = serial.serial_for_url("lorasim://timing?side=robot")
    a.write(bytes(range(1, 25)))  # a 24-byte frame: UART in, air, UART out
    expect = 2 * 24 * 10 / 9600 + lora_airtime_s(24)
    assert expect == pytest.approx(0.112, abs=0.001)  # the spec's "about 120 ms one way"
    clock.t = expect - 0.001
    assert b.in_waiting == 0
    clock.t = expect + 0.001
    assert b.read(100) == bytes(range(1, 25))
    a.write(bytes(100))  # two packets (58 + 42), sent one after the other
    st = lorasim.channel("timing").stats("host")
    assert st.packets == 3 and st.writes == 2
    assert st.airtime_s == pytest.approx(lora_airtime_s(24) + lora_airtime_s(58)
                                         + lora_airtime_s(42))
    clock.t += 10
    assert len(b.read(200)) == 100


def test_lorasim_reads_honour_timeouts_in_real_time() -> None:
    lorasim.reset("rt")
    a = serial.serial_for_url("lorasim://rt?side=host", timeout=0.05)
    b = serial.serial_for_url("lorasim://rt?side=robot", timeout=0.05)
    t0 = time.monotonic()
    assert b.read(10) == b""
    waited = time.monotonic() - t0
    assert 0.045 <= waited < 0.5
    b.timeout = 1.0
    a.write(b"\x05ping\x00")
    t0 = time.monotonic()
    assert b.read(6) == b"\x05ping\x00"
    took = time.monotonic() - t0
    assert lora_airtime_s(6) < took < 0.5


def test_lorasim_loss_is_seeded() -> None:
    def lost(seed: int) -> list[bool]:
        lorasim.reset("loss")
        clock = Clock()
        lorasim.channel("loss").set_clock(clock)
        a = serial.serial_for_url(f"lorasim://loss?side=host&loss=0.2&seed={seed}")
        b = serial.serial_for_url("lorasim://loss?side=robot")
        out = []
        for _ in range(500):
            a.write(b"\x02x\x00")
            clock.t += 1.0
            out.append(b.read(10) == b"")
        return out

    one, again, other = lost(5), lost(5), lost(6)
    assert one == again and one != other
    assert 0.15 < sum(one) / len(one) < 0.25


# ---------------------------------------------------------------------------------------------
# Commands


def test_velocity_is_delivered_once_and_acknowledged() -> None:
    rig = Rig("vel")
    p = rig.link.send_velocity(0.3, -0.1, 0.2)
    assert p is not None
    assert rig.run(2.0, until=lambda: p.done)
    assert p.ok and p.attempts == 1 and p.latency_s == pytest.approx(0.223, abs=0.02)
    assert rig.robot.setpoint == Twist(0.3, -0.1, 0.2)
    assert rig.robot.mode == Mode.VELOCITY and rig.commands == [Velocity(0.3, -0.1, 0.2)]
    # Unchanged: not sent again.
    assert rig.link.send_velocity(0.3, -0.1, 0.2) is None
    assert rig.link.send_velocity(0.3001, -0.1, 0.2) is None  # same after quantisation
    assert rig.link.stats.suppressed == 2 and rig.link.stats.sent == 1
    s = rig.link.stats
    assert (s.acked, s.failed, s.retries) == (1, 0, 0)
    assert s.airtime_s == pytest.approx(lora_airtime_s(24))


def test_status_request_reports_the_robot_state() -> None:
    rig = Rig("status")
    rig.robot.update_state(pose=(1.25, -2.0, 0.5), battery_pct=83)
    rig.link.send_velocity(0.2, 0, 0)
    rig.run(1.0)
    p = rig.link.request_status()
    assert rig.run(2.0, until=lambda: p.done) and p.ok
    st = p.result
    assert st is rig.link.robot_status and st.in_reply_to == p.counter
    assert (st.x, st.y, st.theta) == pytest.approx((1.25, -2.0, 0.5))
    assert st.mode == Mode.VELOCITY and st.vx == pytest.approx(0.2) and st.battery_pct == 83
    assert st.last_type == Velocity.TYPE and not st.watchdog_stopped


def test_velocity_setpoints_coalesce_and_stop_preempts() -> None:
    rig = Rig("stop")
    p1 = rig.link.send_velocity(0.1, 0, 0)
    p2 = rig.link.send_velocity(0.2, 0, 0)  # queued behind p1
    p3 = rig.link.send_velocity(0.3, 0, 0)  # replaces p2 in the queue
    assert p3 is p2 and rig.link.stats.coalesced == 1
    rig.run(2.0, until=lambda: p3.done)
    assert rig.robot.setpoint.vx == pytest.approx(0.3)
    assert [c.vx for c in rig.commands] == [0.1, 0.3]
    p4 = rig.link.send_velocity(0.4, 0, 0)
    stop = rig.link.stop()  # p4 in flight: pre-empted
    assert p4.done and not p4.ok and p4.error == "pre-empted by stop"
    assert rig.link.stats.preempted == 1 and rig.link.stats.failed == 0  # dropped, not failed
    rig.run(2.0, until=lambda: stop.done)
    assert stop.ok and rig.robot.mode == Mode.STOPPED and rig.robot.setpoint == Twist()
    assert not rig.link.robot_active
    rig.run(5.0)
    assert rig.link.stats.heartbeats == 0  # nothing to keep alive


def test_a_stop_drops_every_queued_chunk_of_a_long_path_as_preempted() -> None:
    rig = Rig("stop-chunks")
    first = rig.link.send_velocity(0.1, 0, 0)  # in flight, so the path's chunks queue behind it
    chunks = rig.link.send_waypoints([(0.1 * i, 0.0) for i in range(1, 31)])  # 4 chunks
    assert len(chunks) == 4
    stop = rig.link.stop()
    assert all(p.done and not p.ok for p in [first, *chunks])
    assert rig.link.stats.preempted == 5 and rig.link.stats.failed == 0
    rig.run(2.0, until=lambda: stop.done)
    assert stop.ok and rig.robot.mode == Mode.STOPPED


def test_waypoints_in_chunks_are_followed_with_limits() -> None:
    rig = Rig("wp", robot_kw={"max_speed": 0.5, "max_accel": 0.5})
    path = [(0.2 * i, 0.1 * i) for i in range(1, 21)]  # 20 points: 3 chunks of <= 9
    pend = rig.link.send_waypoints(path)
    assert len(pend) == 3
    rig.run(2.0, until=lambda: rig.robot.mode == Mode.WAYPOINTS)
    x, y, th = 0.0, 0.0, 0.3
    v_prev = (0.0, 0.0)
    speeds = []
    for _ in range(int(20 / DT)):
        rig.clock.t += DT
        rig.link.poll()
        rig.robot.poll()
        v = rig.robot.velocity_for((x, y, th))
        c, s = math.cos(th), math.sin(th)
        wx, wy = c * v.vx - s * v.vy, s * v.vx + c * v.vy  # body to world
        speeds.append(math.hypot(wx, wy))
        assert math.hypot(wx - v_prev[0], wy - v_prev[1]) <= 0.5 * DT + 1e-9
        v_prev = (wx, wy)
        x, y, th = x + wx * DT, y + wy * DT, th + v.omega * DT
        if rig.robot.mode == Mode.IDLE:
            break
    assert all(p.ok for p in pend)
    assert rig.robot.mode == Mode.IDLE  # arrived
    assert math.hypot(x - 4.0, y - 2.0) <= 0.05
    assert max(speeds) <= 0.5 + 1e-9 and max(speeds) > 0.45
    assert rig.link.stats.heartbeats > 0  # kept alive while following the path


def test_waypoint_headings_are_reached() -> None:
    rig = Rig("wph")
    rig.link.send_waypoints([(0.5, 0.0, None), (0.5, 0.5, 1.2)])
    rig.run(2.0, until=lambda: rig.robot.mode == Mode.WAYPOINTS)
    x, y, th = 0.0, 0.0, 0.0
    for _ in range(int(10 / DT)):
        rig.clock.t += DT
        rig.link.poll()
        rig.robot.poll()
        v = rig.robot.velocity_for((x, y, th))
        c, s = math.cos(th), math.sin(th)
        x, y = x + (c * v.vx - s * v.vy) * DT, y + (s * v.vx + c * v.vy) * DT
        th += v.omega * DT
        if rig.robot.mode == Mode.IDLE:
            break
    assert rig.robot.mode == Mode.IDLE
    assert abs(th - 1.2) <= 0.05 and math.hypot(x - 0.5, y - 0.5) <= 0.05


def test_out_of_order_chunk_is_refused() -> None:
    rig = Rig("wpref")
    from dynslam.devices.radio.frames import Waypoints

    p = rig.link._enqueue(Waypoints(99, 3, True, ((1.0, 1.0, None),)))
    rig.run(2.0, until=lambda: p.done)
    assert not p.ok and p.error == "refused" and rig.robot.stats.refused == 1
    assert rig.robot.mode == Mode.IDLE


# ---------------------------------------------------------------------------------------------
# Faults


def test_retries_are_acknowledged_again_not_executed_again() -> None:
    rig = Rig("dup")
    rig.channel.sides["robot"].config.loss = 1.0  # every ack lost
    p = rig.link.send_velocity(0.2, 0.0, 0.0)
    rig.run(10.0, until=lambda: p.done)
    assert not p.ok and p.attempts == 4 and "after 4 attempts" in p.error
    assert rig.link.stats.retries == 3
    assert rig.robot.stats.executed == 1 and rig.robot.stats.duplicates == 3
    assert rig.robot.stats.replies == 4
    assert len(rig.commands) == 1
    # The link does not know what the robot does: no heartbeats, so the robot stops itself.
    assert not rig.link.robot_active
    rig.run(3.0)
    assert rig.robot.mode == Mode.WATCHDOG_STOP


def test_twenty_percent_loss_commands_arrive_within_the_retry_budget() -> None:
    rig = Rig("loss20", "loss=0.2&seed=11", "loss=0.2&seed=12")
    n = 40
    sent = []
    for i in range(n):
        v = 0.01 * (i + 1)
        p = rig.link.send_velocity(v, 0.0, 0.0)
        sent.append((v, p))
        rig.run(6.0, until=lambda: p.done)
        rig.run(1.0)
    acked = sum(p.ok for _, p in sent)
    executed = [c.vx for c in rig.commands]
    assert len(executed) == len(set(executed))  # nothing executed twice
    assert len(executed) >= 39 and acked >= 38
    assert rig.link.stats.retries > 0
    lat = sorted(rig.link.stats.latencies_s)
    assert lat[0] == pytest.approx(0.223, abs=0.02) and lat[-1] < 4.0
    assert rig.link.stats.rejected == {"crc": 0, "mac": 0, "replay": 0, "malformed": 0}


def test_corrupted_bytes_are_dropped_and_counted() -> None:
    rig = Rig("corrupt", "corrupt=0.01&seed=3", "corrupt=0.01&seed=4")
    values = set()
    for i in range(40):
        v = 0.01 * (i + 1)
        values.add(round(v, 3))
        p = rig.link.send_velocity(v, 0.0, 0.0)
        rig.run(6.0, until=lambda: p.done)
    rob = rig.robot.stats.rejected
    host = rig.link.stats.rejected
    assert rob["crc"] + rob["malformed"] > 0 and host["crc"] + host["malformed"] > 0
    assert rob["mac"] == 0 and rob["replay"] == 0
    assert {round(c.vx, 3) for c in rig.commands} <= values  # nothing garbled was executed
    assert lorasim.channel("corrupt").stats("host").bytes_corrupted > 0


def test_replayed_and_forged_frames_are_rejected() -> None:
    rig = Rig("replay")
    for v in (0.1, 0.2, 0.0):
        p = rig.link.send_velocity(v, 0, 0)
        rig.run(2.0, until=lambda: p.done)
    assert rig.robot.setpoint == Twist()
    recorded = list(rig.host_port.written)
    assert len(recorded) == 3
    executed = rig.robot.stats.executed
    # An eavesdropper replays everything it recorded (the last frame: re-acknowledged at most
    # 4 times, as a retry would be, then rejected too).
    for _ in range(3):
        for frame in recorded:
            rig.host_port.port.write(frame)
            rig.run(0.5)
    # ... and forges frames with a key of its own, with a counter far ahead.
    for c in range(10**6, 10**6 + 5):
        rig.host_port.port.write(encode_frame(Velocity(1.0, 0, 0), c, os.urandom(32)))
        rig.run(0.5)
    st = rig.robot.stats
    assert st.executed == executed and rig.robot.setpoint == Twist()
    assert st.rejected["mac"] == 5
    # The robot asked whoever sent them to join again; the link, which did not send them,
    # kept its session (stale: those resets, and the acks of the duplicates).
    assert st.resets_sent == 5 and rig.link.stats.stale_replies == 5 + st.duplicates
    assert rig.link.stats.session_resets == 0 and rig.link.session_established
    assert st.rejected["replay"] + st.duplicates == 9 and st.duplicates <= 4
    assert rig.commands == [Velocity(0.1, 0, 0), Velocity(0.2, 0, 0), Velocity(0.0, 0, 0)]
    # The link still works: its counter is above all of that.
    p = rig.link.send_velocity(0.05, 0, 0)
    rig.run(2.0, until=lambda: p.done)
    assert p.ok and rig.robot.setpoint.vx == pytest.approx(0.05)


def test_replayed_heartbeats_do_not_keep_the_robot_alive() -> None:
    rig = Rig("hbreplay")
    p = rig.link.send_velocity(0.3, 0, 0)
    rig.run(2.0, until=lambda: p.done)
    rig.run(1.0)  # a heartbeat or two
    beats = [f for f in rig.host_port.written if len(f) == len(encode_frame(Heartbeat(), 1, KEY))]
    assert beats
    rig.host_polling = False  # the host is gone; an attacker replays its last heartbeat
    rig.run(0.2)  # what was on the air has arrived
    t_silent = rig.robot.last_heard
    for _ in range(20):
        rig.host_port.port.write(beats[-1])
        rig.run(0.25)
    assert rig.robot.mode == Mode.WATCHDOG_STOP
    assert rig.robot.stats.watchdog_trips == 1
    assert rig.robot.last_heard == t_silent


def test_radio_silence_stops_the_robot_within_the_watchdog_time() -> None:
    tripped: list[float] = []
    rig = Rig("silence", robot_kw={"watchdog_s": 1.0})
    rig.robot.on_watchdog = lambda: tripped.append(rig.clock.t)
    p = rig.link.send_velocity(0.4, 0.0, 0.3)
    rig.run(2.0, until=lambda: p.done)
    rig.run(5.0)  # heartbeats keep it going
    assert rig.robot.mode == Mode.VELOCITY and rig.link.stats.heartbeats >= 5
    rig.host_polling = False  # silence
    last = rig.robot.last_heard
    rig.run(3.0)
    assert rig.robot.mode == Mode.WATCHDOG_STOP and rig.robot.setpoint == Twist()
    assert rig.robot.velocity_for((0, 0, 0)) == Twist()
    assert len(tripped) == 1 and tripped[0] - last <= 1.0 + DT + 1e-9


def test_the_link_learns_of_a_watchdog_stop_and_resends_the_same_setpoint() -> None:
    rig = Rig("learn")
    p = rig.link.send_velocity(0.3, 0, 0)
    rig.run(2.0, until=lambda: p.done)
    rig.channel.sides["host"].config.loss = 1.0  # the host's radio goes deaf for a while
    rig.run(3.0)
    assert rig.robot.mode == Mode.WATCHDOG_STOP and rig.link.robot_active
    rig.channel.sides["host"].config.loss = 0.0
    rig.run(2.0, until=lambda: not rig.link.robot_active)  # next heartbeat: status in reply
    assert rig.link.robot_status.watchdog_stopped and rig.link.stats.watchdog_stops_seen == 1
    p = rig.link.send_velocity(0.3, 0, 0)  # same values, but the robot dropped them
    assert p is not None
    rig.run(2.0, until=lambda: p.done)
    assert p.ok and rig.robot.mode == Mode.VELOCITY and not rig.robot.watchdog_stopped


# ---------------------------------------------------------------------------------------------
# Duty cycle, restarts, real time


def test_duty_cycle_budget_is_enforced() -> None:
    clock = Clock()
    budget = DutyCycleBudget(0.01, window_s=20.0, clock=clock)  # 0.2 s on air per 20 s
    rig = Rig("duty", link_kw={"budget": budget})  # the handshake: 77.1 + 51.5 ms
    budget.clock = rig.clock
    assert budget.used_s() == pytest.approx(lora_airtime_s(34) + lora_airtime_s(18))
    p = rig.link.send_velocity(0.3, 0, 0)  # 61.7 ms
    rig.run(1.0, until=lambda: p.done)
    assert p.ok
    with pytest.raises(DutyCycleExceeded, match=r"Velocity .* would exceed 1.0% of 20 s"):
        rig.link.send_velocity(0.4, 0, 0)
    assert rig.link.budget_exhausted and rig.link.stats.budget_refusals == 1
    with pytest.raises(DutyCycleExceeded):
        rig.link.stop()
    rig.run(3.0)  # no heartbeats fit either: the robot stops by its watchdog
    assert rig.robot.mode == Mode.WATCHDOG_STOP
    assert budget.used_s() <= budget.allowed_s
    rig.run(20.0)  # the window has moved on
    p = rig.link.stop()
    rig.run(1.0, until=lambda: p.done)
    assert p.ok


def test_a_restarted_robot_rejects_frames_from_before_its_restart() -> None:
    # No state on disk: the frame's session is gone with the restart, so its tag fails.
    rig = Rig("restart")
    p = rig.link.send_velocity(0.2, 0, 0)
    rig.run(2.0, until=lambda: p.done)
    old = rig.host_port.written[0]
    rig.robot_port.close()
    port = serial.serial_for_url("lorasim://restart?side=robot")
    robot = RobotEndpoint(port, KEY, clock=rig.clock)
    rig.host_port.port.write(old)
    rig.clock.t += 1.0
    robot.poll()
    assert robot.stats.rejected["mac"] == 1 and robot.stats.executed == 0
    assert robot.mode == Mode.IDLE and robot.setpoint == Twist()


def test_threads_in_real_time() -> None:
    lorasim.reset("threads")
    host = serial.serial_for_url("lorasim://threads?side=host&delay=0.01")
    rob = serial.serial_for_url("lorasim://threads?side=robot&delay=0.01")
    link = CommandLink(host, KEY)
    robot = RobotEndpoint(rob, KEY, watchdog_s=1.0)
    link.start()
    robot.start()
    try:
        assert link.wait_session(3.0) and link.session_id == robot.session_id
        p = link.send_velocity(0.25, 0.1, 0.0)
        assert p.wait(3.0) and p.ok
        assert 0.2 < p.latency_s < 1.5
        assert robot.setpoint == Twist(0.25, 0.1, 0.0)
        s = link.request_status()
        assert link.wait(s, 3.0) and s.ok and s.result.mode == Mode.VELOCITY
    finally:
        link.close()
        robot.close()
    time.sleep(1.2)
    robot.poll()
    assert robot.mode == Mode.WATCHDOG_STOP


def test_latency_samples_are_bounded_keeping_the_latest():
    from dynslam.devices.radio.link import LATENCY_SAMPLES, LinkStats

    stats = LinkStats()
    for k in range(LATENCY_SAMPLES + 50):
        stats.latencies_s.append(float(k))
    assert len(stats.latencies_s) == LATENCY_SAMPLES
    assert stats.latencies_s[-1] == LATENCY_SAMPLES + 49
    assert stats.latencies_s[0] == 50
