"""Detection quality over the simulator's scenarios: literal against default mode.

    python benches/detection_quality.py [--seeds 5] [--scenarios a,b] [--noise realistic]
        [--poses slam [--no-log-poses]] [--json out.json]

For each scenario and seed it simulates the scenario (``--noise realistic`` for the realistic lidar
model, whose logs carry drifting odometry), runs the detector in both modes on the log's poses or
SLAM's (``--poses slam``: as ``dynslam detect --poses slam``, SLAM takes the log's drifting
odometry as its motion prior; ``--no-log-poses`` runs it on the scans alone), and scores the detections with ``dynslam eval``'s rule, the movers
carried into the frame of the poses used (detection is scored, not localisation). It
prints a Markdown table of the pooled counts per scenario and mode, and the tracking figures of
the default mode (id switches, speed error of confirmed tracks).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from dynslam import sim
from dynslam.io.datasets import open_dataset
from dynslam.perception.detection import DetectorConfig, detect_log
import numpy as np

from dynslam.eval.detections import Detection, in_frame_of, in_sensor_frame, load_truth, score, tracking_score


def _slam_poses(log: Path, use_log_poses: bool = True) -> list:
    """SLAM's laser poses over the log, anchored at the log's first pose (as ``--poses slam``);
    ``use_log_poses`` gives SLAM the log's odometry as its motion prior, as ``dynslam detect``."""
    from dynslam.geometry import compose
    from dynslam.perception.slam import Slam

    slam = Slam()
    scans = list(open_dataset(log, use_poses=use_log_poses))
    for scan in scans:
        slam.update(scan)
    slam.finish()
    _stamps, poses = slam.trajectory_arrays()
    first = next(iter(open_dataset(log))).pose
    return [compose(first, p) for p in poses]


def run_one(
    name: str, seed: int, mode: str, work: Path, noise: str | None = None, poses: str = "log", use_log_poses: bool = True
) -> dict:
    run = sim.simulate(name, work / f"{name}-{seed}", seed=seed, noise=noise)
    truth = load_truth(run.truth_path)
    detections: list[Detection] = []

    def keep(_scan, objects) -> None:
        for o in objects:
            r = o.to_record()
            detections.append(Detection(
                scan=r["scan"], stamp=r["stamp"], center=tuple(r["center"]), bbox=tuple(r["bbox"]),
                points=r["points"], track=r["track"],
                velocity=None if r["velocity"] is None else tuple(r["velocity"]),
            ))

    scans = list(open_dataset(run.log_path))
    if poses == "slam":
        for scan, pose in zip(scans, _slam_poses(run.log_path, use_log_poses)):
            scan.pose = np.asarray(pose)
    used = [s.pose for s in scans]
    totals = detect_log(scans, DetectorConfig(mode=mode), on_objects=keep)
    # The movers as seen from each scan, carried by the poses the detector used: this scores
    # detection, not localisation (drifting odometry moves labels and detections alike).
    truth = in_frame_of(in_sensor_frame(truth), used)
    result = score(detections, truth)
    tracking = tracking_score(detections, truth, result)
    return {
        "tp": result.tp, "fp": result.fp, "fn": result.fn, "scans": result.scans,
        "ms": totals.ms_per_cycle, "tracking": tracking.to_dict(),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--scenarios", default=",".join(sim.scenario_names()))
    parser.add_argument("--modes", default="literal,default")
    parser.add_argument("--noise", choices=sim.NOISE_MODELS, help="override the scenarios' lidar model")
    parser.add_argument("--poses", choices=["log", "slam"], default="log",
                        help="the log's poses (drifting odometry with --noise realistic) or SLAM's")
    parser.add_argument("--no-log-poses", action="store_true",
                        help="with --poses slam: SLAM without the log's odometry (dynslam detect --no-log-poses)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios.split(","):
            for mode in args.modes.split(","):
                runs = [run_one(name, seed, mode, Path(tmp), args.noise, args.poses, not args.no_log_poses) for seed in range(args.seeds)]
                tp, fp, fn = (sum(r[k] for r in runs) for k in ("tp", "fp", "fn"))
                scans = sum(r["scans"] for r in runs)
                precision = tp / (tp + fp) if tp + fp else 1.0
                recall = tp / (tp + fn) if tp + fn else 1.0
                worst_p = min((r["tp"] / (r["tp"] + r["fp"]) if r["tp"] + r["fp"] else 1.0) for r in runs)
                worst_r = min((r["tp"] / (r["tp"] + r["fn"]) if r["tp"] + r["fn"] else 1.0) for r in runs)
                row = {
                    "scenario": name, "mode": mode, "seeds": args.seeds, "tp": tp, "fp": fp, "fn": fn,
                    "precision": precision, "recall": recall,
                    "worst_seed_precision": worst_p, "worst_seed_recall": worst_r,
                    "fp_per_100_scans": 100.0 * fp / scans if scans else 0.0,
                    "ms_per_cycle": sum(r["ms"] for r in runs) / len(runs),
                    "id_switches": sum(r["tracking"]["id_switches"] for r in runs),
                    "speed_within_10pct": [round(r["tracking"]["within_10_percent"], 3) for r in runs],
                    "median_speed_error": max(r["tracking"]["median_speed_error"] for r in runs),
                    "worst_mean_speed_error": max(r["tracking"]["worst_mean_speed_error"] for r in runs),
                    "tracks_within_10pct": sum(r["tracking"]["tracks_within_10_percent"] for r in runs),
                    "tracks_with_speed": sum(r["tracking"]["tracks_with_speed"] for r in runs),
                    "swapped_samples": sum(r["tracking"]["swapped_samples"] for r in runs),
                }
                rows.append(row)
                row["f1"] = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
                print(f"{name} {mode}: P {precision:.3f} R {recall:.3f} F1 {row['f1']:.3f} FP/100 {row['fp_per_100_scans']:.2f}",
                      file=sys.stderr)
    odometry = ", without the log's odometry" if args.poses == "slam" and args.no_log_poses else ""
    print(f"noise: {args.noise or 'as the scenario says'}, poses: {args.poses}{odometry}")
    print("| scenario | mode | P | R | worst-seed P | worst-seed R | FP/100 scans | id switches | median speed err | worst track mean-speed err | tracks within 10 % | ms/cycle |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['mode']} | {r['precision']:.3f} | {r['recall']:.3f} | "
              f"{r['worst_seed_precision']:.3f} | {r['worst_seed_recall']:.3f} | {r['fp_per_100_scans']:.2f} | "
              f"{r['id_switches']} | {r['median_speed_error']:.3f} | {r['worst_mean_speed_error']:.3f} | "
              f"{r['tracks_within_10pct']}/{r['tracks_with_speed']} | {r['ms_per_cycle']:.3f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
