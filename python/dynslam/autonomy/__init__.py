"""The autonomy cycle that both drivers (``sim.closed_loop`` and ``live``) run:
:class:`~dynslam.autonomy.cycle.Cycle` (scan -> pose -> objects -> map -> plan -> velocity),
whose perception half is :mod:`~dynslam.perception.perception`, with its settings
:class:`~dynslam.autonomy.config.AutonomyConfig`."""

from dynslam.autonomy.config import AutonomyConfig
from dynslam.autonomy.cycle import Cycle

__all__ = ["AutonomyConfig", "Cycle"]
