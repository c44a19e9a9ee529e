"""The live loop end to end against a :class:`~dynslam.sim.robot.SimulatedRobot` in this process
(:func:`run_e2e`): the tests' and benches' way to run the real loop, lidar over TCP and commands
over the simulated modem, around walking people."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from dynslam.devices.radio import load_key, lorasim
from dynslam.live.config import LiveConfig
from dynslam.live.loop import run_live
from dynslam.sim.robot import SimulatedRobot

__all__ = ["E2EResult", "run_e2e"]


@dataclass
class E2EResult:
    """One end-to-end run (:func:`run_e2e`)."""

    #: The live loop's summary (:class:`dynslam.live.LiveSummary`).
    live: Any
    #: :meth:`SimulatedRobot.summary` at the end.
    robot: dict
    #: Whether the robot's true position ended within ``goal_tolerance`` of the goal.
    reached: bool
    #: Distance (m) from the robot's true final position to the goal.
    goal_error: float
    #: Wall seconds of the whole run.
    wall_s: float
    #: The robot's true tick log (see :attr:`RobotTruth.log`).
    truth: np.ndarray


def run_e2e(
    world: str | Path,
    goal: tuple[float, float],
    key_file: str | Path,
    *,
    seed: int = 0,
    loss: float = 0.0,
    radio_seed: int = 1,
    channel: str = "e2e",
    watchdog_s: float = 2.0,
    max_time: float = 60.0,
    stop_event: threading.Event | None = None,
    on_cycle: Any = None,
    during: Any = None,
    goal_tolerance: float | None = None,
    people: str = "yielding",
    config: LiveConfig | None = None,
) -> E2EResult:
    """The live loop against a :class:`SimulatedRobot` in this process: the lidar over TCP on
    127.0.0.1, the commands over the simulated modem ``lorasim://channel`` with ``loss`` on
    both sides; ``people`` as for :class:`SimulatedRobot`. ``during(robot)`` runs in a thread
    alongside (fault injection). ``config`` holds the other settings of the live loop (default
    :class:`~dynslam.live.LiveConfig`'s); the lidar's address, the modem, the key, the goal, the
    start and ``max_time`` are this run's."""
    lorasim.reset(channel)
    key = load_key(key_file)
    opts = f"&loss={loss}" if loss else ""
    robot = SimulatedRobot(
        world, seed, key=key, radio_url=f"lorasim://{channel}?side=robot{opts}&seed={radio_seed + 1000}",
        watchdog_s=watchdog_s, people=people,
    )
    t0 = time.monotonic()
    robot.start()
    helper = None
    try:
        base = config or LiveConfig()
        config = replace(
            base,
            autonomy=replace(base.autonomy, mode="goal", goal=(float(goal[0]), float(goal[1]))),
            start=robot.start_pose,
            lidar=replace(base.lidar, host="127.0.0.1", port=robot.lidar_port),
            link=replace(base.link, radio_url=f"lorasim://{channel}?side=host{opts}&seed={radio_seed}", key_file=key_file),
            max_time=max_time,
        )
        if during is not None:
            helper = threading.Thread(target=during, args=(robot,), name="e2e-during", daemon=True)
            helper.start()
        summary = run_live(config, stop_event=stop_event, on_cycle=on_cycle)
    finally:
        robot.stop()
        if helper is not None:
            helper.join(5.0)
        lorasim.reset(channel)
    tol = config.autonomy.navigation.goal_tolerance if goal_tolerance is None else goal_tolerance
    err = math.dist(robot.pose[:2], goal)
    return E2EResult(summary, robot.summary(), err <= tol, err, time.monotonic() - t0, robot.truth.array())
