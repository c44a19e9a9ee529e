"""The scoring commands: ``eval`` (detections against truth) and ``eval-slam`` (relation errors
of a trajectory)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dynslam.cli.common import Commands
from dynslam.errors import DynslamError

__all__ = ["add_commands"]


def add_commands(sub: Commands) -> None:
    """``eval`` and ``eval-slam``."""
    p = sub.add_parser("eval", help="score detections against simulator truth")
    p.add_argument("detections", type=Path, help="detections, JSON Lines")
    p.add_argument("truth", type=Path, help="SCENARIO.truth.json")
    p.add_argument("--radius", type=float, default=0.5, help="match radius in metres")
    p.add_argument(
        "--poses", type=Path,
        help="for a truth with \"frame\": \"sensor\" (labels in each scan's laser frame): the laser "
        "pose of each scan the detections were made at (dynslam detect --poses-out); default the "
        "truth's own scan poses",
    )
    p.add_argument("--json", action="store_true", help="print the scores as JSON")
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser("eval-slam", help="relation errors of a trajectory (Kuemmerle et al. 2009)")
    p.add_argument("poses", type=Path, help="poses, one line a scan: stamp x y theta")
    p.add_argument("relations", type=Path, help="relations: t1 t2 dx dy dz roll pitch yaw")
    p.add_argument("--offset", type=float, default=0.0, help="seconds subtracted from relation times")
    p.add_argument("--tolerance", type=float, default=0.05, help="stamp matching tolerance (s)")
    p.add_argument("--json", action="store_true", help="print the errors as JSON")
    p.set_defaults(func=_cmd_eval_slam)


def _cmd_eval_slam(args: argparse.Namespace) -> int:
    from dynslam.eval.slam import evaluate_files

    result = evaluate_files(args.poses, args.relations, offset=args.offset, tolerance=args.tolerance)
    print(json.dumps(result.to_dict(), allow_nan=False) if args.json else result.format_table())
    # Nothing matched almost always means a wrong --offset: say so through the exit status.
    return 1 if result.matched == 0 else 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from dynslam.eval.detections import in_frame_of, load_detections, load_truth, score

    truth = load_truth(args.truth)
    detections = load_detections(args.detections)
    _check_same_log(detections, truth, args.truth)
    poses = None
    if args.poses is not None:
        from dynslam.eval.slam import read_poses

        stamps, rows = read_poses(args.poses)
        if len(stamps) != len(truth.scans):
            raise DynslamError(f"{args.poses}: {len(stamps)} poses but {len(truth.scans)} scans in {args.truth}")
        for k, (stamp, ts) in enumerate(zip(stamps, truth.scans)):
            if abs(float(stamp) - ts.stamp) > 1e-3:
                raise DynslamError(f"{args.poses}: pose {k} has stamp {stamp}, scan {k} of {args.truth} {ts.stamp}")
        poses = rows.tolist()
    result = score(detections, in_frame_of(truth, poses), match_radius=args.radius)
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(result.format_table())
    return 0


def _check_same_log(detections, truth, truth_path: Path) -> None:
    """Raise naming the first detection whose stamp is not that of its scan in the truth: the
    detections were made on another log (a scan count that happens to agree says nothing)."""
    for d in detections:
        if 0 <= d.scan < len(truth.scans):
            expected = truth.scans[d.scan].stamp
            # Both files write the log's stamps exactly; the margin is for hand-made files.
            if abs(d.stamp - expected) > 1e-6:
                raise DynslamError(
                    f"{d.source}:{d.line}: scan {d.scan} has stamp {d.stamp!r}, but scan {d.scan} "
                    f"of {truth_path} (scenario {truth.scenario!r}) has stamp {expected!r}: the "
                    "detections are of another log"
                )
