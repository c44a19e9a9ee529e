"""Simulated runs: a scenario in, a CARMEN log and a ground-truth file out.

The simulation itself (ray casting, movers, noise) runs in the Rust core; this module turns its
scans into :class:`~dynslam.io.datasets.Scan` objects and writes files.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynslam import _core
from dynslam.errors import DynslamError
from dynslam.io.datasets import RobotLaser1Writer, Scan
from dynslam.io.outputs import cannot_write, check_outputs, write_text
from dynslam.io.worlds import DEFAULT_SCENARIO, load_simulator

__all__ = ["DEFAULT_MAX_SCANS", "TRUTH_FORMAT", "SimRun", "iter_scans", "simulate", "to_scan", "truth_record"]

#: Format tag of the ground-truth files.
TRUTH_FORMAT = "dynslam-truth/1"
#: Most scans :func:`simulate` records unless told otherwise (``--max-scans``): over half an
#: hour at 10 Hz, about 350 MB of log and truth at 720 beams. A world asking for more is more
#: likely a typo than a plan, and would fill the disk.
DEFAULT_MAX_SCANS = 20_000


def to_scan(sim: _core.Simulator, s: _core.SimScan, angles: np.ndarray) -> Scan:
    """A simulated scan as a :class:`Scan`, with the pose a robot would log: the exact laser
    pose with the ideal noise model, one that drifts like wheel odometry with the realistic one
    (the true pose is in :func:`truth_record`)."""
    return Scan(
        ranges=s.ranges,
        angles=angles,
        stamp=s.stamp,
        range_min=sim.range_min,
        range_max=sim.range_max,
        pose=np.asarray(s.logged_pose),
        index=s.index,
        origin=f"{sim.name}#{s.index}",
    )


def truth_record(s: _core.SimScan) -> dict:
    """The ground truth of one scan, as stored in the truth file: ``pose`` is the true laser
    pose, ``logged_pose`` the one the log holds (they differ with the realistic noise model)."""
    return {
        "scan": s.index,
        "stamp": s.stamp,
        "pose": list(s.pose),
        "logged_pose": list(s.logged_pose),
        "labels": s.labels.tolist(),
        "movers": s.movers,
    }


@dataclass
class SimRun:
    """What :func:`simulate` wrote."""

    scenario: str
    seed: int
    log_path: Path
    truth_path: Path
    scans: int
    beams: int
    #: Scans and movers counted by the scoring rule (moving > 0.2 m/s, >= 5 beams), summed.
    counted_mover_scans: int
    #: The lidar noise model simulated: "ideal" or "realistic".
    noise: str = "ideal"


def iter_scans(sim: _core.Simulator) -> Iterator[tuple[Scan, _core.SimScan]]:
    """Every scan of the scenario with its truth."""
    angles = np.asarray(sim.angles)
    while (s := sim.next_scan()) is not None:
        yield to_scan(sim, s, angles), s


def _truth(sim: _core.Simulator, seed: int, spec: dict, records: list[dict]) -> dict:
    """The ground-truth file's content (``dynslam-truth/1``) of a run of ``sim``."""
    return {
        "format": TRUTH_FORMAT,
        "scenario": sim.name,
        "seed": seed,
        "lidar": {
            "start_angle": float(sim.angles[0]),
            "step": float(sim.angles[1] - sim.angles[0]) if len(sim.angles) > 1 else 0.0,
            "beams": len(sim.angles),
            "range_min": sim.range_min,
            "range_max": sim.range_max,
            "rate_hz": sim.rate_hz,
            "scan_interval": sim.interval,
            "noise": sim.noise,
        },
        "movers": [{k: m[k] for k in ("id", "kind", "name", "body")} for m in sim.movers()],
        "world": spec,
        "scans": records,
    }


def simulate(
    scenario: str | Path = DEFAULT_SCENARIO,
    out_dir: str | Path = ".",
    seed: int = 0,
    progress: bool = False,
    noise: str | None = None,
    max_scans: int = DEFAULT_MAX_SCANS,
) -> SimRun:
    """Runs a scenario; writes ``NAME.clf`` (CARMEN ROBOTLASER1) and ``NAME.truth.json``.

    ``noise`` overrides the world's lidar noise model (see :func:`load_simulator`). The log's
    poses are the logged ones (drifting odometry with ``realistic``), the truth file's the true
    ones. A scenario of more than ``max_scans`` scans is refused before anything is written, as
    are outputs that cannot be written (:func:`dynslam.io.outputs.check_outputs`). The two files
    replace the previous ones together, once both are complete, so that an error (a full disk)
    leaves the previous pair as it was and names the file.
    """
    sim = load_simulator(scenario, seed, noise)
    if sim.scans > max_scans:
        raise DynslamError(
            f"{scenario}: scans = {sim.scans} is more than max_scans = {max_scans} "
            "(--max-scans raises the limit)"
        )
    out = Path(out_dir)
    log_path = out / f"{sim.name}.clf"
    truth_path = out / f"{sim.name}.truth.json"
    check_outputs([log_path, truth_path], [Path(scenario)], make_folders=True)
    out.mkdir(parents=True, exist_ok=True)
    spec = json.loads(sim.spec_json())
    records: list[dict] = []
    counted = 0

    def scans() -> Iterator[Scan]:
        nonlocal counted
        pairs = iter_scans(sim)
        if progress:
            from tqdm import tqdm

            pairs = tqdm(pairs, total=sim.scans, desc=f"sim {sim.name}", unit="scan")
        for scan, truth in pairs:
            records.append(truth_record(truth))
            counted += sum(1 for m in truth.movers if m["speed"] > 0.2 and m["hits"] >= 5)
            yield scan

    # The pair is replaced together once both are complete (the truth renamed just before the
    # log): an error leaves the previous log and truth as they were.
    try:
        with RobotLaser1Writer(log_path, "dynslam-sim") as log:
            for scan in scans():
                log.write(scan)
            log.flush()
            truth = _truth(sim, seed, spec, records)
            write_text(truth_path, json.dumps(truth, separators=(",", ":")))
    except OSError as error:  # the log's (write_text names the truth in its own error)
        raise cannot_write(log_path, error) from None
    return SimRun(
        scenario=sim.name,
        seed=seed,
        log_path=log_path,
        truth_path=truth_path,
        scans=len(records),
        beams=len(sim.angles),
        counted_mover_scans=counted,
        noise=sim.noise,
    )
