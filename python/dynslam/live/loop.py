"""The live loop on a real (or simulated) robot: LD-OEM scans over TCP -> SLAM -> detection and
tracking -> navigation -> commands over the LoRa link, with rerun, a status line and a clean
shutdown.

:func:`run_live` runs each scan through the same :class:`~dynslam.pipeline.Perception` as the
simulator's loop (:func:`dynslam.closed_loop.run`): SLAM (the world pose is
``compose(start, slam_pose)``), the detector, the occupancy grid (dynamic returns left out) and
the navigator's map (rebuilt every ``map_period``), then the
:class:`~dynslam.navigation.Navigator`. Scans come from :class:`~dynslam.lidar.LdOemClient`, which reconnects by
itself; commands go through :class:`~dynslam.robot.CommandLink` polled in a background thread.

**What is sent over LoRa, and when** (the radio carries about 1.5 velocity frames a second at
SF7 within a 10 % duty cycle, so the loop never streams set-points; the robot follows paths
itself with :meth:`dynslam.robot.RobotEndpoint.velocity_for`):

* *Waypoints* (``send_waypoints``) — the navigator's path ahead of the robot, simplified
  (Douglas-Peucker, ``path_tolerance``) to at most ``max_waypoints`` points (9: one frame,
  113 ms on air), in the world frame. Sent when the robot is not following a path and should
  (start, after a stop, after an evasive move, after a failed command or a watchdog stop the
  link reported) and when the path the navigator follows now differs from the one the robot has
  by more than ``resend_distance`` (a re-plan that changed something), or when a truncated path
  is nearly used up. Re-plans that give the same path send nothing. Once the estimate is within
  the goal tolerance, the goal alone is sent if the robot's path does not end there; the run
  ends when the robot rests there.
* *Stop* (``stop``) — at once (pre-empting whatever is queued or in flight; those commands
  count as pre-empted, not failed) when the navigator's 0.5 m rule holds the robot, when there
  is no path, when no scan came for ``scan_timeout`` seconds (a blind robot must not drive),
  when a step aside cannot be sent yet and the robot does something else (below), and at
  shutdown.
* *Velocity* (``send_velocity``, body frame) — only for the navigator's evasive moves (the
  velocity check stepping out of a walker's way), at most one every ``command_interval``
  seconds and only when it changed by more than ``velocity_change`` m/s (or on entering the
  evasive move). One that must wait (the interval, or a command in flight) and differs by more
  than ``stale_stop_change`` m/s from what the robot executes, where standing is nearer it,
  stops the robot meanwhile (``stale_stops``): under loss a velocity can take a second or two
  to get through, and the walker it was chosen against has moved by then.
* Any other command (waypoints, velocity) waits ``command_interval`` after the one before, and
  while the previous one is still in flight (stop-and-wait, retries under loss), so that
  commands never pile up in the link's queue.
* *Heartbeats* — the link sends one whenever it has sent nothing for ``heartbeat_s`` while the
  robot should move (keep it at most a third of the robot's watchdog). At SF7 a heartbeat is
  51 ms on air: every 0.65 s that is 7.9 % duty cycle by itself, which is why the robot's
  watchdog should not be shorter than about 2 s on a 10 % sub-band. When a command fails (all
  retries lost) the link stops the heartbeats, the robot's watchdog stops it, and the loop
  sends the path again.

Shutdown (Ctrl-C, ``stop_event``, goal reached, ``max_time``): a ``stop()`` is sent and its
acknowledgement awaited (at most ``stop_timeout`` s, sending it again if all its retries are
lost; if it never gets through, the link's heartbeats end and the robot's watchdog stops it), then the lidar stream is stopped and
everything closed, and the :class:`LiveSummary` is printed (``print_summary``).

The status line (stderr) is rewritten in place (``\\r``) on a terminal, else printed every
``status_interval`` seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, TextIO, TypedDict

import numpy as np

from dynslam.detection import DetectorConfig
from dynslam.errors import DynslamError
from dynslam.geometry import pose_tuple, rotate
from dynslam.navigation import NavigationConfig, NavStep

__all__ = ["LiveConfig", "LiveSummary", "add_arguments", "run", "run_live", "simplify_path"]

log = logging.getLogger("dynslam.live")


@dataclass
class LiveConfig:
    """One live run."""

    #: The LD-OEM's address.
    lidar_host: str = "192.168.1.10"
    lidar_port: int = 49152
    #: The host's modem: a serial device or a pyserial URL (``lorasim://name?side=host``).
    radio_url: str = "/dev/ttyUSB0"
    baudrate: int = 9600
    #: The link key file (mode 0600); None: ``$DYNSLAM_LORA_KEY`` or ``$DYNSLAM_LORA_KEY_FILE``.
    key_file: str | Path | None = None
    #: "goal" (drive to ``goal``) or "explore" (frontiers until none is reachable).
    mode: Literal["goal", "explore"] = "goal"
    goal: tuple[float, float] | None = None
    #: The lidar's pose (x, y, theta) in the world frame at the start (the frame of the goal and
    #: of the waypoints sent to the robot).
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Motor speed to ask for (None: the device's flash setting).
    motor_hz: int | None = None
    #: Valid returns (m): the LD-OEM's 0.5 m to 250 m.
    range_min: float = 0.5
    range_max: float = 250.0
    #: Lidar client time-outs (s) and reconnection back-off.
    connect_timeout: float = 1.0
    reply_timeout: float = 2.0
    stream_timeout: float = 1.0
    backoff_initial: float = 0.1
    backoff_max: float = 2.0
    #: Stop the robot when no scan came for this long (s).
    scan_timeout: float = 1.0
    #: Skip scans that arrive later than this (s) behind the stream (the loop fell behind).
    max_lag: float = 0.3
    #: LoRa link: retries per command, heartbeat period (s), duty-cycle budget, radio settings.
    retries: int = 3
    heartbeat_s: float = 0.65
    duty_cycle: float = 0.10
    sf: int = 7
    bw_hz: float = 125_000.0
    #: Command scheduling (see the module's documentation).
    command_interval: float = 0.7
    velocity_change: float = 0.1
    #: When the step aside the navigator wants differs by more than this (m/s) from what the
    #: robot executes (the velocity it was sent, or its measured velocity along a path) and
    #: cannot be sent yet (``command_interval``, or a command in flight), and standing is
    #: nearer the wanted one than going on, the robot is stopped at once: a stop pre-empts,
    #: and a set-point chosen a second ago against a walker who has moved since is no safer
    #: than standing (None: wait for the interval).
    stale_stop_change: float | None = 0.3
    max_waypoints: int = 9
    path_tolerance: float = 0.05
    resend_distance: float = 0.25
    #: Seconds to wait for the acknowledgement of the final stop (a stop whose retries are all
    #: lost is sent again within this time).
    stop_timeout: float = 3.0
    #: End the run when the goal is reached (goal mode) or exploration is complete.
    finish_on_goal: bool = True
    #: Give up after this many seconds (None: run until stopped).
    max_time: float | None = None
    #: Stream every scan the loop processes, with its pose estimate as the laser pose, to this
    #: CARMEN log (ROBOTLASER1; gzip if it ends in .gz): the run can be replayed, or mapped
    #: again with loop closures (``dynslam slam LOG --map PREFIX``). Scans skipped for lag are
    #: not in it. The file appears when the run ends (``.partial`` until then).
    record_path: str | Path | None = None
    #: Write the map the loop built (dynamic objects left out) at the end of the run:
    #: PREFIX.pgm + PREFIX.yaml (ROS), PREFIX.xml (IEEE 1873), PREFIX.png.
    map_prefix: str | Path | None = None
    #: rerun: an .rrd file and/or a spawned viewer (neither: no rerun).
    rerun_path: str | Path | None = None
    rerun_spawn: bool = False
    #: Status line: seconds between lines when stderr is not a terminal; False: none.
    status_interval: float = 5.0
    status: bool = True
    print_summary: bool = True
    #: Occupancy grid resolution (m), navigation and detector parameters.
    resolution: float = 0.05
    #: Navigation parameters. The velocity check commits to its step aside
    #: (``avoid_commit_weight`` 1.0): the radio passes an evasive velocity about every half
    #: second, and one that swings from side to side every cycle has the robot execute
    #: whichever got through, across the walker's way.
    navigation: NavigationConfig = field(default_factory=lambda: NavigationConfig(avoid_commit_weight=1.0))
    detector: DetectorConfig = field(default_factory=DetectorConfig)


@dataclass
class LiveSummary:
    """What a live run did."""

    #: Why it ended: "goal", "explored", "stopped" (stop_event), "interrupted" (Ctrl-C),
    #: "max_time", "lidar" (the lidar gave up), "error".
    reason: str = ""
    elapsed_s: float = 0.0
    cycles: int = 0
    #: Scans received, and skipped because the loop was behind.
    scans: int = 0
    scans_skipped: int = 0
    ms_per_cycle: float = 0.0
    ms_per_cycle_p95: float = 0.0
    #: Lidar: reconnections, lost connections, frames dropped (bad checksum), truncated,
    #: profiles the device counted but never arrived, garbage bytes skipped.
    reconnects: int = 0
    connection_losses: int = 0
    frames_dropped: int = 0
    frames_truncated: int = 0
    profiles_missed: int = 0
    garbage_bytes: int = 0
    #: Stops because no scan came for scan_timeout.
    lidar_stops: int = 0
    #: LoRa: commands handed to the link, acknowledged, failed, dropped for a stop (pre-empted,
    #: not a failure); frames written, retries,
    #: heartbeats; replies rejected by reason; the robot's watchdog stops the link heard of.
    commands: int = 0
    acked: int = 0
    failed: int = 0
    preempted: int = 0
    frames_sent: int = 0
    retries: int = 0
    heartbeats: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    watchdog_stops_seen: int = 0
    #: Commands by kind (paths are counted once, frames separately).
    paths_sent: int = 0
    path_frames: int = 0
    paths_kept: int = 0
    velocities_sent: int = 0
    stops_sent: int = 0
    #: Of those stops, the ones for a step aside that could not be sent yet (``stale_stop_change``).
    stale_stops: int = 0
    #: First send to acknowledgement, ms.
    latency_median_ms: float | None = None
    latency_p95_ms: float | None = None
    latency_max_ms: float | None = None
    #: This end's airtime (s), its share of the run's time, and the share of the budget's window.
    airtime_s: float = 0.0
    duty_cycle: float = 0.0
    budget_used: float = 0.0
    #: Navigation: stops by the 0.5 m rule, re-plans by reason, cycles with an evasive move.
    stops: int = 0
    replans: dict[str, int] = field(default_factory=dict)
    evasive_cycles: int = 0
    goal_reached: bool | None = None
    time_to_goal_s: float | None = None
    final_pose: tuple[float, float, float] | None = None
    #: Scans written to ``record_path``, scans it could not hold, and the first error (a scan
    #: left out, or why recording stopped early).
    recorded_scans: int = 0
    record_left_out: int = 0
    record_error: str | None = None
    #: The map files written (``map_prefix``).
    map_files: list[str] = field(default_factory=list)
    #: Whether the final stop was acknowledged.
    stop_acked: bool = False
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def format(self) -> str:
        """A few lines for the terminal."""
        lat = (
            f"{self.latency_median_ms:.0f} / {self.latency_p95_ms:.0f} / {self.latency_max_ms:.0f} ms"
            if self.latency_median_ms is not None
            else "-"
        )
        pose = "-" if self.final_pose is None else f"({self.final_pose[0]:.2f}, {self.final_pose[1]:.2f})"
        if self.goal_reached is None:
            goal = "-"
        elif self.goal_reached and self.time_to_goal_s is not None:
            goal = f"reached in {self.time_to_goal_s:.1f} s"
        else:
            goal = "reached" if self.goal_reached else "not reached"
        lines = [
            f"live run ended ({self.reason}) after {self.elapsed_s:.1f} s: {self.cycles} cycles, "
            f"{self.scans} scans ({self.scans_skipped} skipped), {self.ms_per_cycle:.1f} ms/cycle "
            f"(p95 {self.ms_per_cycle_p95:.1f})",
            f"  lidar:  {self.reconnects} reconnects, {self.connection_losses} connections lost, "
            f"{self.frames_dropped} frames dropped, {self.frames_truncated} truncated, "
            f"{self.profiles_missed} profiles missed, {self.lidar_stops} stops for no scans",
            f"  radio:  {self.commands} commands ({self.paths_sent} paths in {self.path_frames} frames, "
            f"{self.velocities_sent} velocities, {self.stops_sent} stops, {self.stale_stops} of them for a "
            f"stale step aside), {self.acked} acked, {self.failed} failed, {self.preempted} pre-empted "
            f"by a stop, {self.retries} retries, {self.heartbeats} heartbeats; latency "
            f"median/p95/max {lat}; airtime {self.airtime_s:.2f} s = {100 * self.duty_cycle:.1f} % "
            f"duty cycle ({100 * self.budget_used:.2f} % of the hourly budget's window); "
            f"replies rejected {sum(self.rejected.values())}; watchdog stops seen "
            f"{self.watchdog_stops_seen}",
            f"  nav:    goal {goal}, pose {pose}, {self.stops} stops (0.5 m rule), re-plans "
            f"{dict(self.replans)}, {self.evasive_cycles} evasive cycles; final stop "
            f"{'acknowledged' if self.stop_acked else 'NOT acknowledged'}",
        ]
        if self.recorded_scans or self.record_error:
            trouble = f", {self.record_left_out} left out; {self.record_error}" if self.record_error else ""
            lines.append(f"  record: {self.recorded_scans} scans{trouble}")
        if self.map_files:
            lines.append(f"  map:    {', '.join(self.map_files)}")
        if self.error:
            lines.append(f"  error:  {self.error}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Paths


def simplify_path(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker: the points of ``points`` (n, 2) needed to stay within ``tolerance``."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) <= 2:
        return pts.copy()
    keep = np.zeros(len(pts), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = pts[i], pts[j]
        seg = b - a
        n = math.hypot(*seg)
        rel = pts[i + 1 : j] - a
        if n < 1e-12:
            d = np.hypot(rel[:, 0], rel[:, 1])
        else:
            d = np.abs(rel[:, 0] * seg[1] - rel[:, 1] * seg[0]) / n
        k = int(np.argmax(d))
        if d[k] > tolerance:
            m = i + 1 + k
            keep[m] = True
            stack.append((i, m))
            stack.append((m, j))
    return pts[keep]


def _point_polyline_distance(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point (n, 2) to the polyline (m, 2)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    line = np.asarray(line, dtype=np.float64).reshape(-1, 2)
    if len(line) == 1:
        return np.hypot(*(pts - line[0]).T)
    a = line[:-1][None, :, :]
    ab = (line[1:] - line[:-1])[None, :, :]
    p = pts[:, None, :]
    denom = np.maximum(np.sum(ab * ab, axis=2), 1e-12)
    t = np.clip(np.sum((p - a) * ab, axis=2) / denom, 0.0, 1.0)
    closest = a + t[:, :, None] * ab
    return np.min(np.hypot(*(p - closest).transpose(2, 0, 1)), axis=1)


def _path_ahead(path: np.ndarray, here: tuple[float, float], skip: float) -> np.ndarray:
    """The part of ``path`` after the robot's projection on it, without points within ``skip``
    of the robot (except the last)."""
    path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(path) == 1:
        return path
    seg_a, seg_b = path[:-1], path[1:]
    ab = seg_b - seg_a
    denom = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    t = np.clip(np.sum((np.array(here) - seg_a) * ab, axis=1) / denom, 0.0, 1.0)
    proj = seg_a + t[:, None] * ab
    k = int(np.argmin(np.hypot(*(proj - np.array(here)).T)))
    rest = path[k + 1 :]
    far = np.hypot(rest[:, 0] - here[0], rest[:, 1] - here[1]) > skip
    if len(rest) and not far.any():
        return rest[-1:]
    # Keep from the first point beyond ``skip`` on.
    first = int(np.argmax(far)) if len(rest) else 0
    return rest[first:] if len(rest) else path[-1:]


# ---------------------------------------------------------------------------------------------
# Commands


class _Commander:
    """Turns the navigator's decisions into LoRa commands (see the module's documentation)."""

    _IGNORED = ("superseded by stop", "pre-empted by stop")

    def __init__(self, link: Any, cfg: LiveConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.link = link
        self.cfg = cfg
        self.clock = clock
        self.lock = threading.RLock()
        #: What the robot is believed to do: idle, path, velocity, stopped, unknown.
        self.state = "idle"
        self.sent_path: np.ndarray | None = None
        self.sent_truncated = False
        self.last_send = -math.inf  # last non-stop command
        self.last_velocity: tuple[float, float] | None = None
        #: The same velocity in the world frame, as the navigator chose it.
        self.last_velocity_world: tuple[float, float] | None = None
        self.pending: list[Any] = []
        self.paths_sent = self.path_frames = self.paths_kept = 0
        self.velocities_sent = self.stops_sent = self.stale_stops = 0
        self.command_failures = 0
        self.budget_refusals = 0
        self._watchdog_seen = 0

    def _outcome(self) -> None:
        """Learns from finished commands and from the robot's watchdog stops."""
        if self.pending and all(p.done for p in self.pending):
            bad = [p for p in self.pending if not p.ok and p.error not in self._IGNORED]
            if bad:
                self.command_failures += 1
                log.info("command failed (%s): robot state unknown", bad[0].error)
                self.state = "unknown"
            self.pending = []
        seen = self.link.stats.watchdog_stops_seen
        if seen > self._watchdog_seen:
            self._watchdog_seen = seen
            log.info("the robot's watchdog stopped it")
            if self.state != "stopped":
                self.state = "unknown"

    def _busy(self) -> bool:
        return any(not p.done for p in self.pending)

    def executing_velocity(self) -> tuple[float, float] | None:
        """The world-frame evasive velocity the robot was last sent, while it should be
        executing one; None otherwise."""
        with self.lock:
            return self.last_velocity_world if self.state == "velocity" else None

    def rests_at(self, goal: tuple[float, float], pose: np.ndarray, speed: float, now: float, tolerance: float) -> bool:
        """Whether the robot stands at ``goal``: sent a path that ends there (acknowledged, a
        second ago or more), standing (``speed`` under 0.05 m/s) and within ``tolerance`` of it.
        Standing alone is not enough: a robot that overshot the goal and turns back stands
        for a moment half a metre past it."""
        with self.lock:
            return (
                self.state == "path" and self.sent_path is not None
                and math.dist(self.sent_path[-1], goal) <= 0.1 and not self._busy()
                and now - self.last_send > 1.0 and speed < 0.05
                and math.dist((float(pose[0]), float(pose[1])), goal) <= tolerance
            )

    def halt(self, why: str) -> bool:
        """Sends a stop unless the robot is known to stand; True if one was sent."""
        from dynslam.robot import DutyCycleExceeded, LinkError

        with self.lock:
            self._outcome()
            if self.state in ("stopped", "idle"):
                return False
            try:
                p = self.link.stop()
            except (DutyCycleExceeded, LinkError) as e:
                self.budget_refusals += 1
                log.warning("stop (%s) not sent: %s", why, e)
                return False
            log.debug("stop (%s) at %s", why, self.state)
            self.pending = [p]
            self.state = "stopped"
            self.sent_path = None
            self.last_velocity = None
            self.stops_sent += 1
            return True

    def update(self, step: NavStep, pose: np.ndarray, now: float,
               velocity: tuple[float, float] | None = None) -> None:
        """One cycle's decision -> at most one command. ``velocity``: the robot's measured
        world-frame velocity, what it executes along a path."""
        with self.lock:
            self._outcome()
            if step.stopped:
                self.halt("0.5 m rule")
                return
            if step.evasive:
                self._evade(step, pose, now, velocity)
                return
            if step.path is None or len(step.path) == 0:
                if self.state in ("path", "velocity", "unknown"):
                    self.halt("no path")
                return
            self._follow(step.path, pose, now)

    def _evade(self, step: NavStep, pose: np.ndarray, now: float, velocity: tuple[float, float] | None) -> None:
        from dynslam.robot import DutyCycleExceeded, LinkError

        vx, vy = float(step.velocity[0]), float(step.velocity[1])
        bvx, bvy = rotate(-pose[2], (vx, vy))
        body = (float(bvx), float(bvy))
        # What the robot executes, in the world frame: the body-frame command it was sent
        # turned by its heading now (it does not turn), or along a path its measured velocity.
        executing: tuple[float, float] | None = None
        if self.state == "velocity" and self.last_velocity is not None:
            wx, wy = rotate(pose[2], self.last_velocity)
            executing = (float(wx), float(wy))
        elif self.state == "path":
            executing = velocity
        change = math.inf if executing is None else math.hypot(vx - executing[0], vy - executing[1])
        if self.state == "velocity" and change <= self.cfg.velocity_change:
            return
        if now - self.last_send < self.cfg.command_interval or self._busy():
            limit = self.cfg.stale_stop_change
            # Stop only where standing is nearer the wanted step aside than going on: not a
            # robot that is only slower than wanted (starting, or speeding up the same way).
            if executing is not None and limit is not None and change > limit and math.hypot(vx, vy) < change:
                self.stale_stops += self.halt("stale step aside")
            return
        try:
            p = self.link.send_velocity(body[0], body[1], 0.0)
        except (DutyCycleExceeded, LinkError) as e:
            self.budget_refusals += 1
            log.warning("evasive velocity not sent: %s", e)
            return
        log.debug("evasive velocity (%.2f, %.2f) body at (%.2f, %.2f)", body[0], body[1], pose[0], pose[1])
        self.last_send = now
        self.last_velocity = body
        self.last_velocity_world = (vx, vy)
        self.state = "velocity"
        self.sent_path = None
        if p is not None:
            self.pending = [p]
            self.velocities_sent += 1

    def _follow(self, path: np.ndarray, pose: np.ndarray, now: float) -> None:
        from dynslam.robot import DutyCycleExceeded, FrameError, LinkError

        cfg = self.cfg
        here = (float(pose[0]), float(pose[1]))
        ahead = _path_ahead(path, here, skip=0.25)
        wanted = simplify_path(ahead, cfg.path_tolerance)
        truncated = len(wanted) > cfg.max_waypoints
        wanted = wanted[: cfg.max_waypoints]
        if self.state == "path" and self.sent_path is not None:
            rest = _path_ahead(self.sent_path, here, skip=0.0)
            line = np.vstack([np.array([here]), rest])
            same = (
                float(np.max(_point_polyline_distance(wanted, line))) <= cfg.resend_distance
                and float(np.max(_point_polyline_distance(rest, np.vstack([np.array([here]), wanted]))))
                <= cfg.resend_distance
                and math.dist(wanted[-1], self.sent_path[-1]) <= cfg.resend_distance
            )
            used_up = self.sent_truncated and math.dist(here, self.sent_path[-1]) < 1.5
            if same and not used_up:
                self.paths_kept += 1
                return
        if now - self.last_send < cfg.command_interval or self._busy():
            return
        try:
            pend = self.link.send_waypoints([(float(x), float(y)) for x, y in wanted])
        except (DutyCycleExceeded, LinkError, FrameError) as e:
            self.budget_refusals += 1
            log.warning("path not sent: %s", e)
            return
        log.debug("path of %d points from (%.2f, %.2f) to (%.2f, %.2f) (was %s)", len(wanted), pose[0], pose[1],
                  wanted[-1][0], wanted[-1][1], self.state)
        self.pending = list(pend)
        self.paths_sent += 1
        self.path_frames += len(pend)
        self.last_send = now
        self.last_velocity = None
        self.state = "path"
        self.sent_path = wanted.copy()
        self.sent_truncated = truncated


def _settle(commander: _Commander, step: NavStep, goal: tuple[float, float], pose: np.ndarray, now: float,
            velocity: tuple[float, float], speed: float, tolerance: float) -> bool:
    """One cycle of the last bit to a goal that was reached: the navigator's stop (0.5 m rule)
    or step aside if it has one, else the goal alone as the path. True once the robot rests
    at the goal (:meth:`_Commander.rests_at`)."""
    if step.stopped or step.evasive:
        commander.update(step, pose, now, velocity)
        return False
    commander.update(NavStep((0.0, 0.0), np.array([goal]), None, False, False), pose, now)
    return commander.rests_at(goal, pose, speed, now, tolerance)


# ---------------------------------------------------------------------------------------------
# Status line


class _StatusLine:
    def __init__(self, stream: TextIO | None, interval: float) -> None:
        self.stream = stream
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self.interval = 0.5 if self.tty else interval
        self.next = time.monotonic() + (0.5 if self.tty else interval)
        self.width = 0

    def maybe(self, text: Callable[[], str]) -> None:
        if self.stream is None:
            return
        now = time.monotonic()
        if now < self.next:
            return
        self.next = now + self.interval
        line = text()
        try:
            if self.tty:
                pad = max(0, self.width - len(line))
                self.stream.write("\r" + line + " " * pad)
                self.width = len(line)
            else:
                self.stream.write(line + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            self.stream = None

    def end(self) -> None:
        if self.stream is not None and self.tty and self.width:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass


# ---------------------------------------------------------------------------------------------
# Recording


class _Recorder:
    """Streams scans to a CARMEN log from a thread of its own, so that a slow disk never holds
    up the loop. A scan the format cannot hold (beams not evenly spaced) is left out and
    counted; a write error (a full disk) ends the recording and keeps what it has. Either is
    logged and kept in :attr:`error`; the loop goes on."""

    _END = object()

    def __init__(self, path: str | Path) -> None:
        import queue

        self.path = Path(path)
        self.written = 0
        self.left_out = 0
        self.error: str | None = None
        self._stopped = False
        self._queue: queue.Queue[Any] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="live-record", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from dynslam.datasets.carmen import RobotLaser1Writer

        try:
            out = RobotLaser1Writer(self.path, hostname="dynslam-live")
        except OSError as e:
            self._stop(f"{self.path}: {e}")
            return
        try:
            while (scan := self._queue.get()) is not self._END:
                try:
                    out.write(scan)
                except DynslamError as e:
                    self.left_out += 1
                    if self.error is None:
                        self.error = str(e)
                        log.error("scan not recorded: %s", e)
                self.written = out.written
        except Exception as e:  # noqa: BLE001 - a recording must never end the run
            self._stop(f"{self.path}: {e}")
        finally:
            try:
                out.close()
            except OSError as e:
                log.error("recording %s not finished: %s (what was written is in %s)", self.path, e, out.partial)

    def _stop(self, why: str) -> None:
        self.error = why
        self._stopped = True
        log.error("recording stopped: %s", why)

    def add(self, scan: Any, pose: np.ndarray) -> None:
        if not self._stopped:
            self._queue.put(dataclasses.replace(scan, pose=np.array(pose, dtype=np.float64)))

    def close(self) -> None:
        self._queue.put(self._END)
        self._thread.join()


# ---------------------------------------------------------------------------------------------
# The loop


def _write_map(prefix: Path, grid: Any) -> list[str]:
    """The loop's map in every format (:func:`dynslam.maps.write_map_files`); an error is
    logged, not raised (the robot is stopped already and the summary must still come)."""
    from dynslam.maps import write_map_files

    try:
        return [str(f) for f in write_map_files(prefix, grid)]
    except (OSError, DynslamError) as e:
        log.error("map not written to %s: %s", prefix, e)
        return []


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

    import dynslam.robot  # noqa: F401 - registers lorasim://
    from dynslam.lidar import LdOemClient
    from dynslam.lidar.protocol import LidarConnectionError, LidarError
    from dynslam.navigation import Navigator
    from dynslam.pipeline import Perception
    from dynslam.records import CycleRecord, GridSnapshot, ObjectRecord, RunRecord
    from dynslam.robot import CommandLink, DutyCycleBudget, DutyCycleExceeded, LinkError, load_key
    from dynslam.slam import Slam

    cfg = config
    nav_cfg = cfg.navigation
    if cfg.mode not in ("goal", "explore"):
        raise DynslamError(f"mode must be 'goal' or 'explore', got {cfg.mode!r}")
    if cfg.mode == "goal" and cfg.goal is None:
        raise DynslamError("mode 'goal' needs a goal (x, y)")
    goal = None if cfg.goal is None else (float(cfg.goal[0]), float(cfg.goal[1]))
    if goal is not None and not all(math.isfinite(v) for v in goal):
        raise DynslamError(f"goal must be finite, got {cfg.goal}")
    if cfg.stale_stop_change is not None and not (math.isfinite(cfg.stale_stop_change) and cfg.stale_stop_change >= 0):
        raise DynslamError(f"stale_stop_change must be None or a finite speed >= 0 (m/s), got {cfg.stale_stop_change}")
    if not 1 <= cfg.max_waypoints <= 9 * 256:
        raise DynslamError(f"max_waypoints must be 1..2304, got {cfg.max_waypoints}")
    stop_event = stop_event or threading.Event()
    key = load_key(cfg.key_file)
    start = np.array(cfg.start, dtype=np.float64)

    summary = LiveSummary()
    status = _StatusLine(sys.stderr if status_stream is None else status_stream, cfg.status_interval) \
        if cfg.status else _StatusLine(None, 1.0)

    recorder = None if cfg.record_path is None else _Recorder(cfg.record_path)
    viz: Any = None
    if cfg.rerun_path is not None or cfg.rerun_spawn:
        from dynslam.viz import RerunVisualizer

        viz = RerunVisualizer(path=cfg.rerun_path, spawn=cfg.rerun_spawn, app_id="dynslam-live")
        viz.begin(f"dynslam live: {cfg.lidar_host}:{cfg.lidar_port}", None)

    port = serial.serial_for_url(cfg.radio_url, baudrate=cfg.baudrate, timeout=0)
    link = CommandLink(
        port, key, retries=cfg.retries, heartbeat_s=cfg.heartbeat_s,
        budget=DutyCycleBudget(cfg.duty_cycle, 3600.0), sf=cfg.sf, bw_hz=cfg.bw_hz,
        baudrate=cfg.baudrate,
    )
    link.start()
    commander = _Commander(link, cfg)
    client = LdOemClient(
        cfg.lidar_host, cfg.lidar_port, connect_timeout=cfg.connect_timeout,
        reply_timeout=cfg.reply_timeout, stream_timeout=cfg.stream_timeout,
        backoff_initial=cfg.backoff_initial, backoff_max=cfg.backoff_max,
        range_min=cfg.range_min, range_max=cfg.range_max,
    )

    navigator = Navigator(nav_cfg, mode=cfg.mode, goal=goal)
    perception = Perception(
        navigator, start, slam=Slam(keep_scans=False), detector=cfg.detector, resolution=cfg.resolution
    )
    detector, grid = perception.detector, perception.grid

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
            if quiet > cfg.scan_timeout and commander.halt("no scans"):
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
    poses_t: deque[tuple[float, np.ndarray]] = deque(maxlen=8)
    goal_time: float | None = None
    settle_since: float | None = None
    index = 0
    snapshot = None
    stamp = 0.0
    try:
        try:
            client.connect()
            client.start_streaming(cfg.motor_hz)
        except (LidarError, OSError) as e:
            raise DynslamError(f"lidar {cfg.lidar_host}:{cfg.lidar_port}: {e}") from e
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
            if lag > cfg.max_lag:
                summary.scans_skipped += 1
                last_stamp, last_mono = s_t, mono
                continue
            scan.stamp = s_t
            last_stamp, last_mono = s_t, mono
            stamp = s_t

            t0 = time.perf_counter()
            seen = perception.step(scan)
            pose, objects, mask, tracks = seen.pose, seen.objects, seen.dynamic, seen.tracks
            map_rebuilt = seen.map_rebuilt
            if recorder is not None:
                recorder.add(scan, pose)
            poses_t.append((stamp, pose.copy()))
            t_old, p_old = poses_t[0]
            velocity = (pose[:2] - p_old[:2]) / (stamp - t_old) if stamp - t_old > 1e-3 else np.zeros(2)
            measured = (float(velocity[0]), float(velocity[1]))
            step = navigator.step(pose, velocity, objects, tracks, stamp)
            reached = goal is not None and math.dist(pose[:2], goal) <= nav_cfg.goal_tolerance
            if reached and goal_time is None:
                goal_time = mono - t_start
                log.info("goal reached at %.1f s", goal_time)
            if goal_time is None and not navigator.finished:
                commander.update(step, pose, mono, measured)
                # Commit to the step aside the robot was sent, not the one chosen this cycle:
                # the radio passes about one velocity every half second.
                navigator.executing_evasive = commander.executing_velocity()
            elapsed_ms = (time.perf_counter() - t0) * 1000.0
            cycle_ms.append(elapsed_ms)

            state["pose"] = pose
            state["objects"] = len(objects)
            state["speed"] = float(np.hypot(*velocity))
            summary.evasive_cycles += bool(step.evasive)
            if index % 10 == 0:
                trajectory.append(pose.copy())
            if on_cycle is not None or viz is not None:
                if map_rebuilt:
                    snapshot = GridSnapshot(grid.classify(), grid.origin, grid.resolution)
                valid = np.flatnonzero(scan.valid)
                record = CycleRecord(
                    index=index,
                    stamp=stamp,
                    pose=pose_tuple(pose),
                    true_pose=None,
                    points=scan.points_global(pose),
                    dynamic=mask[valid],
                    objects=[
                        ObjectRecord(center=o.center, bbox=o.bbox, track=o.track, velocity=o.velocity) for o in objects
                    ],
                    predictions=detector.predictions(nav_cfg.prediction_horizon, nav_cfg.prediction_step),
                    path=step.path,
                    replan=step.replan,
                    stopped=step.stopped,
                    evasive=step.evasive,
                    goal=navigator.goal,
                    command=(float(step.velocity[0]), float(step.velocity[1]), 0.0),
                    grid=snapshot if map_rebuilt else None,
                    cycle_ms=elapsed_ms,
                    robot_radius=nav_cfg.robot_radius,
                )
                if viz is not None:
                    viz.log_cycle(record)
                if on_cycle is not None:
                    on_cycle(record)
            index += 1
            summary.cycles = index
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
                    at_rest = _settle(commander, step, goal, pose, mono, measured, state["speed"],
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
    if cfg.map_prefix is not None:
        summary.map_files = _write_map(Path(cfg.map_prefix), grid)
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
                    metrics=summary.to_dict(),
                    title="dynslam live",
                )
            )
        finally:
            viz.close()
    if cfg.print_summary:
        print(summary.format(), file=sys.stderr if status_stream is None else status_stream, flush=True)
    return summary


# ---------------------------------------------------------------------------------------------
# Command line (wired in as `dynslam live` by dynslam.cli)


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise DynslamError(f"--lidar: expected HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise DynslamError(f"--lidar: the port must be a number, got {port!r}") from None
    # Checked before the radio link starts, so a typo never leaves it running.
    if not 1 <= number <= 65535:
        raise DynslamError(f"--lidar: port {number} is out of 1..65535")
    return host, number


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise DynslamError(f"{what}: expected {n} numbers separated by commas, got {text!r}")
    return vals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``dynslam live``."""
    parser.add_argument("--lidar", required=True, metavar="HOST:PORT", help="the LD-OEM's address, e.g. 192.168.1.10:49152")
    parser.add_argument("--radio", required=True, metavar="URL", help="the modem: serial device or pyserial URL (lorasim://... for the simulated modem)")
    parser.add_argument("--baudrate", type=int, default=9600, help="modem UART speed (default 9600)")
    parser.add_argument("--key-file", type=Path, default=None, help="link key file (mode 0600); default $DYNSLAM_LORA_KEY(_FILE)")
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--goal", metavar="X,Y", help="drive to this point (world frame, metres)")
    target.add_argument("--explore", action="store_true", help="explore until no frontier is reachable")
    parser.add_argument("--start", default="0,0,0", metavar="X,Y,THETA", help="the lidar's pose in the world frame at the start (default 0,0,0)")
    parser.add_argument("--motor-hz", type=int, default=None, help="lidar motor speed (default: the device's setting)")
    parser.add_argument("--heartbeat", type=float, default=0.65, help="heartbeat period in seconds (at most a third of the robot's watchdog)")
    parser.add_argument("--max-time", type=float, default=None, help="end after this many seconds")
    parser.add_argument("--no-finish", action="store_true", help="keep running when the goal is reached")
    parser.add_argument("--record", type=Path, default=None, metavar="LOG",
                        help="stream the scans with their pose estimates to this CARMEN log (.gz: compressed)")
    parser.add_argument("--map", type=Path, default=None, metavar="PREFIX",
                        help="write the map at the end: PREFIX.pgm + .yaml (ROS), .xml (IEEE 1873), .png")
    parser.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd", help="record to this rerun file")
    parser.add_argument("--spawn", action="store_true", help="open the rerun viewer (live)")
    parser.add_argument("--status-interval", type=float, default=5.0, help="seconds between status lines when not on a terminal")
    parser.add_argument("--json", type=Path, default=None, help="write the summary as JSON here")


def run(args: argparse.Namespace) -> int:
    """``dynslam live``: 0 when the run ended as asked (goal reached, explored, interrupted),
    1 when the lidar was lost or the loop failed, 2 when the final stop was not acknowledged."""
    host, port = _host_port(args.lidar)
    goal = None if args.goal is None else _floats(args.goal, 2, "--goal")
    start = _floats(args.start, 3, "--start")
    config = LiveConfig(
        lidar_host=host,
        lidar_port=port,
        radio_url=args.radio,
        baudrate=args.baudrate,
        key_file=args.key_file,
        mode="explore" if args.explore else "goal",
        goal=goal,  # type: ignore[arg-type]
        start=start,  # type: ignore[arg-type]
        motor_hz=args.motor_hz,
        heartbeat_s=args.heartbeat,
        max_time=args.max_time,
        finish_on_goal=not args.no_finish,
        record_path=args.record,
        map_prefix=args.map,
        rerun_path=args.rerun,
        rerun_spawn=args.spawn,
        status_interval=args.status_interval,
    )
    summary = run_live(config)
    if args.json is not None:
        args.json.write_text(json.dumps(summary.to_dict(), indent=2, default=float), encoding="utf-8")
    if summary.reason in ("lidar", "error"):
        return 1
    if not summary.stop_acked:
        return 2
    return 0
