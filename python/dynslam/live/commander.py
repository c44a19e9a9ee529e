"""The navigator's decisions as LoRa commands (:class:`Commander`).

**What is sent over LoRa, and when** (the radio carries about 1.5 velocity frames a second at
SF7 within a 10 % duty cycle, so the loop never streams set-points; the robot follows paths
itself with :meth:`dynslam.devices.radio.RobotEndpoint.velocity_for`):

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
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Callable

import numpy as np

from dynslam import _core
from dynslam.geometry import rotate
from dynslam.live.config import LiveConfig
from dynslam.navigation import NavStep

__all__ = ["Commander", "settle", "simplify_path"]

log = logging.getLogger("dynslam.live")


def simplify_path(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker: the points of ``points`` (n, 2) needed to keep every point within
    ``tolerance`` of the result (the core's ``simplify_path``)."""
    return _core.simplify_path(np.asarray(points, dtype=np.float64).reshape(-1, 2), tolerance)


class Commander:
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
        from dynslam.devices.radio import DutyCycleExceeded, LinkError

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
        from dynslam.devices.radio import DutyCycleExceeded, LinkError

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
        from dynslam.devices.radio import DutyCycleExceeded, FrameError, LinkError

        cfg = self.cfg
        here = (float(pose[0]), float(pose[1]))
        ahead = _core.path_ahead(np.asarray(path, dtype=np.float64).reshape(-1, 2), here, 0.25)
        wanted = _core.simplify_path(ahead, cfg.path_tolerance)
        truncated = len(wanted) > cfg.max_waypoints
        wanted = wanted[: cfg.max_waypoints]
        if self.state == "path" and self.sent_path is not None:
            rest = _core.path_ahead(self.sent_path, here, 0.0)
            line = np.vstack([np.array([here]), rest])
            same = (
                float(np.max(_core.distances_to_polyline(wanted, line))) <= cfg.resend_distance
                and float(np.max(_core.distances_to_polyline(rest, np.vstack([np.array([here]), wanted]))))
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


def settle(commander: Commander, step: NavStep, goal: tuple[float, float], pose: np.ndarray, now: float,
            velocity: tuple[float, float], speed: float, tolerance: float) -> bool:
    """One cycle of the last bit to a goal that was reached: the navigator's stop (0.5 m rule)
    or step aside if it has one, else the goal alone as the path. True once the robot rests
    at the goal (:meth:`Commander.rests_at`)."""
    if step.stopped or step.evasive:
        commander.update(step, pose, now, velocity)
        return False
    commander.update(NavStep((0.0, 0.0), np.array([goal]), None, False, False), pose, now)
    return commander.rests_at(goal, pose, speed, now, tolerance)
