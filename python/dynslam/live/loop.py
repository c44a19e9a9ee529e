"""The live loop on a real (or simulated) robot: LD-OEM scans over TCP -> SLAM -> detection and
tracking -> navigation -> commands over the LoRa link, with rerun, a status line and a clean
shutdown.

:func:`run_live` runs each scan through the same :class:`~dynslam.autonomy.Cycle` as the
simulator's loop (:func:`dynslam.sim.closed_loop.run`): SLAM (the world pose is
``compose(start, slam_pose)``), the detector, the occupancy grid (dynamic returns left out),
the navigator's map (rebuilt every ``map_period``) and the
:class:`~dynslam.navigation.Navigator`, with the velocity estimated from the last poses and the
step aside the commander got through as what the robot executes. Scans come from :class:`~dynslam.devices.lidar.LdOemClient`, which reconnects by
itself; commands go through :class:`~dynslam.devices.radio.CommandLink` polled in a background thread.

What is sent over LoRa, and when, is :mod:`dynslam.live.commander`'s.

Shutdown (Ctrl-C, ``stop_event``, goal reached, ``max_time``): a ``stop()`` is sent and its
acknowledgement awaited (at most ``stop_timeout`` s, sending it again if all its retries are
lost; if it never gets through, the link's heartbeats end and the robot's watchdog stops it), then the lidar stream is stopped and
everything closed, and the :class:`LiveSummary` is printed (``print_summary``).

The status line (stderr) is rewritten in place (``\\r``) on a terminal, else printed every
``status_interval`` seconds.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable, TextIO, TypedDict

import numpy as np

from dynslam.errors import DynslamError
from dynslam.geometry import pose_tuple
from dynslam.live.commander import Commander, settle
from dynslam.live.config import LiveConfig
from dynslam.live.outputs import Recorder, StatusLine, write_map
from dynslam.live.summary import LiveSummary

__all__ = ["run_live"]

log = logging.getLogger("dynslam.live")


def _percentile_ms(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q) * 1000.0) if values else None


class _LoopState(TypedDict):
    """What the loop last saw, for the status line and the supervisor thread."""

    pose: np.ndarray
    objects: int
    lag: float
    speed: float


def run_live(
    config: LiveConfig,
    stop_event: threading.Event | None = None,
    on_cycle: Callable[[Any], None] | None = None,
    *,
    status_stream: TextIO | None = None,
) -> LiveSummary:
    """Runs the live loop until the goal is reached (or exploration is complete), ``max_time``,
    ``stop_event`` is set, or Ctrl-C; stops the robot (waiting for the acknowledgement) before
    it returns. ``on_cycle`` receives every cycle's :class:`~dynslam.records.CycleRecord`;
    ``status_stream`` is where the status line goes (default stderr)."""
    import serial

    from dynslam.autonomy.cycle import Cycle
    from dynslam.devices.lidar import LdOemClient
    from dynslam.devices.lidar.protocol import LidarConnectionError, LidarError
    from dynslam.devices.radio import CommandLink, DutyCycleBudget, DutyCycleExceeded, LinkError, load_key
    import dynslam.devices.radio  # noqa: F401 - registers lorasim://
    from dynslam.records import GridSnapshot, RunRecord

    cfg = config
    # Before anything starts: a bad setting must not leave the radio link running.
    cfg.validate()
    lidar, radio, outputs = cfg.lidar, cfg.link, cfg.outputs
    nav_cfg = cfg.autonomy.navigation
    goal = cfg.autonomy.goal_point()
    stop_event = stop_event or threading.Event()
    key = load_key(radio.key_file)
    start = np.array(cfg.start, dtype=np.float64)

    summary = LiveSummary(config=cfg.to_dict())
    status = StatusLine(sys.stderr if status_stream is None else status_stream, outputs.status_interval) \
        if outputs.status else StatusLine(None, 1.0)

    recorder = None if outputs.record_path is None else Recorder(outputs.record_path)
    viz: Any = None
    if outputs.rerun_path is not None or outputs.rerun_spawn:
        from dynslam.viz.rerun import RerunVisualizer

        viz = RerunVisualizer(path=outputs.rerun_path, spawn=outputs.rerun_spawn, app_id="dynslam-live")
        viz.begin(f"dynslam live: {lidar.host}:{lidar.port}", None)

    port = serial.serial_for_url(radio.radio_url, baudrate=radio.baudrate, timeout=0)
    link = CommandLink(
        port, key, retries=radio.retries, heartbeat_s=radio.heartbeat_s,
        budget=DutyCycleBudget(radio.duty_cycle, 3600.0), sf=radio.sf, bw_hz=radio.bw_hz,
        baudrate=radio.baudrate,
    )
    link.start()
    commander = Commander(link, cfg)
    client = LdOemClient(
        lidar.host, lidar.port, connect_timeout=lidar.connect_timeout,
        reply_timeout=lidar.reply_timeout, stream_timeout=lidar.stream_timeout,
        backoff_initial=lidar.backoff_initial, backoff_max=lidar.backoff_max,
        range_min=lidar.range_min, range_max=lidar.range_max,
    )

    cycle = Cycle(cfg.autonomy, start)
    navigator, grid = cycle.navigator, cycle.grid

    t_start = time.monotonic()
    last_scan = [t_start]
    state: _LoopState = {"pose": start.copy(), "objects": 0, "lag": 0.0, "speed": 0.0}
    cycle_ms: deque[float] = deque(maxlen=20_000)
    trajectory: deque[np.ndarray] = deque(maxlen=100_000)
    done = threading.Event()  # the main loop is over (for the supervisor)

    def supervise() -> None:
        """Stops a blind robot; wakes the reader when asked to stop during a lidar outage."""
        while not done.wait(0.05):
            quiet = time.monotonic() - last_scan[0]
            if quiet > lidar.scan_timeout and commander.halt("no scans"):
                summary.lidar_stops += 1
                log.warning("no scan for %.1f s: robot stopped", quiet)
            if stop_event.is_set() and quiet > 0.3:
                client.close()  # ends a blocked scans() (a lidar outage)
                return

    supervisor = threading.Thread(target=supervise, name="live-supervisor", daemon=True)

    def status_text() -> str:
        p = state["pose"]
        st = link.stats
        lat = f"{1000 * st.latencies_s[-1]:.0f}" if st.latencies_s else "-"
        to_goal = f" goal {math.dist(p[:2], navigator.goal):.1f} m" if navigator.goal is not None else ""
        elapsed = max(time.monotonic() - t_start, 1e-9)
        return (
            f"t {elapsed:6.1f} s | scans {summary.scans} | pose ({p[0]:6.2f}, {p[1]:6.2f}){to_goal} "
            f"| {state['speed']:.2f} m/s | objects {state['objects']} | {commander.state} "
            f"| cmds {st.commands} ack {st.acked} fail {st.failed} retry {st.retries} lat {lat} ms "
            f"| duty {100 * st.airtime_s / elapsed:.1f} % | lidar reconn {client.stats.reconnects}"
        )

    # Scan time: the device's stamps, re-based on the host's clock when they jump (a device
    # reset, a long outage, the u16 clock's wrap unseen).
    stamp_base = None
    last_stamp = -math.inf
    last_mono = 0.0
    delay_min = math.inf
    goal_time: float | None = None
    settle_since: float | None = None
    # The step aside the robot executes, which the velocity check commits to: while the loop
    # commands the robot, the last one the commander got through the radio (about one velocity
    # every half second passes), else the last one chosen.
    executing: tuple[float, float] | None = None
    stamp = 0.0
    try:
        try:
            client.connect()
            client.start_streaming(lidar.motor_hz)
        except (LidarError, OSError) as e:
            raise DynslamError(f"lidar {lidar.host}:{lidar.port}: {e}") from e
        supervisor.start()
        summary.reason = "stopped"
        for scan in client.scans():
            mono = time.monotonic()
            last_scan[0] = mono
            summary.scans += 1
            if stop_event.is_set():
                summary.reason = "stopped"
                break
            if cfg.max_time is not None and mono - t_start >= cfg.max_time:
                summary.reason = "max_time"
                break
            # Stamps and lag.
            if stamp_base is None:
                stamp_base = -scan.stamp
            s_t = scan.stamp + stamp_base
            expected = last_stamp + (mono - last_mono) if last_stamp > -math.inf else s_t
            if last_stamp > -math.inf and (s_t <= last_stamp or abs(s_t - expected) > 0.5):
                stamp_base = max(expected, last_stamp + 1e-3) - scan.stamp
                s_t = scan.stamp + stamp_base
                delay_min = math.inf
            delay = mono - s_t
            delay_min = min(delay_min, delay)
            lag = delay - delay_min
            state["lag"] = lag
            if lag > lidar.max_lag:
                summary.scans_skipped += 1
                last_stamp, last_mono = s_t, mono
                continue
            scan.stamp = s_t
            last_stamp, last_mono = s_t, mono
            stamp = s_t

            t0 = time.perf_counter()
            record = cycle.step(scan, stamp, None, executing)
            step = cycle.decision
            assert step is not None  # set by every step
            pose = np.asarray(record.pose, dtype=np.float64)
            measured = record.velocity
            if recorder is not None:
                recorder.add(scan, pose)
            reached = goal is not None and math.dist(pose[:2], goal) <= nav_cfg.goal_tolerance
            if reached and goal_time is None:
                goal_time = mono - t_start
                log.info("goal reached at %.1f s", goal_time)
            if goal_time is None and not navigator.finished:
                commander.update(step, pose, mono, measured)
                executing = commander.executing_velocity()
            else:
                executing = step.velocity if step.evasive else None
            elapsed_ms = (time.perf_counter() - t0) * 1000.0
            cycle_ms.append(elapsed_ms)

            state["pose"] = pose
            state["objects"] = len(record.objects)
            state["speed"] = float(np.hypot(*measured))
            summary.evasive_cycles += bool(step.evasive)
            if record.index % 10 == 0:
                trajectory.append(pose.copy())
            if viz is not None:
                viz.log_cycle(record)
            if on_cycle is not None:
                on_cycle(record)
            summary.cycles = record.index + 1
            status.maybe(status_text)

            if cfg.finish_on_goal and (goal_time is not None or navigator.finished):
                # The robot drives the last bit to the goal itself (a path ending there: the
                # one it follows, or the goal alone) and stops there; then the run ends. The
                # 0.5 m rule and the steps aside still hold on the way.
                if settle_since is None:
                    settle_since = mono
                if goal is None:
                    commander.halt("explored")
                    at_rest = state["speed"] < 0.05
                else:
                    at_rest = settle(commander, step, goal, pose, mono, measured, state["speed"],
                                      nav_cfg.goal_tolerance)
                if at_rest or mono - settle_since > 5.0:
                    summary.reason = "goal" if goal_time is not None else "explored"
                    break
        else:
            summary.reason = "stopped" if stop_event.is_set() else "lidar"
    except KeyboardInterrupt:
        summary.reason = "interrupted"
    except LidarConnectionError as e:
        summary.reason = "lidar"
        summary.error = str(e)
    except Exception as e:  # noqa: BLE001 - the robot must be stopped whatever happened
        summary.reason = "error"
        summary.error = f"{type(e).__name__}: {e}"
        log.exception("live loop failed")
    finally:
        done.set()
        status.end()
        # 1. Stop the robot and wait (bounded) for the acknowledgement.
        try:
            with commander.lock:
                p = link.stop()
                commander.stops_sent += 1
                commander.state = "stopped"
            end = time.monotonic() + cfg.stop_timeout
            while not p.ok and time.monotonic() < end:
                p.wait(0.05)
                if p.done and not p.ok and time.monotonic() < end:  # all retries lost: again
                    p = link.stop()
                    commander.stops_sent += 1
            summary.stop_acked = bool(p.ok)
            if not p.ok:
                log.warning("the final stop was not acknowledged (%s)", p.error or "time-out")
        except (DutyCycleExceeded, LinkError) as e:
            log.warning("final stop not sent: %s", e)
        except KeyboardInterrupt:
            log.warning("interrupted while waiting for the stop's acknowledgement")
        # 2. Stop the lidar stream; 3. close everything.
        try:
            client.close()
        except Exception as e:  # noqa: BLE001
            log.debug("lidar close: %s", e)
        if supervisor.is_alive():
            supervisor.join(1.0)
        link.close()
        try:
            port.close()
        except Exception:  # noqa: BLE001
            pass
        if recorder is not None:
            recorder.close()
            summary.recorded_scans = recorder.written
            summary.record_left_out = recorder.left_out
            summary.record_error = recorder.error

    # The summary.
    summary.elapsed_s = time.monotonic() - t_start
    st = link.stats
    cs = client.stats
    summary.reconnects = cs.reconnects
    summary.connection_losses = cs.connection_losses
    summary.frames_dropped = cs.frames_dropped
    summary.frames_truncated = cs.frames_truncated
    summary.profiles_missed = cs.profiles_missed
    summary.garbage_bytes = cs.garbage_bytes
    summary.commands = st.commands
    summary.acked = st.acked
    summary.failed = st.failed
    summary.preempted = st.preempted
    summary.frames_sent = st.sent
    summary.retries = st.retries
    summary.heartbeats = st.heartbeats
    summary.rejected = dict(st.rejected)
    summary.watchdog_stops_seen = st.watchdog_stops_seen
    summary.paths_sent = commander.paths_sent
    summary.path_frames = commander.path_frames
    summary.paths_kept = commander.paths_kept
    summary.velocities_sent = commander.velocities_sent
    summary.stops_sent = commander.stops_sent
    summary.stale_stops = commander.stale_stops
    lats = list(st.latencies_s)
    summary.latency_median_ms = _percentile_ms(lats, 50)
    summary.latency_p95_ms = _percentile_ms(lats, 95)
    summary.latency_max_ms = max(lats) * 1000.0 if lats else None
    summary.airtime_s = st.airtime_s
    summary.duty_cycle = st.airtime_s / max(summary.elapsed_s, 1e-9)
    summary.budget_used = link.budget.fraction_used()
    summary.stops = navigator.stops
    summary.replans = dict(navigator.replans)
    summary.goal_reached = None if goal is None else goal_time is not None
    summary.time_to_goal_s = goal_time
    summary.final_pose = pose_tuple(state["pose"])
    if cycle_ms:
        summary.ms_per_cycle = float(np.mean(cycle_ms))
        summary.ms_per_cycle_p95 = float(np.percentile(cycle_ms, 95))
    if outputs.map_prefix is not None:
        summary.map_files = write_map(Path(outputs.map_prefix), grid)
    if viz is not None:
        try:
            viz.finish(
                RunRecord(
                    grid=GridSnapshot(grid.classify(), grid.origin, grid.resolution),
                    trajectory=np.array(trajectory).reshape(-1, 3),
                    true_trajectory=None,
                    mover_tracks={},
                    object_centers=np.zeros((0, 2)),
                    object_tracks=np.zeros(0, dtype=np.int64),
                    goals=list(navigator.goal_history),
                    stops=list(navigator.stop_points),
                    # The settings are in the summary file, not in the viewer's text.
                    metrics={k: v for k, v in summary.to_dict().items() if k != "config"},
                    title="dynslam live",
                )
            )
        finally:
            viz.close()
    if outputs.print_summary:
        print(summary.format(), file=sys.stderr if status_stream is None else status_stream, flush=True)
    return summary
