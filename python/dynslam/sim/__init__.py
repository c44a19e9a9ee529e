"""The simulator's drivers and truth: simulated logs (:mod:`~dynslam.sim.world`), the closed
loop (:mod:`~dynslam.sim.closed_loop`) and the simulated robot (:mod:`~dynslam.sim.robot`).

The world-file reader is :mod:`dynslam.io.worlds`; it is re-exported here because a simulated
run starts from it.
"""

from dynslam.io.worlds import DEFAULT_SCENARIO, NOISE_MODELS, check_name, load_simulator, scenario_names
from dynslam.sim.world import DEFAULT_MAX_SCANS, TRUTH_FORMAT, SimRun, iter_scans, simulate, to_scan, truth_record

__all__ = [
    "DEFAULT_MAX_SCANS",
    "DEFAULT_SCENARIO",
    "NOISE_MODELS",
    "TRUTH_FORMAT",
    "SimRun",
    "check_name",
    "iter_scans",
    "load_simulator",
    "scenario_names",
    "simulate",
    "to_scan",
    "truth_record",
]
