"""The ``dynslam`` command line."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from dynslam.errors import DynslamError

__all__ = ["main"]


def _cmd_sim(args: argparse.Namespace) -> int:
    from dynslam import sim

    if args.list:
        for name in sim.scenario_names():
            description = sim.load_simulator(name).description
            print(f"{name:20s} {description}")
        return 0
    run = sim.simulate(
        args.scenario,
        args.out,
        seed=args.seed,
        progress=not args.quiet,
        noise=args.noise,
        max_scans=args.max_scans,
    )
    print(
        f"scenario {run.scenario} (seed {run.seed}, {run.noise} lidar): "
        f"{run.scans} scans of {run.beams} beams"
    )
    print(f"  scored mover sightings: {run.counted_mover_scans}")
    print(f"  log:   {run.log_path}")
    print(f"  truth: {run.truth_path}")
    return 0


def _cmd_detect(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from dynslam.datasets import open_dataset
    from dynslam.detection import DetectorConfig, detect_log
    from dynslam.evaluation import write_detections
    from dynslam.outputs import check_outputs, replacing

    poses_file = None if args.poses in ("log", "fixed", "slam") else Path(args.poses)
    check_outputs(
        [args.out, args.poses_out],
        [args.log, args.config, poses_file, args.footprint and Path(args.footprint)],
    )
    config = (
        DetectorConfig.from_toml(args.config)
        if args.config
        else DetectorConfig()
    )
    if args.literal:
        config.mode = "literal"
    footprint = _footprint(args)
    limits = _read_limits(args)
    dataset = open_dataset(args.log, footprint=footprint, limits=limits)
    table = None
    slam_run = None
    if args.poses == "slam":
        slam_run = _slam_log(
            args.log, use_poses=not args.no_log_poses, quiet=args.quiet, footprint=footprint, limits=limits
        )
    elif poses_file is not None:
        from dynslam.slam_eval import read_poses

        stamps, poses = read_poses(poses_file)
        table = {float(s): p for s, p in zip(stamps, poses)}

    def scans():
        if slam_run is not None:
            # The scans SLAM took, at their optimised poses: no second read of the log.
            for scan, pose in zip(slam_run["slam"].taken, slam_run["poses"]):
                scan.pose = np.asarray(pose)
                yield scan
            return
        for scan in dataset:
            if args.poses == "fixed":
                scan.pose = np.zeros(3)
            elif table is not None:
                pose = table.get(scan.stamp)
                if pose is None:
                    raise DynslamError(f"{args.poses}: no pose for scan {scan.index} (stamp {scan.stamp})")
                scan.pose = np.asarray(pose)
            elif scan.pose is None:
                raise DynslamError(
                    f"{args.log}: scan {scan.index} has no pose; for a stationary sensor use --poses fixed"
                )
            yield scan

    records: list[dict] = []
    used: list[tuple[float, np.ndarray]] = []

    def collect(scan, objects) -> None:
        records.extend(o.to_record() for o in objects)
        if scan is not None:  # None: the objects still waiting after the last scan
            used.append((float(scan.stamp), np.asarray(scan.pose, dtype=np.float64)))

    progress = tqdm(scans(), desc=f"detect {dataset.name}", unit="scan", disable=args.quiet or None)
    run = detect_log(progress, config, on_objects=collect)
    if run.scans == 0:
        raise _no_scans(args.log, dataset.stats)
    with replacing(args.out) as partial:
        write_detections(partial, records)
    stats = slam_run["stats"] if slam_run is not None else dataset.stats
    summary = {
        **run.summary(),
        "skipped": stats.backward_stamps,
        "duplicate_stamps": stats.duplicate_stamps,
    }
    if footprint is not None:
        summary["footprint_returns"] = stats.footprint_returns
    if args.poses_out is not None:
        from dynslam.slam_eval import write_poses

        with replacing(args.poses_out) as partial:
            write_poses(partial, np.array([t for t, _ in used]), np.array([p for _, p in used]).reshape(-1, 3))
    print(json.dumps(summary))
    return 0


def _read_limits(args: argparse.Namespace):
    """The ``--max-beams`` and ``--max-line-bytes`` bounds as :class:`ReadLimits`."""
    from dynslam.datasets import ReadLimits

    return ReadLimits(max_beams=args.max_beams, max_line_bytes=args.max_line_bytes)


def _no_scans(log: Path, stats) -> DynslamError:
    """The error for a log that gave no laser scan (empty, another format, binary garbage)."""
    detail = f" ({stats.skipped_lines} lines read, none a laser scan)" if stats.skipped_lines else ""
    return DynslamError(f"{log}: no scans{detail}")


def _footprint(args: argparse.Namespace):
    """The ``--footprint`` polygon, or None."""
    if getattr(args, "footprint", None) is None:
        return None
    from dynslam.datasets import Footprint

    return Footprint.parse(args.footprint)


def _slam_log(
    log: Path, *, use_poses: bool, quiet: bool, desc: str = "slam", footprint=None, limits=None,
    keep_scans: bool = True,
) -> dict:
    """Runs SLAM over every scan of ``log`` (the reader drops a scan stamped at or before the one
    before it, with a warning; any scan SLAM refuses is an error naming it). Returns the SLAM
    object, the read statistics and the kept scans' indices, stamps and optimised poses, with
    timing. ``keep_scans=False`` keeps no scan (``slam`` without ``--map``: memory stays that of
    SLAM alone)."""
    import time

    import numpy as np
    from tqdm import tqdm

    from dynslam.datasets import open_dataset
    from dynslam.slam import Slam

    dataset = open_dataset(log, use_poses=use_poses, footprint=footprint, limits=limits)
    slam = Slam(keep_scans=keep_scans)
    kept: list[int] = []
    first_stamp = last = None
    first_pose = None
    t0 = time.perf_counter()
    progress = tqdm(dataset, desc=f"{desc} {dataset.name}", unit="scan", disable=quiet or None)
    for scan in progress:
        try:
            slam.update(scan)
        except DynslamError as e:
            where = scan.origin or f"scan {scan.index}"
            message = str(e)
            raise DynslamError(message if message.startswith(where) else f"{where}: {message}") from e
        if first_stamp is None:
            first_stamp = scan.stamp
            first_pose = scan.pose
        last = scan.stamp
        kept.append(scan.index)
    if not kept or first_stamp is None or last is None:
        raise _no_scans(log, dataset.stats)
    slam.finish()
    seconds = time.perf_counter() - t0
    stamps, poses = slam.trajectory_arrays()
    # The first scan SLAM took carries the log's pose already unless the log's poses were ignored.
    anchor = first_pose if first_pose is not None else _first_log_pose(log, limits)
    if anchor is not None:
        # SLAM's frame starts at [0 0 0]; anchored at the log's first pose, detections, maps and
        # labels of one log share the log's frame.
        from dynslam.navigation import compose

        poses = np.array([compose(anchor, p) for p in poses]).reshape(-1, 3)
    return {
        "slam": slam,
        "stats": dataset.stats,
        "kept": kept,
        "stamps": stamps,
        "poses": poses,
        "seconds": seconds,
        "duration": float(last - first_stamp),
    }


def _first_log_pose(log: Path, limits=None) -> np.ndarray | None:
    """The laser pose of the log's first scan, or None when the log has none."""
    import numpy as np

    from dynslam.datasets import open_dataset

    for scan in open_dataset(log, limits=limits):
        return None if scan.pose is None else np.asarray(scan.pose, dtype=np.float64)
    return None


def _cmd_slam(args: argparse.Namespace) -> int:
    from dynslam.outputs import check_outputs, replacing
    from dynslam.slam_eval import write_poses

    inputs = [args.log, args.footprint and Path(args.footprint)]
    if args.max_map_cells < 1:
        raise DynslamError(f"--max-map-cells must be at least 1, got {args.max_map_cells}")
    check_outputs([args.out], inputs)
    if args.map is not None:
        from dynslam.maps import map_file_names

        # The map writer makes the prefix's folder; the poses file's folder must exist.
        check_outputs([args.out, *map_file_names(args.map)], inputs, make_folders=True)
    run = _slam_log(
        args.log,
        use_poses=not args.no_log_poses,
        quiet=args.quiet,
        footprint=_footprint(args),
        limits=_read_limits(args),
        keep_scans=args.map is not None,
    )
    slam = run["slam"]
    stats = run["stats"]
    if args.map is not None:
        from dynslam.mapping import check_map_size

        # Before any output and any allocation: a runaway trajectory gives an error, not an
        # out-of-memory kill while the map is written.
        check_map_size(slam.taken, list(run["poses"]), 0.05, args.max_map_cells)
    with replacing(args.out) as partial:
        write_poses(partial, run["stamps"], run["poses"])
    match_warnings = slam.warnings
    summary = {
        "scans": len(run["kept"]),
        "skipped": stats.backward_stamps,
        "duplicate_stamps": stats.duplicate_stamps,
        "keyframes": slam.keyframes,
        "loop_closures": slam.loop_closures,
        "match_warnings": match_warnings,
        "footprint_returns": stats.footprint_returns,
        "seconds": round(run["seconds"], 4),
        "realtime_factor": round(run["duration"] / run["seconds"], 3) if run["seconds"] > 0 else None,
    }
    if args.map is not None:
        from dynslam.mapping import build_map
        from dynslam.maps import write_map_files

        # The scans SLAM kept, at their optimised poses: no second read of the log.
        grid, map_stats = build_map(
            slam.taken, run["poses"], remove_dynamic=True, max_cells=args.max_map_cells
        )
        files = write_map_files(args.map, grid)
        summary["map"] = {
            "files": [str(f) for f in files],
            "excluded_beams": map_stats.excluded_beams,
            "shape": list(grid.shape),
        }
    _warn_matches(match_warnings, len(run["kept"]))
    print(json.dumps(summary))
    return 0


#: Share of scans with match warnings above which ``slam`` says so on stderr.
_WARN_SHARE = 0.01


def _warn_matches(counts: dict[str, int], scans: int) -> None:
    """One warning line when more than 1 % of the scans could not be matched reliably."""
    total = counts.get("total", 0)
    if scans and total > _WARN_SHARE * scans:
        warnings.warn(
            f"{total} of {scans} scans could not be matched reliably "
            f"({counts.get('under_constrained', 0)} under-constrained, {counts.get('jumps', 0)} "
            f"jumps past the speed limits, {counts.get('unmatched', 0)} unmatched): their poses "
            "follow the motion prior, so the path and map there are uncertain",
            RuntimeWarning,
            stacklevel=2,
        )


def _cmd_label(args: argparse.Namespace) -> int:
    from dynslam.background import write_labels
    from dynslam.datasets import log_name, open_dataset
    from dynslam.outputs import check_outputs

    # A folder gets NAME.truth.json, NAME being the truth's scenario: the log's name.
    target = args.out / f"{log_name(args.log)}.truth.json" if args.out.is_dir() else args.out
    check_outputs([target], [args.log])
    options = {"topic": args.topic} if args.topic else {}
    dataset = open_dataset(args.log, limits=_read_limits(args), **options)
    summary = write_labels(dataset, target, margin=args.margin, min_beams=args.min_beams)
    print(json.dumps(summary.to_dict()) if args.json else summary.format_table())
    return 0


def _cmd_eval_slam(args: argparse.Namespace) -> int:
    from dynslam.slam_eval import evaluate_files

    result = evaluate_files(args.poses, args.relations, offset=args.offset, tolerance=args.tolerance)
    print(json.dumps(result.to_dict(), allow_nan=False) if args.json else result.format_table())
    # Nothing matched almost always means a wrong --offset: say so through the exit status.
    return 1 if result.matched == 0 else 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from dynslam import evaluation

    truth = evaluation.load_truth(args.truth)
    detections = evaluation.load_detections(args.detections)
    _check_same_log(detections, truth, args.truth)
    poses = None
    if args.poses is not None:
        from dynslam.slam_eval import read_poses

        stamps, rows = read_poses(args.poses)
        if len(stamps) != len(truth.scans):
            raise DynslamError(f"{args.poses}: {len(stamps)} poses but {len(truth.scans)} scans in {args.truth}")
        for k, (stamp, ts) in enumerate(zip(stamps, truth.scans)):
            if abs(float(stamp) - ts.stamp) > 1e-3:
                raise DynslamError(f"{args.poses}: pose {k} has stamp {stamp}, scan {k} of {args.truth} {ts.stamp}")
        poses = rows.tolist()
    result = evaluation.score(detections, evaluation.in_frame_of(truth, poses), match_radius=args.radius)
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


def _closed_loop(args: argparse.Namespace, mode: str, goal: tuple[float, float] | None) -> int:
    """One closed-loop run with the rerun recording, the summary picture and the table."""
    import time

    from tqdm import tqdm

    from dynslam.closed_loop import ClosedLoopConfig, run
    from dynslam.summary import format_summary_table, write_summary_png
    from dynslam.viz import NullVisualizer, RerunVisualizer

    config = ClosedLoopConfig(
        scenario=args.scenario,
        seed=args.seed,
        mode=mode,  # type: ignore[arg-type]
        goal=goal,
        max_time=args.max_time,
        use_slam=not args.true_poses,
        people=args.people,
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    rrd = None if args.no_rerun else out / f"{args.name}.rrd"
    viz = NullVisualizer() if args.no_rerun and not args.spawn else RerunVisualizer(path=rrd, spawn=args.spawn)
    viz.begin(f"dynslam {args.name}: {args.scenario} seed {args.seed}", None)
    bar = tqdm(total=round(args.max_time), desc=f"{args.name} {args.scenario}", unit="sim s", disable=args.quiet or None)
    done = [0]

    def progress(stamp: float) -> None:
        if int(stamp) > done[0]:
            bar.update(int(stamp) - done[0])
            done[0] = int(stamp)

    t0 = time.perf_counter()
    try:
        result = run(config, on_cycle=viz.log_cycle, progress=progress)
        viz.finish(result.record)
    finally:
        bar.close()
        viz.close()
    wall = time.perf_counter() - t0
    png = write_summary_png(result.record, out / "summary.png")
    metrics = result.metrics.to_dict()
    metrics["wall_s"] = wall
    print(format_summary_table(metrics))
    if rrd is not None:
        print(f"recording: {rrd}")
    print(f"picture:   {png}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    args.name = "demo"
    return _closed_loop(args, "explore", None)


def _cmd_navigate(args: argparse.Namespace) -> int:
    args.name = "navigate"
    try:
        x, y = (float(v) for v in args.goal.split(","))
    except ValueError:
        raise DynslamError(f"--goal: expected X,Y in metres, got {args.goal!r}") from None
    return _closed_loop(args, "goal", (x, y))


def _closed_loop_arguments(p: argparse.ArgumentParser, max_time: float) -> None:
    p.add_argument("--scenario", default="demo-hall", help="built-in scenario or world file (default demo-hall)")
    p.add_argument("--seed", type=int, default=0, help="seed of the people's paths and the noise")
    p.add_argument("--out", type=Path, default=Path("."), help="folder for the .rrd and summary.png")
    p.add_argument("--max-time", type=float, default=max_time, help=f"simulated seconds at most (default {max_time:g})")
    p.add_argument("--spawn", action="store_true", help="open the rerun viewer as well")
    p.add_argument("--no-rerun", action="store_true", help="no .rrd recording")
    p.add_argument("--true-poses", action="store_true", help="the simulator's poses instead of SLAM")
    p.add_argument(
        "--people",
        choices=("yielding", "oblivious"),
        default="yielding",
        help="people and carts give way to the robot as in a working hall (default), or walk through it (worst case)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _read_limit_arguments(p: argparse.ArgumentParser) -> None:
    """``--max-beams`` and ``--max-line-bytes``: the bounds that keep a damaged log from taking
    all memory (:class:`dynslam.datasets.ReadLimits`)."""
    from dynslam.datasets import DEFAULT_MAX_BEAMS, DEFAULT_MAX_LINE_BYTES

    p.add_argument(
        "--max-beams", type=int, default=DEFAULT_MAX_BEAMS, metavar="N",
        help=f"refuse a scan of more than N beams (default {DEFAULT_MAX_BEAMS})",
    )
    p.add_argument(
        "--max-line-bytes", type=int, default=DEFAULT_MAX_LINE_BYTES, metavar="N",
        help=f"refuse a CARMEN log line longer than N bytes (default {DEFAULT_MAX_LINE_BYTES})",
    )


def _parser() -> argparse.ArgumentParser:
    from dynslam import __version__
    from dynslam.mapping import DEFAULT_MAX_MAP_CELLS
    from dynslam.sim import DEFAULT_MAX_SCANS, DEFAULT_SCENARIO

    parser = argparse.ArgumentParser(
        prog="dynslam",
        description="Mapping among moving people: 2D lidar SLAM, dynamic-object detection, planning.",
    )
    parser.add_argument("--version", action="version", version=f"dynslam {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("sim", help="simulate a scenario: a CARMEN log and its ground truth")
    p.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"built-in scenario name or a world file (.toml/.json); default {DEFAULT_SCENARIO}",
    )
    p.add_argument("--out", type=Path, default=Path("dynslam-out"), help="output folder")
    p.add_argument("--seed", type=int, default=0, help="random seed (runs are reproducible)")
    p.add_argument(
        "--noise",
        choices=("ideal", "realistic"),
        default=None,
        help="lidar noise model, overriding the world's [lidar] noise: 'ideal' (exact geometry and "
        "poses) or 'realistic' (range- and incidence-dependent noise, mixed pixels, jitter, "
        "reflectivity dropouts, log poses that drift like odometry)",
    )
    p.add_argument(
        "--max-scans",
        type=int,
        default=DEFAULT_MAX_SCANS,
        metavar="N",
        help=f"refuse a world of more than N scans (default {DEFAULT_MAX_SCANS}), which would fill the disk",
    )
    p.add_argument("--list", action="store_true", help="list the built-in scenarios")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sim)

    p = sub.add_parser("detect", help="detect and track dynamic objects in a log")
    p.add_argument("log", type=Path, help="CARMEN log, ROS bag or .npz recording")
    p.add_argument(
        "--poses",
        default="log",
        help="'log' (the log's laser poses), 'fixed' (a stationary sensor at [0 0 0]), 'slam' "
        "(run SLAM over the log first) or a file of 'stamp x y theta' lines",
    )
    p.add_argument(
        "--no-log-poses",
        action="store_true",
        help="with --poses slam: ignore the log's poses and odometry (corrected CARMEN logs)",
    )
    p.add_argument(
        "--footprint", metavar="POLYGON",
        help="the robot's own footprint in the laser frame, whose returns are dropped before "
        "anything else: --footprint='x,y;x,y;x,y...' (with '=' when it starts with '-') or a TOML file with polygon = [[x, y], ...]",
    )
    p.add_argument("--literal", action="store_true", help="the paper's method exactly")
    p.add_argument("--config", type=Path, help="detector parameters (TOML)")
    p.add_argument("--out", type=Path, required=True, help="detections, JSON Lines")
    p.add_argument(
        "--poses-out", type=Path, metavar="FILE",
        help="also write the laser pose each scan was detected at (stamp x y theta)",
    )
    _read_limit_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_detect)

    p = sub.add_parser("slam", help="2D SLAM over a log: poses, and optionally a map")
    p.add_argument("log", type=Path, help="CARMEN log, ROS bag or .npz recording")
    p.add_argument("--out", type=Path, required=True, help="poses, one line a scan: stamp x y theta")
    p.add_argument(
        "--map",
        type=Path,
        metavar="PREFIX",
        help="also build the map from the optimised poses, dynamic objects removed: "
        "PREFIX.pgm + PREFIX.yaml (ROS), PREFIX.xml (IEEE 1873), PREFIX.png",
    )
    p.add_argument(
        "--no-log-poses",
        action="store_true",
        help="ignore the log's poses and odometry (no motion prior; for corrected CARMEN logs)",
    )
    p.add_argument(
        "--max-map-cells", type=int, default=DEFAULT_MAX_MAP_CELLS, metavar="N",
        help="refuse a --map of more than N cells of 5 cm, checked before anything is written "
        f"(default {DEFAULT_MAX_MAP_CELLS:,}: a 316 m square)",
    )
    p.add_argument(
        "--footprint", metavar="POLYGON",
        help="the robot's own footprint in the laser frame, whose returns are dropped before SLAM "
        "and mapping: --footprint='x,y;x,y;x,y...' (with '=' when it starts with '-') or a TOML file with polygon = [[x, y], ...]",
    )
    _read_limit_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_slam)

    p = sub.add_parser(
        "label", help="ground truth for a stationary sensor's log from a per-beam background model"
    )
    p.add_argument("log", type=Path, help="log of a stationary sensor (CARMEN, bag, .npz)")
    p.add_argument("--out", type=Path, required=True, help="truth file, or a folder for NAME.truth.json")
    p.add_argument("--margin", type=float, default=0.2, help="foreground: shorter than background by (m)")
    p.add_argument("--min-beams", type=int, default=3, help="fewest beams of a labelled object")
    p.add_argument("--topic", help="LaserScan topic of a bag")
    _read_limit_arguments(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_cmd_label)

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

    p = sub.add_parser(
        "demo",
        help="explore a simulated hall while people walk through it: demo.rrd, summary.png, a table",
    )
    _closed_loop_arguments(p, 240.0)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("navigate", help="drive to a goal in a simulated scenario among walking people")
    p.add_argument("--goal", default="8,-6", help="goal X,Y in metres, world frame (default 8,-6)")
    _closed_loop_arguments(p, 150.0)
    p.set_defaults(func=_cmd_navigate)

    from dynslam import live, sim_robot
    from dynslam.lidar import emulator

    p = sub.add_parser("lidar-emulator", help="a SICK LD-OEM 1000 on TCP streaming a simulated scenario")
    emulator.add_arguments(p)
    p.set_defaults(func=emulator.run)

    p = sub.add_parser(
        "live",
        help="the robot loop: lidar over TCP -> SLAM -> detection -> navigation -> LoRa commands",
    )
    live.add_arguments(p)
    p.set_defaults(func=live.run)

    p = sub.add_parser("sim-robot", help="a simulated robot: lidar emulator and LoRa endpoint on one simulator")
    sim_robot.add_arguments(p)
    p.set_defaults(func=sim_robot.run)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (a log's stamps out of order, ...) as one ``dynslam: warning:`` line."""
    print(f"dynslam: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the command line; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        try:
            return int(args.func(args))
        except DynslamError as e:
            print(f"dynslam: error: {e}", file=sys.stderr)
            return 2
        except OSError as e:
            where = f"{e.filename}: " if e.filename else ""
            print(f"dynslam: error: {where}{e.strerror or e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("dynslam: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
