"""The live loop end to end: `run_live` against a `SimulatedRobot` over 127.0.0.1 TCP (the real
LD-OEM client and emulator) and the simulated LoRa modem (the real CommandLink and
RobotEndpoint), in real time; and its faults: Ctrl-C / stop_event, TCP drops, radio silence.

The lower-level link faults (replayed frames, wrong key, corrupted bytes) are tested in
tests/test_lora_*.py; the lidar client's in tests/test_lidar_client.py.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dynslam.cli.robot import _live_arguments
from dynslam.devices.radio import Mode, lorasim, write_key_file
from dynslam.errors import DynslamError
from dynslam.autonomy.config import AutonomyConfig
from dynslam.live import LiveConfig, run_live, simplify_path
from dynslam.live.config import LidarConfig, LinkConfig, OutputsConfig
from dynslam.live.commander import Commander
from dynslam.live.e2e import run_e2e
from dynslam.navigation import NavStep
from dynslam.perception.slam import Slam
from dynslam.sim.robot import SimulatedRobot

WORLD = Path(__file__).parent / "data" / "e2e-room.toml"
EMPTY_WORLD = Path(__file__).parent / "data" / "e2e-empty-room.toml"
GOAL = (2.5, -0.5)
QUIET = OutputsConfig(status=False, print_summary=False)
#: The live loop's settings for the end-to-end runs: no status line, no summary printed.
E2E = {"config": LiveConfig(outputs=QUIET)}


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "lora.key"
    write_key_file(path)
    return path


def wait_moving(robot: SimulatedRobot, speed: float = 0.3, timeout: float = 15.0, after: float = 0.0) -> bool:
    """Waits until the robot drives (faster than ``speed``) under a command it is guarded for."""
    end = time.monotonic() + timeout
    start = time.monotonic()
    while time.monotonic() < end:
        if time.monotonic() - start >= after and robot.speed() > speed and robot.endpoint.moving:
            return True
        time.sleep(0.02)
    return False


def check_sane(r, loss: float) -> None:
    s = r.live
    assert s.scans > 100 and s.cycles >= s.scans - s.scans_skipped - 1
    assert s.ms_per_cycle < 60
    assert s.paths_sent >= 1 and s.path_frames >= s.paths_sent
    assert s.paths_sent <= s.commands <= s.path_frames + s.velocities_sent + s.stops_sent
    assert s.acked + s.failed + s.preempted <= s.commands
    assert s.frames_sent >= s.commands + s.retries
    assert s.latency_median_ms is not None and 150 < s.latency_median_ms < 1000
    assert s.latency_p95_ms >= s.latency_median_ms and s.latency_max_ms >= s.latency_p95_ms
    assert 0 < s.duty_cycle < 0.25
    assert sum(s.rejected.values()) == 0 and sum(r.robot["rejected"].values()) == 0
    assert s.frames_dropped == 0 and s.stop_acked
    assert r.robot["mode"] == "STOPPED"
    # The robot executed every acknowledged command (and maybe some whose acks were lost).
    assert r.robot["commands_executed"] >= s.acked
    if loss == 0:
        assert s.failed == 0 and s.retries == 0


@pytest.mark.e2e
def test_end_to_end_reaches_the_goal_around_walking_people(key_file: Path) -> None:
    r = run_e2e(WORLD, GOAL, key_file, seed=0, channel="t-e2e", watchdog_s=2.0, max_time=90.0, **E2E)
    s = r.live
    assert s.reason == "goal" and s.goal_reached, s.format()
    assert r.reached, f"robot ended {r.goal_error} m from the goal"
    assert r.robot["collisions"] == 0 and r.robot["min_gap_m"] > 0.1
    assert r.robot["lidar_connections"] == 1 and s.reconnects == 0
    assert r.robot["watchdog_stops"] == 0
    check_sane(r, 0.0)
    # Commands were scheduled, not streamed: far fewer than the cycles.
    assert s.commands < s.cycles / 5


@pytest.mark.e2e
def test_end_to_end_with_20_percent_radio_loss(key_file: Path) -> None:
    r = run_e2e(WORLD, GOAL, key_file, seed=1, loss=0.2, radio_seed=7, channel="t-loss", watchdog_s=2.0,
                max_time=90.0, **E2E)
    s = r.live
    assert s.goal_reached and r.reached, s.format()
    assert r.robot["collisions"] == 0
    check_sane(r, 0.2)
    # Losses were retried; commands got through within the retry budget (4 attempts).
    assert s.retries > 0
    assert s.failed <= 2
    assert s.latency_max_ms < 4 * 2 * 0.35 * 1000 * 1.1  # 4 attempts, time-outs at most 2t


def test_stop_event_mid_run_stops_the_robot_before_returning(key_file: Path) -> None:
    stop = threading.Event()
    seen: dict = {}

    def during(robot: SimulatedRobot) -> None:
        seen["moving"] = wait_moving(robot, after=1.0)
        seen["at"] = robot.pose
        stop.set()

    r = run_e2e(WORLD, GOAL, key_file, channel="t-stop", watchdog_s=2.0, max_time=30.0, stop_event=stop,
                during=during, **E2E)
    s = r.live
    assert seen["moving"]
    assert s.reason == "stopped" and s.stop_acked
    assert r.robot["mode"] == "STOPPED"
    assert not r.reached and math.dist(r.robot["pose"][:2], seen["at"][:2]) < 1.0
    # The robot stood still at the end (its last ticks), not stopped by its watchdog.
    assert np.all(r.truth[-5:, 4:7] == 0.0)
    assert r.robot["watchdog_stops"] == 0


def test_ctrl_c_mid_run_stops_the_robot_first(key_file: Path) -> None:
    # A test run started in the background (`cmd &` in a script) inherits SIGINT ignored, and
    # Python then installs no KeyboardInterrupt handler: the signal would vanish.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    def during(robot: SimulatedRobot) -> None:
        if wait_moving(robot, after=1.0):
            os.kill(os.getpid(), signal.SIGINT)

    try:
        r = run_e2e(WORLD, GOAL, key_file, channel="t-sigint", watchdog_s=2.0, max_time=30.0, during=during, **E2E)
    finally:
        signal.signal(signal.SIGINT, previous)
    s = r.live
    assert s.reason == "interrupted" and s.stop_acked, s.format()
    assert r.robot["mode"] == "STOPPED" and r.robot["watchdog_stops"] == 0
    assert np.all(r.truth[-5:, 4:7] == 0.0)


@pytest.mark.e2e
def test_tcp_drops_mid_frame_and_mid_stream_are_survived(key_file: Path) -> None:
    notes: dict = {}

    def during(robot: SimulatedRobot) -> None:
        emu = robot.emulator
        if not wait_moving(robot, after=1.0):
            return
        emu.drop_after(3, mid_frame=True, fraction=0.4)
        time.sleep(2.5)
        notes["sent_before_second"] = len(emu.sent_counts)
        emu.drop_after(2)  # between two frames
        time.sleep(2.5)
        notes["sent_after"] = len(emu.sent_counts)
        notes["partial"] = list(emu.partial_counts)

    r = run_e2e(WORLD, GOAL, key_file, seed=2, channel="t-tcp", watchdog_s=2.0, max_time=90.0, during=during,
                **E2E)
    s = r.live
    assert s.goal_reached and r.reached, s.format()
    assert r.robot["lidar_connections"] == 3 and s.reconnects == 2 and s.connection_losses == 2
    assert s.frames_truncated >= 1 and s.frames_dropped == 0
    assert notes["sent_after"] > notes["sent_before_second"] + 10  # scans resumed
    # Nothing complete was lost: the client missed only the profile cut mid-frame and the one
    # the device had made when it dropped the connection before sending it; every profile
    # sent whole arrived (the last few may still have been in the socket at shutdown).
    assert len(notes["partial"]) == 1 and s.profiles_missed == 2
    assert r.robot["profiles_streamed"] - 3 <= s.scans <= r.robot["profiles_streamed"]
    assert r.robot["collisions"] == 0


def test_radio_silence_the_robot_stops_within_its_watchdog(key_file: Path) -> None:
    watchdog = 1.0
    stop = threading.Event()
    notes: dict = {}

    def during(robot: SimulatedRobot) -> None:
        if not wait_moving(robot, after=1.5):
            stop.set()
            return
        ch = lorasim.channel("t-silence")
        with ch.cond:
            ch.sides["host"].config.loss = 1.0
            ch.sides["robot"].config.loss = 1.0
        notes["silence"] = time.monotonic()
        notes["speed_at_silence"] = robot.speed()
        end = time.monotonic() + watchdog + 2.0
        while time.monotonic() < end and robot.speed() > 0:
            time.sleep(0.01)
        time.sleep(1.0)
        notes["last_heard"] = robot.endpoint.last_heard
        stop.set()

    # Nobody in the room: the planner never stops for a person, so the frames on the air when the
    # radio falls silent are motion commands and only the watchdog can stop the robot.
    r = run_e2e(EMPTY_WORLD, GOAL, key_file, channel="t-silence", watchdog_s=watchdog, max_time=30.0, stop_event=stop,
                during=during, config=LiveConfig(link=LinkConfig(heartbeat_s=watchdog / 3), stop_timeout=1.0, outputs=QUIET))
    assert "silence" in notes, "the robot never drove"
    truth = r.truth
    last_heard = notes["last_heard"]
    # Frames already on the air when the radio went silent may still arrive (one airtime).
    assert notes["silence"] - 1.0 < last_heard < notes["silence"] + 0.5
    # Moving when the radio fell silent (a frame still on the air may yet have been a stop: the
    # planner stops for people now and then, so the speed after the last frame is not asked).
    assert notes["speed_at_silence"] > 0, "it was moving when the radio fell silent"
    after = truth[truth[:, 0] > last_heard]
    speed = np.hypot(after[:, 4], after[:, 5])
    # Stopped at the first tick past the watchdog time, and stayed stopped to the end (the
    # final stop never arrived either).
    late = after[:, 0] > last_heard + watchdog
    assert late.any() and np.all(speed[late] == 0.0)
    assert np.all(after[late, 6] == 0.0)
    assert r.robot["watchdog_stops"] >= 1 and r.robot["mode"] == "WATCHDOG_STOP"
    assert r.live.reason == "stopped" and not r.live.stop_acked
    assert r.live.failed >= 1


def test_a_live_run_records_its_scans_and_writes_its_map(key_file: Path, tmp_path: Path) -> None:
    from dynslam.cli import main
    from dynslam.io.datasets import CarmenDataset

    log_path, prefix = tmp_path / "run.log.gz", tmp_path / "maps" / "room"
    r = run_e2e(WORLD, GOAL, key_file, channel="t-record", watchdog_s=2.0, max_time=4.0,
                config=LiveConfig(outputs=replace(QUIET, record_path=log_path, map_prefix=prefix)))
    s = r.live
    assert s.reason == "max_time" and s.record_error is None
    assert s.recorded_scans == s.cycles > 20
    assert not log_path.with_name(log_path.name + ".partial").exists()
    scans = list(CarmenDataset(log_path))
    assert len(scans) == s.recorded_scans
    # Each scan with the loop's estimate: the first at the start pose, the last at the final one.
    np.testing.assert_allclose(scans[0].pose, [-4.5, -0.5, 0.0], atol=1e-9)  # the world's sensor pose
    np.testing.assert_allclose(scans[-1].pose, s.final_pose, atol=1e-9)
    assert np.all(np.diff([sc.stamp for sc in scans]) > 0)
    assert {sc.ranges.size for sc in scans} == {720}  # the world's 0.5 degree beams, every one
    assert np.isfinite(scans[5].ranges[scans[5].valid]).all() and scans[5].valid.mean() > 0.9
    assert [Path(f).name for f in s.map_files] == ["room.pgm", "room.yaml", "room.png"]
    assert all(Path(f).stat().st_size > 0 for f in s.map_files)
    assert "resolution: 0.05" in (tmp_path / "maps" / "room.yaml").read_text()
    # The recording can be mapped again offline.
    assert main(["slam", str(log_path), "--out", str(tmp_path / "poses.txt"), "--quiet"]) == 0
    rows = np.loadtxt(tmp_path / "poses.txt", comments="#")
    assert len(rows) == len(scans)
    # SLAM over the recording, anchored at the log's first pose, starts there and ends where
    # the live loop's estimate did.
    np.testing.assert_allclose(rows[0, 1:], [-4.5, -0.5, 0.0], atol=1e-9)
    x, y, _th = rows[-1, 1:]
    assert math.dist((x, y), s.final_pose[:2]) < 0.05


def test_a_scan_the_log_cannot_hold_is_left_out_and_a_write_error_ends_only_the_recording(tmp_path: Path) -> None:
    from dynslam.io.datasets import CarmenDataset, Scan
    from dynslam.live.outputs import Recorder

    def scan(stamp: float, angles: list[float], origin: str) -> Scan:
        return Scan(ranges=np.full(len(angles), 2.0), angles=np.array(angles), stamp=stamp, range_max=30.0,
                    origin=origin)

    rec = Recorder(tmp_path / "r.log")
    rec.add(scan(1.0, [0.0, 0.1, 0.2], "p#1"), np.array([1.0, 2.0, 0.5]))
    rec.add(scan(2.0, [0.0, 0.1, 0.5], "p#2"), np.zeros(3))  # not evenly spaced
    rec.add(scan(3.0, [0.0, 0.1, 0.2], "p#3"), np.array([1.5, 2.0, 0.5]))
    rec.close()
    assert rec.written == 2 and rec.left_out == 1
    assert rec.error is not None and "p#2" in rec.error and "not uniformly spaced" in rec.error
    back = list(CarmenDataset(tmp_path / "r.log"))
    assert [s.stamp for s in back] == [1.0, 3.0]
    np.testing.assert_allclose(back[1].pose, [1.5, 2.0, 0.5])
    # A directory that is not there: no recording, an error naming the file, no exception.
    missing = Recorder(tmp_path / "no" / "such" / "r.log")
    missing.add(scan(1.0, [0.0, 0.1], "p#1"), np.zeros(3))
    missing.close()
    assert missing.written == 0 and missing.error is not None and "r.log" in missing.error


# -- pieces ------------------------------------------------------------------------------------


class _FakePending:
    def __init__(self) -> None:
        self.done = True
        self.ok = True
        self.error = None


class _FakeStats:
    watchdog_stops_seen = 0


class _FakeLink:
    def __init__(self) -> None:
        self.sent: list[tuple] = []
        self.stats = _FakeStats()

    def send_waypoints(self, points, path_id=None):
        self.sent.append(("path", [tuple(p) for p in points]))
        return [_FakePending()]

    def send_velocity(self, vx, vy, omega):
        self.sent.append(("velocity", (vx, vy, omega)))
        return _FakePending()

    def stop(self):
        self.sent.append(("stop",))
        return _FakePending()


def _step(path=None, velocity=(0.0, 0.0), stopped=False, evasive=False, replan=None) -> NavStep:
    return NavStep(velocity, None if path is None else np.asarray(path, float), replan, stopped, evasive)


def test_commander_schedules_paths_stops_and_rate_limited_velocities() -> None:
    link = _FakeLink()
    c = Commander(link, LiveConfig())
    pose = np.array([0.0, 0.0, 0.0])
    line = np.column_stack([np.linspace(0, 5, 101), np.zeros(101)])
    c.update(_step(line, replan="start"), pose, 0.0)
    # The path ahead of the robot (points within 0.25 m of it left out), simplified.
    assert link.sent[-1][0] == "path"
    np.testing.assert_allclose(link.sent[-1][1], [(0.3, 0.0), (5.0, 0.0)])
    c.update(_step(line, replan="map"), pose, 2.0)  # the same path: nothing sent
    assert len(link.sent) == 1 and c.paths_kept == 1
    bent = line.copy()
    bent[40:60, 1] = 0.6  # a detour: sent again
    c.update(_step(bent, replan="object"), pose, 3.0)
    assert len(link.sent) == 2 and link.sent[-1][0] == "path" and len(link.sent[-1][1]) > 2
    c.update(_step(bent, stopped=True), pose, 3.1)  # the 0.5 m rule: at once
    assert link.sent[-1] == ("stop",)
    c.update(_step(bent, stopped=True), pose, 3.2)  # already stopped
    assert len(link.sent) == 3
    # Evasive velocities (world frame in, body frame out): at most one every 0.7 s, and only
    # when changed by more than 0.1 m/s.
    pose = np.array([0.0, 0.0, math.pi / 2])
    c.update(_step(bent, velocity=(0.5, 0.0), evasive=True), pose, 4.0)
    kind, (vx, vy, om) = link.sent[-1]
    assert kind == "velocity" and abs(vx) < 1e-9 and abs(vy + 0.5) < 1e-9 and om == 0.0
    assert c.executing_velocity() == (0.5, 0.0)
    c.update(_step(bent, velocity=(0.6, 0.1), evasive=True), pose, 4.3)  # too soon, a small change
    c.update(_step(bent, velocity=(0.55, 0.0), evasive=True), pose, 5.0)  # too small a change
    assert len(link.sent) == 4
    # The navigator commits to what the robot executes, not to what it chose since.
    assert c.executing_velocity() == (0.5, 0.0)
    c.update(_step(bent, velocity=(0.0, 0.5), evasive=True), pose, 5.1)
    assert len(link.sent) == 5 and link.sent[-1][0] == "velocity"
    c.update(_step(bent), pose, 5.5)  # back to the path: waits for the interval
    assert len(link.sent) == 5
    c.update(_step(bent), pose, 5.9)
    assert link.sent[-1][0] == "path" and c.executing_velocity() is None
    # A failed command or a watchdog stop makes the path go out again.
    link.stats.watchdog_stops_seen = 1
    c.update(_step(bent), pose, 7.0)
    assert link.sent[-1][0] == "path" and len(link.sent) == 7
    c.update(_step(None), pose, 8.0)  # no path: stop
    assert link.sent[-1] == ("stop",)
    assert c.stale_stops == 0


def test_a_step_aside_that_cannot_be_sent_yet_stops_the_robot_at_once() -> None:
    link = _FakeLink()
    c = Commander(link, LiveConfig())
    # Heading +90 degrees: world (0.5, 0) is body (0, -0.5).
    pose = np.array([0.0, 0.0, math.pi / 2])
    c.update(_step(velocity=(0.5, 0.0), evasive=True), pose, 0.0)
    assert link.sent[-1][0] == "velocity" and link.sent[-1][1] == pytest.approx((0.0, -0.5, 0.0))
    # 0.3 s later the walker has moved and the step aside turns round; the interval is not up,
    # so the robot is stopped rather than left executing the old one.
    c.update(_step(velocity=(-0.5, 0.0), evasive=True), pose, 0.3)
    assert link.sent[-1] == ("stop",) and c.stale_stops == 1 and c.executing_velocity() is None
    c.update(_step(velocity=(-0.5, 0.0), evasive=True), pose, 0.5)  # still too soon: nothing
    assert len(link.sent) == 2
    c.update(_step(velocity=(-0.5, 0.0), evasive=True), pose, 0.8)  # then the new one
    assert link.sent[-1][0] == "velocity" and link.sent[-1][1] == pytest.approx((0.0, 0.5, 0.0))
    # A sideways turn of the same speed, where going on is as near as standing: no stop.
    c.update(_step(velocity=(-0.35, 0.35), evasive=True), pose, 1.0)
    assert len(link.sent) == 3
    # Along a path, what the robot executes is its measured (world-frame) velocity.
    line = np.column_stack([np.zeros(51), np.linspace(0, 5, 51)])
    c.update(_step(line), pose, 2.0)
    assert link.sent[-1][0] == "path"
    c.update(_step(line, velocity=(0.05, 0.55), evasive=True), pose, 2.2, velocity=(0.0, 0.6))
    assert len(link.sent) == 4  # close to what it does: wait for the interval
    c.update(_step(line, velocity=(0.0, 0.6), evasive=True), pose, 2.25, velocity=(0.0, 0.1))
    assert len(link.sent) == 4  # only slower than wanted (starting off): wait too
    c.update(_step(line, velocity=(0.6, 0.0), evasive=True), pose, 2.3, velocity=(0.0, 0.6))
    assert link.sent[-1] == ("stop",) and c.stale_stops == 2


def test_a_stale_step_aside_stops_while_a_command_is_in_flight_and_retries_a_refused_stop() -> None:
    from dynslam.devices.radio import DutyCycleExceeded

    link = _FakeLink()
    c = Commander(link, LiveConfig())
    pose = np.array([0.0, 0.0, 0.0])
    in_flight = _FakePending()
    in_flight.done = False
    link.send_velocity = lambda vx, vy, om: (link.sent.append(("velocity", (vx, vy, om))), in_flight)[1]
    c.update(_step(velocity=(0.5, 0.0), evasive=True), pose, 0.0)
    # Long past the interval, but the velocity is still being retried: stop meanwhile.
    c.update(_step(velocity=(-0.5, 0.0), evasive=True), pose, 5.0)
    assert link.sent[-1] == ("stop",) and c.stale_stops == 1

    refusing = _FakeLink()
    c = Commander(refusing, LiveConfig())
    c.update(_step(velocity=(0.5, 0.0), evasive=True), pose, 0.0)

    def refuse():
        raise DutyCycleExceeded("budget used up", airtime_s=0.05, used_s=36.0, allowed_s=36.0, retry_after_s=1.0)

    refusing.stop = refuse
    c.update(_step(velocity=(-0.5, 0.0), evasive=True), pose, 0.3)
    # Not sent, not counted, and the robot is still believed to execute the old velocity, so
    # the next cycle tries again.
    assert c.stale_stops == 0 and c.budget_refusals == 1 and c.executing_velocity() == (0.5, 0.0)
    refusing.stop = lambda: (refusing.sent.append(("stop",)), _FakePending())[1]
    c.update(_step(velocity=(-0.5, 0.0), evasive=True), pose, 0.4)
    assert refusing.sent[-1] == ("stop",) and c.stale_stops == 1

    # Off, the robot keeps the old command until the interval is up.
    link2 = _FakeLink()
    c2 = Commander(link2, LiveConfig(stale_stop_change=None))
    c2.update(_step(velocity=(0.5, 0.0), evasive=True), pose, 0.0)
    c2.update(_step(velocity=(-0.5, 0.0), evasive=True), pose, 0.3)
    assert len(link2.sent) == 1 and c2.stale_stops == 0


def test_the_run_ends_only_with_the_robot_standing_at_the_goal() -> None:
    link = _FakeLink()
    c = Commander(link, LiveConfig())
    goal = (2.5, -0.5)
    c.update(_step([goal]), np.array([2.53, -0.76, 0.0]), 30.0)  # the goal alone, sent
    assert link.sent[-1] == ("path", [goal])
    # It overshot and, turning back, stands for a moment 0.46 m past the goal: not yet.
    assert not c.rests_at(goal, np.array([2.55, -0.04, 0.0]), 0.0, 31.4, 0.3)
    assert not c.rests_at(goal, np.array([2.51, -0.48, 0.0]), 0.2, 32.5, 0.3)  # still moving
    assert not c.rests_at(goal, np.array([2.51, -0.48, 0.0]), 0.0, 30.5, 0.3)  # just sent
    assert c.rests_at(goal, np.array([2.51, -0.48, 0.0]), 0.0, 32.5, 0.3)


def test_the_last_bit_to_the_goal_keeps_the_0_5_m_rule_and_the_steps_aside() -> None:
    from dynslam.live.commander import settle

    link = _FakeLink()
    c = Commander(link, LiveConfig())
    goal = (2.5, -0.5)
    here = np.array([2.3, -0.5, 0.0])
    assert not settle(c, _step(), goal, here, 0.0, (0.2, 0.0), 0.2, 0.3)
    assert link.sent[-1] == ("path", [goal])  # the goal alone
    # A walker steps in: the 0.5 m rule stops the robot at once, and it does not count as resting.
    assert not settle(c, _step(stopped=True), goal, here, 0.2, (0.2, 0.0), 0.2, 0.3)
    assert link.sent[-1] == ("stop",)
    assert not settle(c, _step(velocity=(0.0, 0.5), evasive=True), goal, here, 2.0, (0.0, 0.0), 0.0, 0.3)
    assert link.sent[-1] == ("velocity", (0.0, 0.5, 0.0))
    # Clear again: the goal goes out again, and the robot rests there a second after.
    assert not settle(c, _step(), goal, here, 3.0, (0.0, 0.0), 0.0, 0.3)
    assert link.sent[-1] == ("path", [goal])
    assert settle(c, _step(), goal, np.array([2.48, -0.5, 0.0]), 4.5, (0.0, 0.0), 0.0, 0.3)


def test_the_summary_formats_whatever_way_the_run_ended() -> None:
    from dynslam.live import LiveSummary

    # Interrupted before the goal, explore mode, and at the goal: each a summary, no error.
    assert "goal not reached" in LiveSummary(reason="interrupted", goal_reached=False).format()
    assert "goal -," in LiveSummary(reason="explored").format()
    done = LiveSummary(reason="goal", goal_reached=True, time_to_goal_s=21.25, latency_median_ms=250.0,
                       latency_p95_ms=900.0, latency_max_ms=1200.0, final_pose=(2.5, -0.5, 0.0))
    text = done.format()
    assert "goal reached in 21.2 s" in text and "250 / 900 / 1200 ms" in text and "(2.50, -0.50)" in text


def test_simplify_path_keeps_corners_within_tolerance() -> None:
    pts = np.array([[0, 0], [1, 0.01], [2, 0], [2, 1], [2, 2.0]])
    out = simplify_path(pts, 0.05)
    np.testing.assert_allclose(out, [[0, 0], [2, 0], [2, 2]])
    assert len(simplify_path(pts[:1], 0.05)) == 1


def test_slam_can_forget_its_scans() -> None:
    from dynslam.sim import load_simulator, to_scan

    sim = load_simulator(str(WORLD), 0)
    keep, forget = Slam(), Slam(keep_scans=False)
    for _ in range(3):
        s = sim.step()
        scan = to_scan(sim, s, np.asarray(sim.angles))
        a, b = keep.update(scan), forget.update(scan)
        np.testing.assert_allclose(a, b)
    assert len(keep.taken) == 3 and forget.taken == ()
    with pytest.raises(DynslamError, match="keep_scans"):
        forget.occupancy_map()
    keep.occupancy_map()


def test_command_line_arguments(key_file: Path) -> None:
    from dynslam.cli.robot import _sim_robot_arguments

    p = argparse.ArgumentParser()
    _live_arguments(p)
    args = p.parse_args(["--lidar", "127.0.0.1:5000", "--radio", "lorasim://x?side=host", "--key-file",
                         str(key_file), "--goal", "1,2"])
    assert args.goal == "1,2" and not args.explore
    assert args.record is None and args.map is None
    more = p.parse_args(["--lidar", "h:1", "--radio", "r", "--explore", "--record", "run.log.gz", "--map", "out/hall"])
    assert more.record == Path("run.log.gz") and more.map == Path("out/hall")
    with pytest.raises(SystemExit):
        p.parse_args(["--lidar", "h:1", "--radio", "r"])  # neither --goal nor --explore
    q = argparse.ArgumentParser()
    _sim_robot_arguments(q)
    a = q.parse_args(["--radio", "lorasim://x?side=robot", "--world", str(WORLD), "--duration", "0.5"])
    assert a.watchdog == 2.0 and a.lidar_port == 49152
    from dynslam.cli.robot import _cmd_live as live_run

    bad = p.parse_args(["--lidar", "nohost", "--radio", "r", "--goal", "1,2"])
    with pytest.raises(DynslamError, match="HOST:PORT"):
        live_run(bad)


@pytest.mark.parametrize("bad", [math.nan, -0.1, math.inf])
def test_a_bad_stale_stop_change_is_an_error_naming_it(key_file: Path, bad: float) -> None:
    cfg = LiveConfig(link=LinkConfig(radio_url="lorasim://t-bad?side=host", key_file=key_file),
                     autonomy=AutonomyConfig(mode="goal", goal=(1.0, 1.0)), stale_stop_change=bad, outputs=QUIET)
    with pytest.raises(DynslamError, match="stale_stop_change"):
        run_live(cfg)


def test_unreachable_lidar_ends_the_run_with_an_error(key_file: Path) -> None:
    lorasim.reset("t-nolidar")
    cfg = LiveConfig(lidar=LidarConfig(host="127.0.0.1", port=1, connect_timeout=0.2),
                     link=LinkConfig(radio_url="lorasim://t-nolidar?side=host", key_file=key_file),
                     autonomy=AutonomyConfig(mode="goal", goal=(1.0, 1.0)), stop_timeout=0.3, outputs=QUIET)
    s = run_live(cfg)
    assert s.reason == "error" and "lidar" in (s.error or "") and not s.stop_acked
    lorasim.reset("t-nolidar")
    # Even a failed run's summary holds the settings it ran with, and they read back as such.
    again = LiveConfig.from_dict(s.config)
    assert again.to_dict() == cfg.to_dict() and again.lidar.port == 1 and again.autonomy.goal == (1.0, 1.0)


def test_a_lidar_port_out_of_range_is_refused_before_anything_starts() -> None:
    from dynslam.cli.robot import _host_port
    from dynslam.errors import DynslamError

    assert _host_port("10.0.0.2:2111") == ("10.0.0.2", 2111)
    for bad in ("h:0", "h:99999", "h:-1"):
        with pytest.raises(DynslamError, match="out of 1..65535"):
            _host_port(bad)
