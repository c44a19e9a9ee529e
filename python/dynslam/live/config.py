"""The settings of one live run (:class:`LiveConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from dynslam.navigation import NavigationConfig
from dynslam.perception.detection import DetectorConfig

__all__ = ["LiveConfig"]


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
