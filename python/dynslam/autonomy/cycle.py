"""One autonomy cycle, the same for both drivers (:func:`dynslam.sim.closed_loop.run` and
:func:`dynslam.live.run_live`): scan -> pose (SLAM, or given) -> objects -> occupancy without the
dynamic returns -> the navigation map every ``map_period`` -> plan -> velocity check. The cycle,
not perception, decides when the navigation map is rebuilt.

A driver hands :meth:`Cycle.step` the scan, what it measured of the robot's velocity and what
the robot is executing, and gets the :class:`~dynslam.records.CycleRecord` of the cycle back;
it turns the decided velocity into a command (the simulator, the radio) itself.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Sequence

import numpy as np

from dynslam.autonomy.config import AutonomyConfig
from dynslam.perception.perception import Perception
from dynslam.geometry import pose_tuple
from dynslam.io.datasets import Scan
from dynslam.navigation import Navigator, NavStep
from dynslam.perception.slam import Slam
from dynslam.records import CycleRecord, GridSnapshot, ObjectRecord

__all__ = ["Cycle"]


class Cycle:
    """The autonomy of one robot: its :class:`Perception` and :class:`Navigator`, stepped once
    a scan, as ``config`` (validated here) sets them. ``start`` is the laser's world pose at the
    first scan (SLAM's poses are composed onto it); ``slam`` False runs no SLAM and takes the
    pose each :meth:`step` is given."""

    def __init__(self, config: AutonomyConfig, start: Sequence[float] | np.ndarray, *, slam: bool = True) -> None:
        config.validate()
        self.config = config
        nav = config.navigation
        self.navigator = Navigator(nav, mode=config.mode, goal=config.goal_point())
        self.perception = Perception(
            np.asarray(start, dtype=np.float64),
            # The cycle builds its grid as it goes: SLAM need not keep the scans for a map.
            slam=Slam(config.slam, keep_scans=False) if slam else None,
            detector=config.detector,
            resolution=config.resolution,
            max_free_range=nav.sensor_range + 1.0,
        )
        #: The occupancy grid the robot builds (dynamic returns left out).
        self.grid = self.perception.grid
        # When the navigator's map was last rebuilt from the grid (the cycle's clock).
        self._last_map = -math.inf
        self._index = 0
        self._decision: NavStep | None = None
        # (stamp, pose) of the last scans: the velocity where nothing measures it.
        self._poses: deque[tuple[float, np.ndarray]] = deque(maxlen=8)

    @property
    def decision(self) -> NavStep | None:
        """The navigator's decision in the last :meth:`step` (None before the first): the path,
        stop and step aside, for a driver that sends more than a velocity (the live commander)."""
        return self._decision

    def step(
        self,
        scan: Scan,
        now: float,
        measured_velocity: Sequence[float] | np.ndarray | None,
        executing: tuple[float, float] | None,
        *,
        odometry: np.ndarray | None = None,
        pose: np.ndarray | None = None,
    ) -> CycleRecord:
        """One scan at time ``now``: ``measured_velocity`` (vx, vy) is the robot's world-frame
        velocity as the driver knows it, or None to estimate it from the poses of the last 8
        scans; ``executing`` is the step aside the robot is executing (see
        :meth:`Navigator.step`). ``odometry`` goes to SLAM; ``pose`` is the pose without SLAM.

        The record's ``command`` is the velocity decided (world frame), ``cycle_ms`` the time of
        this cycle (building the record left out), ``true_pose`` and ``movers`` are for the
        driver to fill in when it knows them."""
        cfg = self.navigator.config
        t0 = time.perf_counter()
        seen = self.perception.step(scan, odometry=odometry, pose=pose)
        # The navigation map is rebuilt every map_period, not every scan: rebuilding it (padding,
        # inflation over the whole grid) every cycle would cost each cycle that much, and the
        # static map changes little within half a second; the objects enter it every step.
        map_rebuilt = now - self._last_map >= cfg.map_period
        if map_rebuilt:
            self.navigator.set_map(self.grid)
            self._last_map = now
        self._poses.append((now, seen.pose.copy()))
        if measured_velocity is None:
            t_old, p_old = self._poses[0]
            velocity = (seen.pose[:2] - p_old[:2]) / (now - t_old) if now - t_old > 1e-3 else np.zeros(2)
        else:
            velocity = np.asarray(measured_velocity, dtype=np.float64)
        step = self.navigator.step(seen.pose, velocity, seen.objects, seen.tracks, now, executing)
        elapsed_ms = (time.perf_counter() - t0) * 1000.0

        grid = self.grid
        record = CycleRecord(
            index=self._index,
            stamp=now,
            pose=pose_tuple(seen.pose),
            true_pose=None,
            points=scan.points_global(seen.pose),
            dynamic=seen.dynamic[np.flatnonzero(scan.valid)],
            objects=[ObjectRecord(center=o.center, bbox=o.bbox, track=o.track, velocity=o.velocity) for o in seen.objects],
            predictions=self.perception.detector.predictions(cfg.prediction_horizon, cfg.prediction_step),
            path=step.path,
            replan=step.replan,
            stopped=step.stopped,
            evasive=step.evasive,
            goal=self.navigator.goal,
            command=(float(step.velocity[0]), float(step.velocity[1]), 0.0),
            grid=GridSnapshot(grid.classify(), grid.origin, grid.resolution) if map_rebuilt else None,
            cycle_ms=elapsed_ms,
            robot_radius=cfg.robot_radius,
            velocity=(float(velocity[0]), float(velocity[1])),
        )
        self._index += 1
        self._decision = step
        return record
