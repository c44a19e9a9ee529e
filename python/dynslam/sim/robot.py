"""A simulated robot for the live loop: the simulator, the robot's end of the LoRa link and an
LD-OEM emulator streaming what the robot's lidar sees, in real time, with ground truth.

:class:`SimulatedRobot` runs in background threads:

- the *physics* thread, every ``1 / rate_hz`` s of wall time: polls the
  :class:`~dynslam.devices.radio.RobotEndpoint` (commands from the host, the watchdog), asks it for the
  body-frame velocity (:meth:`~dynslam.devices.radio.RobotEndpoint.velocity_for`: a velocity set-point,
  or its own waypoint follower, or zero) at the robot's true pose, and moves the simulator's
  sensor by it (:meth:`dynslam._core.Simulator.command`). Every scan interval of the world
  (0.1 s for a 10 Hz lidar) it takes a scan there (``Simulator.step()``: the people move on
  the world's clock, which thereby runs at wall-clock speed) and records the ground truth;
- an :class:`~dynslam.devices.lidar.LdOemEmulator` on ``lidar_host:lidar_port`` streaming exactly those
  scans over TCP (one profile for each scan, paced by the physics thread; scans taken while no
  client streams are not sent, as a real device does not queue).

The platform executes the endpoint's output as is (no further acceleration limit: the waypoint
follower limits it, a stop is immediate). The robot knows its true pose (perfect localisation
on the robot's side): the waypoints the host sends are in the host's world frame, which the
host's SLAM estimates; the gap between the two is the SLAM error.

Ground truth (:attr:`SimulatedRobot.truth`, a :class:`RobotTruth`): the true poses and
velocities, the smallest gap between the robot's footprint (``robot_radius``, 0.3 m) and any
person's (a disc of 0.25 m) or cart's (its box), collisions (footprints closer than 0.1 m,
counted once per contact; :class:`~dynslam.sim.truth.CollisionMonitor`, as in the closed loop), watchdog stops, distance driven.

The robot's end keeps nothing on disk: the link's session handshake
(``docs/command-link-session.md``) is what makes frames recorded before a restart of either
process useless after it, and what lets a restarted ``dynslam live`` take over again.

``radio_url`` is any pyserial URL: ``lorasim://name?side=robot`` is an in-process simulated
modem (the host's end must live in the same process); for two processes (two terminals) use a
serial pair, e.g. ``socat -d -d pty,raw,echo=0 pty,raw,echo=0`` and the two ``/dev/pts/N``
paths it prints, one for ``dynslam sim-robot --radio`` and one for ``dynslam live --radio``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynslam.errors import DynslamError
from dynslam.geometry import pose_tuple
from dynslam.sim.truth import CollisionMonitor, start_pose

__all__ = ["RobotTruth", "SimulatedRobot"]

log = logging.getLogger("dynslam.sim.robot")

@dataclass
class RobotTruth:
    """What really happened to the simulated robot."""

    #: Per physics tick: (wall time s, x, y, theta, vx, vy, omega) — pose in the world frame,
    #: the velocity executed in the body frame. The last ``max_log`` ticks.
    log: deque = field(default_factory=lambda: deque(maxlen=360_000))
    #: Scans taken by the simulator, and how many the emulator streamed.
    scans: int = 0
    #: Smallest gap (m) between the robot's footprint and a mover's; collision episodes.
    min_gap: float = math.inf
    collisions: int = 0
    #: (wall time, mover id, gap) of each collision's start.
    collision_log: list = field(default_factory=list)
    #: Wall times at which the robot's watchdog stopped it.
    watchdog_stops: list = field(default_factory=list)
    #: Distance driven (m).
    distance: float = 0.0

    def array(self) -> np.ndarray:
        """The tick log as an array (n, 7)."""
        return np.array(self.log, dtype=np.float64).reshape(-1, 7)


class SimulatedRobot:
    """A simulated holonomic robot with a lidar on TCP and a LoRa modem (see the module).

    ``world``: a built-in scenario or a world file (``.toml``/``.json``); its sensor pose is the
    start (or ``start``). ``key``: the link key (bytes). ``watchdog_s``: the robot's watchdog.
    ``max_speed`` / ``max_accel`` / ``max_omega``: the waypoint follower's limits.
    ``radio_url``: the robot's modem (a pyserial URL), or an open port object. ``people``:
    "yielding" (people and carts give way to the robot, see
    :meth:`dynslam._core.Simulator.set_give_way`) or "oblivious" (they walk through it).
    """

    def __init__(
        self,
        world: str | Path,
        seed: int = 0,
        *,
        key: bytes,
        lidar_host: str = "127.0.0.1",
        lidar_port: int = 0,
        radio_url: Any = "lorasim://e2e?side=robot",
        watchdog_s: float = 1.0,
        rate_hz: float = 50.0,
        step_deg: float = 0.5,
        start: tuple[float, float, float] | None = None,
        max_speed: float = 0.6,
        max_accel: float = 1.0,
        max_omega: float = 1.0,
        position_tolerance: float = 0.1,
        robot_radius: float = 0.3,
        people: str = "yielding",
    ) -> None:
        import serial

        from dynslam.devices.lidar.emulator import LdOemEmulator
        from dynslam.devices.radio import RobotEndpoint
        import dynslam.devices.radio  # noqa: F401 - registers lorasim://
        from dynslam.io.worlds import load_simulator

        if not rate_hz > 0:
            raise DynslamError(f"rate_hz must be > 0, got {rate_hz}")
        if people not in ("yielding", "oblivious"):
            raise DynslamError(f"people must be 'yielding' or 'oblivious', got {people!r}")
        self.world = str(world)
        self.seed = seed
        self.sim = load_simulator(world, seed)
        self.interval = float(self.sim.interval)
        self.rate_hz = float(rate_hz)
        self.robot_radius = robot_radius
        self.start_pose = pose_tuple(start if start is not None else start_pose(self.sim))
        self.sim.set_pose(list(self.start_pose))
        self.sim.set_give_way(robot_radius if people == "yielding" else None)
        self.pose = self.start_pose
        #: Body-frame velocity executed in the last tick.
        self.velocity = (0.0, 0.0, 0.0)
        self.truth = RobotTruth()
        self._own_port = isinstance(radio_url, str)
        self.port = serial.serial_for_url(radio_url, timeout=0) if isinstance(radio_url, str) else radio_url
        self.endpoint = RobotEndpoint(
            self.port, key, watchdog_s=watchdog_s, on_watchdog=self._on_watchdog,
            max_speed=max_speed, max_accel=max_accel, max_omega=max_omega,
            position_tolerance=position_tolerance,
        )
        motor_hz = int(round(float(self.sim.rate_hz)))
        if not 5 <= motor_hz <= 20:
            raise DynslamError(f"{world}: lidar rate {self.sim.rate_hz} Hz: the LD-OEM turns at 5..20 Hz")
        self._cond = threading.Condition()
        self._latest: Any = None
        self._latest_seq = 0
        self._sent_seq = 0
        self.emulator = LdOemEmulator(
            host=lidar_host, port=lidar_port, motor_hz=motor_hz, step_deg=step_deg,
            simulator=self.sim, scan_source=self._scan_source,
        )
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._contacts = CollisionMonitor(self.sim, robot_radius)
        self.started_at: float | None = None

    # -- lifecycle -------------------------------------------------------------------------

    @property
    def lidar_port(self) -> int:
        """The emulator's TCP port (after :meth:`start`)."""
        return self.emulator.port

    def start(self) -> SimulatedRobot:
        self._running.set()
        self.emulator.start()
        self._thread = threading.Thread(target=self._physics, name="sim-robot", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stops the threads and the emulator; closes the modem port if it opened it."""
        self._running.clear()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        self.emulator.stop()
        if self._own_port:
            try:
                self.port.close()
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self) -> SimulatedRobot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the emulator's scans --------------------------------------------------------------

    def _scan_source(self) -> Any:
        """The next scan not streamed yet; waits for it up to two scan intervals."""
        with self._cond:
            end = time.monotonic() + 2.0 * self.interval
            while self._latest_seq == self._sent_seq and self._running.is_set():
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            if self._latest_seq == self._sent_seq:
                return None
            self._sent_seq = self._latest_seq
            return self._latest

    # -- physics ---------------------------------------------------------------------------

    def _on_watchdog(self) -> None:
        self.truth.watchdog_stops.append(time.monotonic())
        log.info("sim-robot: watchdog stop at %s", self.pose)

    def _physics(self) -> None:
        dt = 1.0 / self.rate_hz
        t0 = time.monotonic()
        self.started_at = t0
        next_tick = t0
        next_scan = t0
        last = t0
        try:
            while self._running.is_set():
                now = time.monotonic()
                if now < next_tick:
                    time.sleep(next_tick - now)
                    continue
                next_tick += dt
                if next_tick < now - dt:  # fell behind (a loaded machine): do not catch up
                    next_tick = now + dt
                step = min(now - last, 0.2)
                last = now
                self.endpoint.poll(now)
                twist = self.endpoint.velocity_for(self.pose, now)
                self.endpoint.update_state(velocity=twist)
                old = self.pose
                if step > 0:
                    p = self.sim.command(float(twist[0]), float(twist[1]), float(twist[2]), step)
                    self.pose = (float(p[0]), float(p[1]), float(p[2]))
                self.velocity = (float(twist[0]), float(twist[1]), float(twist[2]))
                self.truth.distance += math.hypot(self.pose[0] - old[0], self.pose[1] - old[1])
                self.truth.log.append((now, *self.pose, *self.velocity))
                if now >= next_scan:
                    next_scan += self.interval
                    if next_scan < now - self.interval:
                        next_scan = now + self.interval
                    s = self.sim.step()
                    self._check_movers(s, now)
                    with self._cond:
                        self._latest = s
                        self._latest_seq += 1
                        self.truth.scans += 1
                        self._cond.notify_all()
        except Exception:  # noqa: BLE001 - a dead physics thread must be visible
            log.exception("sim-robot: physics thread failed")
            raise

    def _check_movers(self, s: Any, now: float) -> None:
        for mover, gap in self._contacts.update(s.movers, self.pose):
            self.truth.collision_log.append((now, mover, gap))
        self.truth.min_gap = self._contacts.min_gap
        self.truth.collisions = self._contacts.collisions

    # -- queries ---------------------------------------------------------------------------

    def speed(self) -> float:
        """Current translational speed (m/s) executed."""
        return math.hypot(self.velocity[0], self.velocity[1])

    def summary(self) -> dict[str, Any]:
        """Ground truth and the robot end's counters, as plain data."""
        st = self.endpoint.stats
        return {
            "pose": list(self.pose),
            "distance_m": self.truth.distance,
            "scans": self.truth.scans,
            "profiles_streamed": len(self.emulator.sent_counts),
            "lidar_connections": self.emulator.connections,
            "min_gap_m": self.truth.min_gap,
            "collisions": self.truth.collisions,
            "watchdog_stops": len(self.truth.watchdog_stops),
            "mode": self.endpoint.mode.name,
            "frames_received": st.received,
            "commands_executed": st.executed,
            "duplicates": st.duplicates,
            "heartbeats": st.heartbeats,
            "rejected": dict(st.rejected),
            "sessions": st.sessions,
            "replies": st.replies,
            "airtime_s": st.airtime_s,
        }
