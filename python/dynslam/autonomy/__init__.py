"""The autonomy cycle that both drivers (``sim.closed_loop`` and ``live``) run:
:class:`~dynslam.autonomy.cycle.Cycle` (scan -> pose -> objects -> map -> plan -> velocity), whose
perception half is :mod:`~dynslam.autonomy.perception`."""

from dynslam.autonomy.cycle import Cycle

__all__ = ["Cycle"]
