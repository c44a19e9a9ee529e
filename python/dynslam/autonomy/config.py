"""The settings of one robot's autonomy (:class:`AutonomyConfig`), the part both drivers share:
what the robot does (mode, goal), the grid it builds, and the detector's, SLAM's and navigation's
parameters. ``LiveConfig`` and ``ClosedLoopConfig`` hold one each, beside their own settings."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from dynslam.errors import DynslamError
from dynslam.io.config import Config, check_config
from dynslam.navigation import NavigationConfig
from dynslam.perception.detection import DetectorConfig
from dynslam.perception.slam import Slam, default_config

__all__ = ["AutonomyConfig"]


@dataclass
class AutonomyConfig(Config):
    """What one robot does and the parameters it does it with.

    ``slam`` is the core's SLAM configuration (:func:`dynslam.perception.slam.default_config`
    lists the parameters and their defaults, which live in the Rust core): give the parameters to
    change, and the rest are filled in from the core's defaults, so that a written config holds
    every parameter the run used.
    """

    WHAT = "autonomy config"

    #: "explore" (frontier goals until none is reachable) or "goal" (drive to ``goal``).
    mode: Literal["explore", "goal"] = "explore"
    #: The goal (x, y) in the world frame, for ``mode = "goal"``.
    goal: tuple[float, float] | None = None
    #: Occupancy grid resolution (m).
    resolution: float = 0.05
    #: Detector parameters. The cycle decides at once (no lag, no track continuation).
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    #: SLAM parameters: the core's defaults, with these changed.
    slam: dict[str, Any] = field(default_factory=dict)
    #: Navigation parameters.
    navigation: NavigationConfig = field(default_factory=NavigationConfig)

    def __post_init__(self) -> None:
        self.slam = {**default_config(), **self.slam}

    def goal_point(self) -> tuple[float, float] | None:
        """The goal as two floats (a file may give whole numbers), or None."""
        return None if self.goal is None else (float(self.goal[0]), float(self.goal[1]))

    def validate(self, source: str | None = None, prefix: str = "") -> None:
        """Raise :class:`DynslamError` naming the first bad setting (``prefix`` qualifies it
        where the config is nested: ``"autonomy."``): the types, the mode and its goal, the
        resolution, then the detector's, navigation's and SLAM's own checks."""
        where = source or self.WHAT
        check_config(self.to_dict(), AutonomyConfig, where, prefix)
        if self.mode not in ("goal", "explore"):
            raise DynslamError(f"{where}: {prefix}mode must be 'goal' or 'explore', got {self.mode!r}")
        if self.goal is not None:
            goal = tuple(self.goal)
            if len(goal) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in goal):
                raise DynslamError(f"{where}: {prefix}goal must be two finite numbers (x, y), got {self.goal}")
        elif self.mode == "goal":
            raise DynslamError(f"{where}: {prefix}goal: mode 'goal' needs a goal (x, y)")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise DynslamError(f"{where}: {prefix}resolution must be a positive number of metres, got {self.resolution}")
        self.navigation.validate(where, f"{prefix}navigation.")
        # The core checks the detector's ranges; its errors name the parameter.
        self.detector.validate(f"{where}: {prefix}detector")
        Slam(self.slam, source=f"{where}: {prefix}slam")
