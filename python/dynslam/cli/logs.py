"""The commands over logs: ``sim`` (a simulated log and its truth), ``detect``, ``slam``,
``export`` (a log processed as ``detect`` does, as a ROS 2 bag) and ``label`` (ground truth from
a stationary sensor's log)."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any

from dynslam.cli.common import Commands, UsageError, log_progress
from dynslam.errors import DynslamError

__all__ = ["add_commands"]


def add_commands(sub: Commands) -> None:
    """``sim``, ``detect``, ``slam``, ``export`` and ``label``."""
    from dynslam.io.worlds import DEFAULT_SCENARIO
    from dynslam.perception.occupancy import DEFAULT_MAX_MAP_CELLS
    from dynslam.sim.world import DEFAULT_MAX_SCANS

    p = sub.add_parser("sim", help="simulate a scenario: a CARMEN log and its ground truth")
    p.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help="built-in scenario name or a world file (.toml/.json)",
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
        help="refuse a world of more than N scans, which would fill the disk",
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
    p.add_argument(
        "--out", type=Path, required=True,
        help="detections, JSON Lines; '-' writes them to standard output (and the summary to stderr)",
    )
    _topic_arguments(p)
    p.add_argument(
        "--poses-out", type=Path, metavar="FILE",
        help="also write the laser pose each scan was detected at (stamp x y theta)",
    )
    _read_limit_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_detect)

    p = sub.add_parser("slam", help="2D SLAM over a log: poses, and optionally a map")
    p.add_argument("log", type=Path, help="CARMEN log, ROS bag or .npz recording")
    p.add_argument(
        "--out", type=Path, required=True,
        help="the trajectory, one line a scan (see --format); '-' writes it to standard output "
        "(and the summary to stderr)",
    )
    p.add_argument(
        "--format", choices=("poses", "tum", "kitti"), default="poses",
        help="trajectory format: 'poses' (stamp x y theta), 'tum' (stamp x y z qx qy qz qw, as "
        "evo_traj tum reads) or 'kitti' (the 3x4 pose matrix row by row, no stamps, as evo_traj "
        "kitti reads)",
    )
    p.add_argument(
        "--frame", choices=("laser", "base"), default="laser",
        help="whose poses to write: the laser's, or the robot base's where the log gives the "
        "laser's offset from it (ROBOTLASER1 robot poses, a bag's odometry and tf)",
    )
    p.add_argument(
        "--laser-offset", type=_laser_offset_option, metavar="X,Y,YAW",
        help="with --frame base: the laser's pose on the base (m, m, degrees) instead of the log's",
    )
    p.add_argument(
        "--config", type=Path, metavar="FILE.toml",
        help="SLAM parameters (TOML, names as in dynslam.perception.slam.default_config())",
    )
    p.add_argument(
        "--map",
        type=Path,
        metavar="PREFIX",
        help="also build the map from the optimised poses, dynamic objects removed, cut to the "
        "known area plus 0.5 m; files per --map-formats",
    )
    p.add_argument(
        "--map-formats", type=_map_formats_option, default="ros,png", metavar="LIST",
        help="comma-separated: ros (PREFIX.pgm + PREFIX.yaml), png (PREFIX.png), ieee1873 "
        "(PREFIX.xml, one element a cell: large), ieee1873.gz (PREFIX.xml.gz)",
    )
    p.add_argument(
        "--resolution", type=_positive_option, default=0.05, metavar="M",
        help="map cell size in metres",
    )
    _topic_arguments(p)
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
        "export",
        help="a log processed as 'detect' does, as a ROS 2 bag for RViz 2 and Foxglove",
        description="""\
Read a log (or the one log of a folder 'dynslam sim' wrote), give every scan its laser pose
(--poses), detect and track the moving objects, build the map without them, and write it all as
a ROS 2 bag for RViz 2 (ros2 bag play) and Foxglove:
  /scan                 sensor_msgs/LaserScan, frame laser, one a scan
  /tf                   tf2_msgs/TFMessage: map -> laser, the scan's pose, one a scan
  /map                  nav_msgs/OccupancyGrid, once at the first scan, latched
  /dynslam/detections   visualization_msgs/MarkerArray, one a scan: boxes and track ids
  /dynslam/tracks       visualization_msgs/MarkerArray, one a scan: velocity arrows, paths, speeds
The last line printed is a JSON summary with the messages per topic.""",
    )
    p.add_argument(
        "log", type=Path, metavar="RUN_OR_LOG",
        help="CARMEN log, ROS bag, .npz recording, or a folder 'dynslam sim' wrote (its one NAME.clf)",
    )
    p.add_argument(
        "--out", type=Path, required=True,
        help="NAME.mcap: one MCAP file (Foxglove; ros2 bag play NAME.mcap -s mcap); NAME.db3: one sqlite3 "
        "file; NAME without a suffix: a new rosbag2 folder (metadata.yaml + NAME.db3)",
    )
    p.add_argument(
        "--poses",
        default="log",
        help="'log' (the log's laser poses), 'fixed' (a stationary sensor at [0 0 0]), 'slam' "
        "(run SLAM over the log first) or a file of 'stamp x y theta' lines (dynslam slam --out)",
    )
    p.add_argument(
        "--no-log-poses", action="store_true",
        help="with --poses slam: ignore the log's poses and odometry (corrected CARMEN logs)",
    )
    p.add_argument("--config", type=Path, help="detector parameters (TOML)")
    p.add_argument(
        "--footprint", metavar="POLYGON",
        help="the robot's own footprint in the laser frame, whose returns are dropped: "
        "--footprint='x,y;x,y;x,y...' or a TOML file with polygon = [[x, y], ...]",
    )
    p.add_argument("--no-map", action="store_true", help="no /map")
    p.add_argument(
        "--resolution", type=_positive_option, default=0.05, metavar="M", help="map cell size in metres",
    )
    p.add_argument(
        "--max-map-cells", type=int, default=DEFAULT_MAX_MAP_CELLS, metavar="N",
        help="refuse a map of more than N cells, checked before it is built",
    )
    _topic_arguments(p)
    _read_limit_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser(
        "label", help="ground truth for a stationary sensor's log from a per-beam background model"
    )
    p.add_argument("log", type=Path, help="log of a stationary sensor (CARMEN, bag, .npz)")
    p.add_argument("--out", type=Path, required=True, help="truth file, or a folder for NAME.truth.json")
    p.add_argument("--margin", type=float, default=0.2, help="foreground: shorter than background by (m)")
    p.add_argument("--min-beams", type=int, default=3, help="fewest beams of a labelled object")
    p.add_argument("--topic", help="the LaserScan topic of a bag with several")
    _read_limit_arguments(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_cmd_label)


def _is_stdout(path: object) -> bool:
    """``--out -``: standard output."""
    return path is not None and str(path) == "-"


def _file_outputs(*paths: object) -> list[Any]:
    """The outputs that are files (``-`` is standard output), for ``check_outputs``."""
    return [p for p in paths if not _is_stdout(p)]


def _log_options(args: argparse.Namespace) -> dict[str, Any]:
    """``--topic`` and ``--odom-topic`` as reader options; refused for a log that is not a bag."""
    options: dict[str, Any] = {}
    if getattr(args, "topic", None):
        options["topic"] = args.topic
    if getattr(args, "odom_topic", None):
        options["odom_topic"] = args.odom_topic
    log = Path(args.log)
    is_bag = log.is_dir() or log.suffix.lower() in (".bag", ".db3", ".mcap", ".zip")
    if options and log.exists() and not is_bag:
        given = " and ".join(f"--{k.replace('_', '-')}" for k in options)
        raise UsageError(f"{given}: only for ROS bags, and {args.log} is not one")
    return options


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

    from dynslam.eval.detections import write_detections
    from dynslam.io.datasets import open_dataset
    from dynslam.io.outputs import check_outputs, replacing
    from dynslam.perception.detection import DetectorConfig, detect_log

    poses_file = None if args.poses in ("log", "fixed", "slam") else Path(args.poses)
    check_outputs(
        _file_outputs(args.out, args.poses_out),
        [args.log, args.config, poses_file, args.footprint and Path(args.footprint)],
    )
    log_options = _log_options(args)
    config = (
        DetectorConfig.from_toml(args.config)
        if args.config
        else DetectorConfig()
    )
    if args.literal:
        config.mode = "literal"
    footprint = _footprint(args)
    limits = _read_limits(args)
    dataset = open_dataset(args.log, footprint=footprint, limits=limits, **log_options)
    table = None
    slam_run = None
    if args.poses == "slam":
        slam_run = _slam_log(
            args.log,
            use_poses=not args.no_log_poses,
            quiet=args.quiet,
            footprint=footprint,
            limits=limits,
            options=log_options,
        )
    elif poses_file is not None:
        from dynslam.eval.slam import read_poses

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

    progress = log_progress(scans(), dataset, f"detect {dataset.name}", args.quiet)
    run = detect_log(progress, config, on_objects=collect)
    if run.scans == 0:
        raise _no_scans(args.log, dataset.stats)
    if _is_stdout(args.out):
        import tempfile

        with tempfile.TemporaryDirectory() as folder:
            lines = Path(folder) / "detections.jsonl"
            write_detections(lines, records)
            sys.stdout.write(lines.read_text(encoding="utf-8"))
    else:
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
    if run.pose_breaks > _WARN_SHARE * run.scans:
        warnings.warn(
            f"{run.pose_breaks} of {run.scans} scans disagreed with the scan before them on the pose "
            "(much of the scan lies where the one before saw through): no objects there, and "
            "nothing compared across them; the poses are wrong there"
            + (" (see SLAM's match warnings)" if args.poses == "slam" else ""),
            RuntimeWarning,
            stacklevel=2,
        )
    if args.poses_out is not None:
        from dynslam.eval.slam import write_poses

        with replacing(args.poses_out) as partial:
            write_poses(partial, np.array([t for t, _ in used]), np.array([p for _, p in used]).reshape(-1, 3))
    # With --out -, standard output holds the detections: the summary goes to stderr.
    print(json.dumps(summary), file=sys.stderr if _is_stdout(args.out) else sys.stdout)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    """``dynslam export``: a log (or a ``sim`` run folder) processed as ``detect`` does, written as
    a ROS 2 bag (:mod:`dynslam.cli.export`)."""
    import time

    import numpy as np

    from dynslam.cli import export
    from dynslam.io.datasets import open_dataset
    from dynslam.perception.detection import DetectorConfig

    t0 = time.perf_counter()
    try:
        export.bag_storage(args.out)
    except DynslamError as error:
        raise UsageError(f"--out {error}") from None
    log = export.run_log(args.log)
    poses_file = None if args.poses in ("log", "fixed", "slam") else Path(args.poses)
    footprint_file = args.footprint and Path(args.footprint)
    if args.max_map_cells < 1:
        raise UsageError(f"--max-map-cells must be at least 1, got {args.max_map_cells}")
    export.check_bag_output(args.out, [log, args.config, poses_file, footprint_file])
    args.log = log  # a run folder's log: --topic is checked against it
    options = _log_options(args)
    config = DetectorConfig.from_toml(args.config) if args.config else DetectorConfig()
    footprint = _footprint(args)
    limits = _read_limits(args)
    if args.poses == "slam":
        run = _slam_log(
            log, use_poses=not args.no_log_poses, quiet=args.quiet, desc="export slam",
            footprint=footprint, limits=limits, options=options,
        )
        scans = list(run["slam"].taken)
        for scan, pose in zip(scans, run["poses"]):
            scan.pose = np.asarray(pose, dtype=np.float64)
        stats = run["stats"]
    else:
        dataset = open_dataset(log, footprint=footprint, limits=limits, **options)
        table = None
        if poses_file is not None:
            from dynslam.eval.slam import read_poses

            stamps, rows = read_poses(poses_file)
            table = {float(s): p for s, p in zip(stamps, rows)}
        mode = "table" if table is not None else args.poses
        progress = log_progress(dataset, dataset, f"export {dataset.name}", args.quiet)
        scans = list(export.posed_scans(progress, mode, table, str(poses_file)))
        stats = dataset.stats
        if not scans:
            raise _no_scans(log, stats)
    result = export.export_run(
        args.out, scans, detector_config=config, with_map=not args.no_map,
        resolution=args.resolution, max_map_cells=args.max_map_cells,
    )
    summary = {**result.summary(), "log": str(log), "skipped": stats.backward_stamps,
               "seconds": round(time.perf_counter() - t0, 3)}
    print(json.dumps(summary))
    return 0


def _read_limits(args: argparse.Namespace):
    """The ``--max-beams`` and ``--max-line-bytes`` bounds as :class:`ReadLimits`."""
    from dynslam.io.datasets import ReadLimits

    return ReadLimits(max_beams=args.max_beams, max_line_bytes=args.max_line_bytes)


def _no_scans(log: Path, stats) -> DynslamError:
    """The error for a log that gave no laser scan (empty, another format, binary garbage)."""
    detail = f" ({stats.skipped_lines} lines read, none a laser scan)" if stats.skipped_lines else ""
    return DynslamError(f"{log}: no scans{detail}")


def _footprint(args: argparse.Namespace):
    """The ``--footprint`` polygon, or None."""
    if getattr(args, "footprint", None) is None:
        return None
    from dynslam.io.datasets import Footprint

    return Footprint.parse(args.footprint)


def _slam_log(
    log: Path,
    *,
    use_poses: bool,
    quiet: bool,
    desc: str = "slam",
    footprint=None,
    limits=None,
    options: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
    keep_scans: bool = True,
) -> dict:
    """Runs SLAM over every scan of ``log`` (the reader drops a scan stamped at or before the one
    before it, with a warning; any scan SLAM refuses is an error naming it). Returns the SLAM
    object, the read statistics and the kept scans' indices, stamps and optimised poses, with
    timing. ``keep_scans=False`` keeps no scan (``slam`` without ``--map``: memory stays that of
    SLAM alone)."""
    import time

    import numpy as np

    from dynslam.io.datasets import open_dataset
    from dynslam.perception.slam import Slam

    options = options or {}
    dataset = open_dataset(log, use_poses=use_poses, footprint=footprint, limits=limits, **options)
    slam = Slam(config, keep_scans=keep_scans)
    kept: list[int] = []
    first_stamp = last = None
    first_pose = None
    t0 = time.perf_counter()
    progress = log_progress(dataset, dataset, f"{desc} {dataset.name}", quiet)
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
    anchor = first_pose if first_pose is not None else _first_log_pose(log, limits, options)
    if anchor is not None:
        # SLAM's frame starts at [0 0 0]; anchored at the log's first pose, detections, maps and
        # labels of one log share the log's frame.
        from dynslam.geometry import compose

        poses = compose(anchor, np.asarray(poses).reshape(-1, 3))
    return {
        "slam": slam,
        "stats": dataset.stats,
        "kept": kept,
        "stamps": stamps,
        "poses": poses,
        "seconds": seconds,
        "duration": float(last - first_stamp),
    }


def _first_log_pose(log: Path, limits=None, options: dict[str, Any] | None = None) -> Any:
    """The laser pose of the log's first scan, or None when the log has none."""
    import numpy as np

    from dynslam.io.datasets import open_dataset

    for scan in open_dataset(log, limits=limits, **(options or {})):
        return None if scan.pose is None else np.asarray(scan.pose, dtype=np.float64)
    return None


def _slam_config(path: Path | None) -> dict[str, Any] | None:
    """The ``--config`` TOML of SLAM parameters (:func:`dynslam.perception.slam.default_config`), checked
    by building a pipeline from it before any work; errors name the file."""
    if path is None:
        return None
    from dynslam.io.config import read_text, tomllib
    from dynslam.perception.slam import Slam

    try:
        data = tomllib.loads(read_text(path, "SLAM config"))
    except tomllib.TOMLDecodeError as error:
        raise DynslamError(f"{path}: SLAM config: {error}") from None
    try:
        Slam(data)
    except DynslamError as error:
        raise DynslamError(f"{path}: {error}") from None
    return data


def _laser_offset_option(text: str) -> list[float]:
    """``--laser-offset X,Y,YAW`` (metres, degrees)."""
    import math

    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,YAW (m, m, degrees), got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return [x, y, math.radians(yaw)]


def _map_formats_option(text: str) -> tuple[str, ...]:
    from dynslam.io.mapfiles import parse_map_formats

    try:
        return parse_map_formats(text)
    except DynslamError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _positive_option(text: str) -> float:
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _base_offset(args: argparse.Namespace, options: dict[str, Any], limits) -> Any:
    """For ``--frame base``: the laser's pose in the base's frame, from ``--laser-offset`` or
    the first scans of the log that give both (ROBOTLASER1, a bag's odometry and tf); raises
    before the work when the log gives none."""
    import itertools

    import numpy as np

    from dynslam.eval.trajectories import laser_offset
    from dynslam.io.datasets import open_dataset

    if args.laser_offset is not None:
        return np.asarray(args.laser_offset, dtype=np.float64)
    scans = (s for s in open_dataset(args.log, limits=limits, **options) if s.pose is not None and s.odometry is not None)
    try:
        return laser_offset(itertools.islice(scans, 200))
    except DynslamError as error:
        raise DynslamError(f"{args.log}: --frame base: {error}; or give --laser-offset X,Y,YAW") from None


def _cmd_slam(args: argparse.Namespace) -> int:
    import numpy as np

    from dynslam.eval.trajectories import base_poses, laser_offset, write_trajectory
    from dynslam.io.outputs import check_outputs, replacing

    inputs = [args.log, args.footprint and Path(args.footprint), args.config]
    to_stdout = _is_stdout(args.out)
    if args.max_map_cells < 1:
        raise UsageError(f"--max-map-cells must be at least 1, got {args.max_map_cells}")
    check_outputs(_file_outputs(args.out), inputs)
    if args.map is not None:
        from dynslam.io.mapfiles import map_file_names

        # The map writer makes the prefix's folder; the poses file's folder must exist.
        check_outputs(
            [*_file_outputs(args.out), *map_file_names(args.map, args.map_formats)], inputs, make_folders=True
        )
    if args.laser_offset is not None and args.frame != "base":
        raise UsageError("--laser-offset: only with --frame base")
    options = _log_options(args)
    limits = _read_limits(args)
    config = _slam_config(args.config)
    offset = _base_offset(args, options, limits) if args.frame == "base" else None
    run = _slam_log(
        args.log,
        use_poses=not args.no_log_poses,
        quiet=args.quiet,
        footprint=_footprint(args),
        limits=limits,
        options=options,
        config=config,
        keep_scans=args.map is not None,
    )
    slam = run["slam"]
    stats = run["stats"]
    if args.map is not None:
        from dynslam.perception.occupancy import check_map_size

        # Before any output and any allocation: a runaway trajectory gives an error, not an
        # out-of-memory kill while the map is written.
        check_map_size(slam.taken, list(run["poses"]), args.resolution, args.max_map_cells)
    poses = run["poses"]
    if offset is not None:
        if args.laser_offset is None and any(s.odometry is not None for s in slam.taken):
            # Every scan SLAM took checks that the offset stays the same.
            offset = laser_offset(slam.taken)
        poses = base_poses(poses, offset)
    if to_stdout:
        write_trajectory(sys.stdout, run["stamps"], poses, args.format)
    else:
        with replacing(args.out) as partial:
            write_trajectory(partial, run["stamps"], poses, args.format)
    match_warnings = slam.warnings
    summary: dict[str, Any] = {
        "scans": len(run["kept"]),
        "skipped": stats.backward_stamps,
        "duplicate_stamps": stats.duplicate_stamps,
        "keyframes": slam.keyframes,
        "loop_closures": slam.loop_closures,
        "match_warnings": match_warnings,
        "footprint_returns": stats.footprint_returns,
        "seconds": round(run["seconds"], 4),
        "realtime_factor": round(run["duration"] / run["seconds"], 3) if run["seconds"] > 0 else None,
        "format": args.format,
        "frame": args.frame,
    }
    if offset is not None:
        summary["laser_offset"] = [round(float(v), 6) for v in np.asarray(offset)]
    if args.map is not None:
        from dynslam.io.mapfiles import crop_map, write_map_files
        from dynslam.perception.occupancy import build_map

        # The scans SLAM kept, at their optimised laser poses: no second read of the log.
        grid, map_stats = build_map(
            slam.taken, run["poses"], resolution=args.resolution, remove_dynamic=True, max_cells=args.max_map_cells
        )
        files = write_map_files(args.map, grid, args.map_formats)
        written = crop_map(grid).classes
        summary["map"] = {
            "files": [str(f) for f in files],
            "excluded_beams": map_stats.excluded_beams,
            "resolution": args.resolution,
            # The files hold the known cells plus a margin (maps.crop_map), not the whole grid.
            "shape": list(written.shape),
            "unknown_share": round(float((written == -1).mean()), 4),
        }
    _warn_matches(match_warnings, len(run["kept"]))
    # With --out -, standard output holds the trajectory: the summary goes to stderr.
    print(json.dumps(summary), file=sys.stderr if to_stdout else sys.stdout)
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
    from dynslam.eval.labels import write_labels
    from dynslam.io.datasets import log_name, open_dataset
    from dynslam.io.outputs import check_outputs

    # A folder gets NAME.truth.json, NAME being the truth's scenario: the log's name.
    target = args.out / f"{log_name(args.log)}.truth.json" if args.out.is_dir() else args.out
    check_outputs([target], [args.log])
    options = {"topic": args.topic} if args.topic else {}
    dataset = open_dataset(args.log, limits=_read_limits(args), **options)
    # write_labels takes a dataset as label_stationary does (its annotation says a path).
    summary = write_labels(dataset, target, margin=args.margin, min_beams=args.min_beams)  # type: ignore[arg-type]
    print(json.dumps(summary.to_dict()) if args.json else summary.format_table())
    return 0


def _topic_arguments(p: argparse.ArgumentParser) -> None:
    """``--topic`` and ``--odom-topic``: which topics of a ROS bag to read."""
    p.add_argument("--topic", help="the LaserScan topic of a bag with several (default: the only one)")
    p.add_argument(
        "--odom-topic", metavar="TOPIC",
        help="the nav_msgs/Odometry topic of a bag (default: /odom)",
    )


def _read_limit_arguments(p: argparse.ArgumentParser) -> None:
    """``--max-beams`` and ``--max-line-bytes``: the bounds that keep a damaged log from taking
    all memory (:class:`dynslam.io.datasets.ReadLimits`)."""
    from dynslam.io.datasets import DEFAULT_MAX_BEAMS, DEFAULT_MAX_LINE_BYTES

    p.add_argument(
        "--max-beams", type=int, default=DEFAULT_MAX_BEAMS, metavar="N",
        help="refuse a scan of more than N beams",
    )
    p.add_argument(
        "--max-line-bytes", type=int, default=DEFAULT_MAX_LINE_BYTES, metavar="N",
        help="refuse a CARMEN log line longer than N bytes",
    )
