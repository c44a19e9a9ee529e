"""Simulated runs: a scenario in, a CARMEN log and a ground-truth file out.

The simulation itself (ray casting, movers, noise) runs in the Rust core; this module turns its
scans into :class:`~dynslam.datasets.Scan` objects and writes files.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynslam import _core
from dynslam.datasets import Scan, write_robotlaser1
from dynslam.errors import DynslamError

__all__ = [
    "DEFAULT_SCENARIO",
    "NOISE_MODELS",
    "TRUTH_FORMAT",
    "SimRun",
    "load_simulator",
    "scenario_names",
    "simulate",
    "truth_record",
]

#: The scenario run when none is named.
DEFAULT_SCENARIO: str = _core.DEFAULT_SCENARIO
#: Format tag of the ground-truth files.
TRUTH_FORMAT = "dynslam-truth/1"
#: The lidar noise models a world's ``[lidar] noise`` (or the ``noise=`` override) may name:
#: ``ideal`` (exact geometry and poses, the default) and ``realistic`` (range noise growing with
#: range and incidence, mixed pixels, jitter, reflectivity dropouts, drifting logged poses).
NOISE_MODELS: tuple[str, ...] = ("ideal", "realistic")


def scenario_names() -> list[str]:
    """Names of the built-in scenarios, the default first."""
    return list(_core.scenario_names())


def load_simulator(
    scenario: str | Path, seed: int = 0, noise: str | None = None
) -> _core.Simulator:
    """A simulator for a built-in scenario name or a world file (``.toml`` or ``.json``).

    ``noise`` (``"ideal"`` or ``"realistic"``) overrides the world's ``[lidar] noise``; ``None``
    keeps it (``ideal`` unless the world says otherwise).
    """
    if seed < 0:
        raise DynslamError(f"seed must be >= 0, got {seed}")
    if noise is not None and noise not in NOISE_MODELS:
        raise DynslamError(f"noise must be one of {', '.join(NOISE_MODELS)}, got {noise!r}")
    path = Path(scenario)
    if path.suffix.lower() in (".toml", ".json"):
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise DynslamError(f"{path}: cannot read world file: {e.strerror}") from e
        if path.suffix.lower() == ".toml":
            return _core.Simulator.from_toml(text, str(path), seed, noise)
        return _core.Simulator.from_json(text, str(path), seed, noise)
    return _core.Simulator.scenario(str(scenario), seed, noise)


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


def simulate(
    scenario: str | Path = DEFAULT_SCENARIO,
    out_dir: str | Path = ".",
    seed: int = 0,
    progress: bool = False,
    noise: str | None = None,
) -> SimRun:
    """Runs a scenario; writes ``NAME.clf`` (CARMEN ROBOTLASER1) and ``NAME.truth.json``.

    ``noise`` overrides the world's lidar noise model (see :func:`load_simulator`). The log's
    poses are the logged ones (drifting odometry with ``realistic``), the truth file's the true
    ones.
    """
    sim = load_simulator(scenario, seed, noise)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / f"{sim.name}.clf"
    truth_path = out / f"{sim.name}.truth.json"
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

    write_robotlaser1(log_path, scans(), hostname="dynslam-sim")
    truth = {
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
        "movers": [
            {"id": i, "kind": m["kind"], "name": m.get("name", ""), "body": m.get("body", "legs")}
            for i, m in enumerate(spec.get("movers", []))
        ],
        "world": spec,
        "scans": records,
    }
    truth_path.write_text(json.dumps(truth, separators=(",", ":")), encoding="utf-8")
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
