"""The settings of one live run (:class:`LiveConfig`): the robot's autonomy, the lidar, the LoRa
link, the command scheduling and the outputs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from dynslam.autonomy.config import AutonomyConfig
from dynslam.errors import DynslamError
from dynslam.io.config import Config, check_config
from dynslam.navigation import NavigationConfig

__all__ = ["LidarConfig", "LinkConfig", "LiveConfig", "OutputsConfig"]


@dataclass
class LidarConfig:
    """The LD-OEM and what the loop does when its scans are late or stop."""

    #: The LD-OEM's address.
    host: str = "192.168.1.10"
    port: int = 49152
    #: Motor speed to ask for (None: the device's flash setting).
    motor_hz: int | None = None
    #: Valid returns (m): the LD-OEM's 0.5 m to 250 m.
    range_min: float = 0.5
    range_max: float = 250.0
    #: Client time-outs (s) and reconnection back-off.
    connect_timeout: float = 1.0
    reply_timeout: float = 2.0
    stream_timeout: float = 1.0
    backoff_initial: float = 0.1
    backoff_max: float = 2.0
    #: Stop the robot when no scan came for this long (s).
    scan_timeout: float = 1.0
    #: Skip scans that arrive later than this (s) behind the stream (the loop fell behind).
    max_lag: float = 0.3


@dataclass
class LinkConfig:
    """The LoRa command link."""

    #: The host's modem: a serial device or a pyserial URL (``lorasim://name?side=host``).
    radio_url: str = "/dev/ttyUSB0"
    baudrate: int = 9600
    #: The link key file (mode 0600); None: ``$DYNSLAM_LORA_KEY`` or ``$DYNSLAM_LORA_KEY_FILE``.
    key_file: str | Path | None = None
    #: Retries per command, heartbeat period (s), duty-cycle budget, radio settings.
    retries: int = 3
    heartbeat_s: float = 0.65
    duty_cycle: float = 0.10
    sf: int = 7
    bw_hz: float = 125_000.0


@dataclass
class OutputsConfig:
    """What a live run writes and shows on the side."""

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


def _live_autonomy() -> AutonomyConfig:
    # The velocity check commits to its step aside (``avoid_commit_weight`` 1.0): the radio
    # passes an evasive velocity about every half second, and one that swings from side to side
    # every cycle has the robot execute whichever got through, across the walker's way.
    return AutonomyConfig(mode="goal", navigation=NavigationConfig(avoid_commit_weight=1.0))


@dataclass
class LiveConfig(Config):
    """One live run.

    The command scheduling is not a table of its own: the
    :class:`~dynslam.live.commander.Commander` reads it from the LiveConfig it is given.
    """

    WHAT = "live config"

    #: Mode ("goal" by default: give a goal, or mode "explore"), goal, grid, detector, SLAM and
    #: navigation parameters.
    autonomy: AutonomyConfig = field(default_factory=_live_autonomy)
    #: The lidar's pose (x, y, theta) in the world frame at the start (the frame of the goal and
    #: of the waypoints sent to the robot).
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    #: Command scheduling (see :mod:`dynslam.live.commander`): at most one command every
    #: ``command_interval`` s, a step aside sent again when it changed by more than
    #: ``velocity_change`` m/s.
    command_interval: float = 0.7
    velocity_change: float = 0.1
    #: When the step aside the navigator wants differs by more than this (m/s) from what the
    #: robot executes (the velocity it was sent, or its measured velocity along a path) and
    #: cannot be sent yet (``command_interval``, or a command in flight), and standing is
    #: nearer the wanted one than going on, the robot is stopped at once: a stop pre-empts,
    #: and a set-point chosen a second ago against a walker who has moved since is no safer
    #: than standing (None: wait for the interval).
    stale_stop_change: float | None = 0.3
    #: Paths: at most this many waypoints, simplified to within ``path_tolerance`` (m), sent
    #: again when the path differs by more than ``resend_distance`` (m).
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
    outputs: OutputsConfig = field(default_factory=OutputsConfig)

    def validate(self, source: str | None = None) -> None:
        """Raise :class:`DynslamError` naming the first bad setting."""
        where = source or self.WHAT
        check_config(self.to_dict(), LiveConfig, where)
        self.autonomy.validate(where, "autonomy.")
        if len(self.start) != 3:
            raise DynslamError(f"{where}: start must be a pose (x, y, theta), got {self.start}")
        if self.stale_stop_change is not None and not self.stale_stop_change >= 0:
            raise DynslamError(
                f"{where}: stale_stop_change must be None or a finite speed >= 0 (m/s), got {self.stale_stop_change}"
            )
        if not 1 <= self.max_waypoints <= 9 * 256:
            raise DynslamError(f"{where}: max_waypoints must be 1..2304, got {self.max_waypoints}")
