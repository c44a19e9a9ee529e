"""SLAM on FR079: accuracy against the published relations, and speed against real time.

    python benches/slam_speed.py [--log PATH] [--relations PATH] [--limit N]
                                 [--config JSON] [--no-loops] [--poses OUT.txt] [--json OUT|-]

Reads ``shared/data/fr079-corrected.log.gz`` with ``use_poses=False`` (its poses are already
corrected by GMapping and must not be seen), runs :class:`dynslam.perception.slam.Slam` over every scan
(constant-velocity prior: the log has no raw odometry), optimises the graph at the end and
scores the trajectory with the relation errors of Kümmerle et al. 2009 against
``shared/data/fr079.relations`` (times minus 1211.46 s, matched within ±0.05 s). It prints mean
± std of the translational and rotational errors, the scans per second, and the wall time of the
run against the 1061 s the log spans (reading the log is timed apart).

Published FR079 means (translational): scan matching alone 0.258 m, GMapping 0.061 m, graph
mapping 0.056 m, Cartographer 0.0452 m. Acceptance: at most 0.06 m, and faster than 20x real
time (under 53 s for the whole log on a 2-core machine).

The relation errors are those of ``dynslam.eval.slam.relation_errors`` when that module is
there, else of the private copy below (same definition).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from dynslam.io.datasets import open_dataset
from dynslam.perception.slam import Slam

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
FR079_OFFSET = 1211.46
TOLERANCE = 0.05


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b for (n, 3) arrays of poses."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    dth = np.angle(np.exp(1j * (b[:, 2] - a[:, 2])))
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, dth])


def _nearest(stamps: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    right = np.clip(np.searchsorted(stamps, times), 0, stamps.size - 1)
    left = np.clip(right - 1, 0, stamps.size - 1)
    index = np.where(np.abs(stamps[left] - times) <= np.abs(stamps[right] - times), left, right)
    return index, np.abs(stamps[index] - times) <= TOLERANCE + 1e-9


def relation_errors_private(
    stamps: np.ndarray, poses: np.ndarray, relations: np.ndarray, offset: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """(translational m, rotational rad, matched count): e = δ*⁻¹ ∘ (P(t1)⁻¹ ∘ P(t2))."""
    i, ok_i = _nearest(stamps, relations[:, 0] - offset)
    j, ok_j = _nearest(stamps, relations[:, 1] - offset)
    ok = ok_i & ok_j
    err = _between(relations[ok][:, [2, 3, 7]], _between(poses[i[ok]], poses[j[ok]]))
    return np.hypot(err[:, 0], err[:, 1]), np.abs(err[:, 2]), int(ok.sum())


def relation_errors(
    stamps: np.ndarray, poses: np.ndarray, relations: np.ndarray, offset: float
) -> tuple[np.ndarray, np.ndarray, int, str]:
    try:
        from dynslam.eval.slam import relation_errors as official
    except ImportError:
        return (*relation_errors_private(stamps, poses, relations, offset), "private copy")
    e = official(stamps, poses, relations, offset=offset, tolerance=TOLERANCE)
    return e.translational, e.rotational, e.matched, "dynslam.eval.slam"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--log", type=Path, default=DATA / "fr079-corrected.log.gz")
    ap.add_argument("--relations", type=Path, default=DATA / "fr079.relations")
    ap.add_argument("--limit", type=int, default=None, help="only the first N scans")
    ap.add_argument("--config", default="{}", help="JSON object of SlamConfig overrides")
    ap.add_argument("--no-loops", action="store_true", help="front end only (loop_closure=false)")
    ap.add_argument("--poses", type=Path, default=None, help="write 'stamp x y theta' lines here")
    ap.add_argument(
        "--json", default=None, help="write the summary as JSON to a file, or - for stdout"
    )
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    scans = list(open_dataset(args.log, use_poses=False))
    if args.limit:
        scans = scans[: args.limit]
    read_s = time.perf_counter() - t0
    config = json.loads(args.config)
    if args.no_loops:
        config["loop_closure"] = False

    slam = Slam(config)
    unmatched = 0
    t1 = time.perf_counter()
    for scan in scans:
        slam.update(scan)
        unmatched += not slam.last_update["matched"]
    slam.finish()
    run_s = time.perf_counter() - t1
    stamps, poses = slam.trajectory_arrays()
    span = float(stamps[-1] - stamps[0]) if stamps.size > 1 else 0.0

    relations = np.loadtxt(args.relations, ndmin=2)
    trans, rot, matched, source = relation_errors(stamps, poses, relations, FR079_OFFSET)
    summary = {
        "log": str(args.log),
        "scans": len(scans),
        "keyframes": slam.keyframes,
        "loop_closures": slam.loop_closures,
        "unmatched_scans": unmatched,
        "match_warnings": slam.warnings,
        "relations_matched": matched,
        "translational_mean_m": float(np.mean(trans)) if matched else math.nan,
        "translational_std_m": float(np.std(trans)) if matched else math.nan,
        "rotational_mean_deg": float(np.degrees(np.mean(rot))) if matched else math.nan,
        "rotational_std_deg": float(np.degrees(np.std(rot))) if matched else math.nan,
        "read_seconds": read_s,
        "slam_seconds": run_s,
        "scans_per_second": len(scans) / run_s if run_s > 0 else math.inf,
        "log_seconds": span,
        "times_real_time": span / run_s if run_s > 0 else math.inf,
        "relation_errors_from": source,
        "config": slam.config,
    }
    mode = "front end only" if args.no_loops else "with loop closure"
    print(f"FR079 SLAM ({mode}), {len(scans)} scans")
    print(
        f"  keyframes {slam.keyframes}, loop closures {slam.loop_closures}, "
        f"unmatched scans {unmatched}"
    )
    print(f"  match warnings {slam.warnings}")
    print(
        f"  relations {matched}: translational {summary['translational_mean_m']:.4f} ± "
        f"{summary['translational_std_m']:.4f} m, rotational {summary['rotational_mean_deg']:.3f} ± "
        f"{summary['rotational_std_deg']:.3f} deg   (errors by {source})"
    )
    print(
        f"  time: {run_s:.1f} s for {span:.0f} s of log = {summary['times_real_time']:.1f}x real "
        f"time, {summary['scans_per_second']:.0f} scans/s (reading the log: {read_s:.1f} s)"
    )
    if args.poses:
        table = np.column_stack([stamps, poses])
        np.savetxt(args.poses, table, fmt="%.6f", header="stamp x y theta")
    if args.json:
        text = json.dumps(summary, indent=2)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
