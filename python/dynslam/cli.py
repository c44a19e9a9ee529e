"""The ``dynslam`` command line."""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from dynslam.errors import DynslamError

__all__ = ["EXIT_STATUS", "UsageError", "main"]

#: The exit statuses of every command, as ``--help`` lists them.
EXIT_STATUS = """\
exit status:
  0    done
  1    done, but the result is below its own bar (eval-slam: no relation matched;
       navigate: the goal was not reached; batch: a task failed, its row says why;
       tune: no trial was feasible, no detector config written)
  2    usage error (a wrong option or value: "dynslam: usage error: ...") or data error
       (a file that cannot be read or written, a malformed log: "dynslam: error: ...")
  130  interrupted (Ctrl-C)
A closed standard output (dynslam ... | head) ends the command quietly with status 0."""


class UsageError(DynslamError):
    """A wrong option or option value (exit status 2, reported as a usage error)."""


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Help that shows every option's default (as ``ArgumentDefaultsHelpFormatter`` does), except
    where the help names it already, and not for flags and options without one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or "default" in text.lower()
            or default is None
            or default is False
            or default == argparse.SUPPRESS
            or not (action.option_strings or action.nargs in ("?", "*"))
        ):
            return text
        return text + " (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors say they are usage errors."""

    def error(self, message: str) -> Any:  # argparse declares NoReturn
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: usage error: {message}\n(see '{self.prog} --help')\n")


class _Stdout:
    """``sys.stdout`` as a command sees it: notes when the reader of a pipe went away, so that
    ``dynslam ... | head`` ends quietly while a broken socket stays an error."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self.broken = True
            raise

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self.broken = True
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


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
    from tqdm import tqdm

    from dynslam.datasets import open_dataset
    from dynslam.detection import DetectorConfig, detect_log
    from dynslam.evaluation import write_detections
    from dynslam.outputs import check_outputs, replacing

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
    if args.poses_out is not None:
        from dynslam.slam_eval import write_poses

        with replacing(args.poses_out) as partial:
            write_poses(partial, np.array([t for t, _ in used]), np.array([p for _, p in used]).reshape(-1, 3))
    # With --out -, standard output holds the detections: the summary goes to stderr.
    print(json.dumps(summary), file=sys.stderr if _is_stdout(args.out) else sys.stdout)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    """``dynslam export``: a log (or a ``sim`` run folder) processed as ``detect`` does, written as
    a ROS 2 bag (:mod:`dynslam.export`)."""
    import time

    import numpy as np
    from tqdm import tqdm

    from dynslam import export
    from dynslam.datasets import open_dataset
    from dynslam.detection import DetectorConfig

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
            from dynslam.slam_eval import read_poses

            stamps, rows = read_poses(poses_file)
            table = {float(s): p for s, p in zip(stamps, rows)}
        mode = "table" if table is not None else args.poses
        progress = tqdm(dataset, desc=f"export {dataset.name}", unit="scan", disable=args.quiet or None)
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
    from tqdm import tqdm

    from dynslam.datasets import open_dataset
    from dynslam.slam import Slam

    options = options or {}
    dataset = open_dataset(log, use_poses=use_poses, footprint=footprint, limits=limits, **options)
    slam = Slam(config, keep_scans=keep_scans)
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

    from dynslam.datasets import open_dataset

    for scan in open_dataset(log, limits=limits, **(options or {})):
        return None if scan.pose is None else np.asarray(scan.pose, dtype=np.float64)
    return None


def _slam_config(path: Path | None) -> dict[str, Any] | None:
    """The ``--config`` TOML of SLAM parameters (:func:`dynslam.slam.default_config`), checked
    by building a pipeline from it before any work; errors name the file."""
    if path is None:
        return None
    from dynslam.config_io import read_text, tomllib
    from dynslam.slam import Slam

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
    from dynslam.maps import parse_map_formats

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

    from dynslam.datasets import open_dataset
    from dynslam.trajectories import laser_offset

    if args.laser_offset is not None:
        return np.asarray(args.laser_offset, dtype=np.float64)
    scans = (s for s in open_dataset(args.log, limits=limits, **options) if s.pose is not None and s.odometry is not None)
    try:
        return laser_offset(itertools.islice(scans, 200))
    except DynslamError as error:
        raise DynslamError(f"{args.log}: --frame base: {error}; or give --laser-offset X,Y,YAW") from None


def _cmd_slam(args: argparse.Namespace) -> int:
    import numpy as np

    from dynslam.outputs import check_outputs, replacing
    from dynslam.trajectories import base_poses, laser_offset, write_trajectory

    inputs = [args.log, args.footprint and Path(args.footprint), args.config]
    to_stdout = _is_stdout(args.out)
    if args.max_map_cells < 1:
        raise UsageError(f"--max-map-cells must be at least 1, got {args.max_map_cells}")
    check_outputs(_file_outputs(args.out), inputs)
    if args.map is not None:
        from dynslam.maps import map_file_names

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
        from dynslam.mapping import check_map_size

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
        from dynslam.mapping import build_map
        from dynslam.maps import crop_map, write_map_files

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
    from dynslam.background import write_labels
    from dynslam.datasets import log_name, open_dataset
    from dynslam.outputs import check_outputs

    # A folder gets NAME.truth.json, NAME being the truth's scenario: the log's name.
    target = args.out / f"{log_name(args.log)}.truth.json" if args.out.is_dir() else args.out
    check_outputs([target], [args.log])
    options = {"topic": args.topic} if args.topic else {}
    dataset = open_dataset(args.log, limits=_read_limits(args), **options)
    # write_labels takes a dataset as label_stationary does (its annotation says a path).
    summary = write_labels(dataset, target, margin=args.margin, min_beams=args.min_beams)  # type: ignore[arg-type]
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
    """One closed-loop run with the rerun recording, the summary picture, the table and the
    JSON summary line."""
    import math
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
    # The last line, as every command's: one JSON object (NaN, which JSON has not, as null).
    def finite(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: finite(x) for k, x in v.items()}
        return None if isinstance(v, float) and not math.isfinite(v) else v

    line = {**finite(metrics), "recording": None if rrd is None else str(rrd), "picture": str(png)}
    print(json.dumps(line, allow_nan=False))
    # navigate: a goal not reached is a result below its bar.
    return 1 if mode == "goal" and not result.metrics.goal_reached else 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from dynslam.batch import load_spec, run_batch, write_table
    from dynslam.outputs import check_outputs

    tasks = load_spec(args.spec)
    base = args.out.with_suffix("") if args.out.suffix in (".csv", ".parquet") else args.out
    check_outputs([base.with_suffix(".csv"), base.with_suffix(".parquet")], [args.spec])
    bar = tqdm(total=len(tasks), desc=f"batch {args.spec.name}", unit="task", disable=args.quiet or None)

    def done(row: dict) -> None:
        bar.update(1)
        if row["error"] is not None:
            bar.write(f"dynslam: warning: {row['command']} {row['input']}: {row['error']}")

    try:
        rows = run_batch(tasks, serial=args.serial, address=args.address, num_cpus=args.num_cpus, on_row=done)
    finally:
        bar.close()
    files = write_table(rows, base)
    failed = sum(row["error"] is not None for row in rows)
    print(json.dumps({"tasks": len(rows), "failed": failed, "files": [str(f) for f in files]}))
    # Every row is in the table either way; a failed task is a result below the batch's bar.
    return 1 if failed else 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from dynslam.batch import write_table
    from dynslam.outputs import check_outputs
    from dynslam.tune import Trial, best_trial, load_tune_spec, run_tune, table_rows, write_detector_toml

    spec = load_tune_spec(args.spec)
    base = args.out.with_suffix("") if args.out.suffix in (".csv", ".parquet") else args.out
    best_path = args.best or base.with_name(base.name + ".detector.toml")
    check_outputs([base.with_suffix(".csv"), base.with_suffix(".parquet"), best_path], spec.inputs())
    bar = tqdm(total=spec.trials(), desc=f"tune {args.spec.name}", unit="trial", disable=args.quiet or None)
    seen: list[Trial] = []

    def done(trial: Trial) -> None:
        seen.append(trial)
        bar.update(1)
        if trial.status == "error":
            bar.write(f"dynslam: warning: trial {trial.params}: {trial.error}")
        leader = best_trial(seen)
        if leader is not None:
            bar.set_postfix_str(f"best feasible {spec.maximise} {leader.figures['score']:.4f}")

    try:
        trials = run_tune(spec, serial=args.serial, address=args.address, num_cpus=args.num_cpus, on_trial=done)
    finally:
        bar.close()
    files = write_table(table_rows(trials), base)
    best = best_trial(trials)
    if best is not None:
        figures = best.figures
        comment = (
            f"dynslam tune detector {args.spec}: trial {best.number} of {len(trials)}, the feasible one of\n"
            f"highest mean {spec.maximise} over the logs with truth: {figures['score']:.6g}"
            + (f" (at most {spec.max_objects_per_100_scans:g} objects per 100 scans on the people-free logs)"
               if spec.max_objects_per_100_scans is not None else "")
            + ".\nThe parameters not named here are at their defaults."
        )
        files.append(write_detector_toml(best_path, best.params, comment))
    else:
        print("dynslam: warning: no trial was feasible; no detector config written", file=sys.stderr)
    count = lambda status: sum(t.status == status for t in trials)  # noqa: E731
    print(json.dumps({
        "trials": len(trials), "complete": count("complete"), "stopped": count("stopped"), "failed": count("error"),
        "feasible": sum(bool(t.figures.get("feasible")) and t.status == "complete" for t in trials),
        "best": None if best is None else {
            "trial": best.number, "params": best.params,
            **{k: best.figures[k] for k in ("objective", "score", "excess")},
        },
        "files": [str(f) for f in files],
    }))
    return 0 if best is not None else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    args.name = "demo"
    return _closed_loop(args, "explore", None)


def _cmd_navigate(args: argparse.Namespace) -> int:
    args.name = "navigate"
    try:
        x, y = (float(v) for v in args.goal.split(","))
    except ValueError:
        raise UsageError(f"--goal: expected X,Y in metres, got {args.goal!r}") from None
    return _closed_loop(args, "goal", (x, y))


def _closed_loop_arguments(p: argparse.ArgumentParser, max_time: float) -> None:
    p.add_argument("--scenario", default="demo-hall", help="built-in scenario or world file")
    p.add_argument("--seed", type=int, default=0, help="seed of the people's paths and the noise")
    # As sim: a run's files in one ignored folder, not loose in the current one (a repository).
    p.add_argument("--out", type=Path, default=Path("dynslam-out"), help="folder for the .rrd and summary.png")
    p.add_argument("--max-time", type=float, default=max_time, help="simulated seconds at most")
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


def _topic_arguments(p: argparse.ArgumentParser) -> None:
    """``--topic`` and ``--odom-topic``: which topics of a ROS bag to read."""
    p.add_argument("--topic", help="the LaserScan topic of a bag with several (default: the only one)")
    p.add_argument(
        "--odom-topic", metavar="TOPIC",
        help="the nav_msgs/Odometry topic of a bag (default: /odom)",
    )


def _read_limit_arguments(p: argparse.ArgumentParser) -> None:
    """``--max-beams`` and ``--max-line-bytes``: the bounds that keep a damaged log from taking
    all memory (:class:`dynslam.datasets.ReadLimits`)."""
    from dynslam.datasets import DEFAULT_MAX_BEAMS, DEFAULT_MAX_LINE_BYTES

    p.add_argument(
        "--max-beams", type=int, default=DEFAULT_MAX_BEAMS, metavar="N",
        help="refuse a scan of more than N beams",
    )
    p.add_argument(
        "--max-line-bytes", type=int, default=DEFAULT_MAX_LINE_BYTES, metavar="N",
        help="refuse a CARMEN log line longer than N bytes",
    )


def _parser() -> argparse.ArgumentParser:
    from dynslam import __version__
    from dynslam.mapping import DEFAULT_MAX_MAP_CELLS
    from dynslam.sim import DEFAULT_MAX_SCANS, DEFAULT_SCENARIO

    parser = _Parser(
        prog="dynslam",
        description="Mapping among moving people: 2D lidar SLAM, dynamic-object detection, planning.",
        epilog=EXIT_STATUS,
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"dynslam {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    class _Commands:
        """``add_parser`` with the help formatter and the exit statuses on every command."""

        @staticmethod
        def add_parser(name: str, **kwargs: Any) -> argparse.ArgumentParser:
            kwargs.setdefault("description", kwargs.get("help"))
            return commands.add_parser(name, epilog=EXIT_STATUS, formatter_class=_Formatter, **kwargs)

    sub = _Commands()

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
        help="SLAM parameters (TOML, names as in dynslam.slam.default_config())",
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

    p = sub.add_parser("batch", help="run many logs, scenarios and parameter settings as Ray tasks, into one table")
    p.add_argument("spec", type=Path, help="batch spec (TOML): [[logs]], [[scenarios]], [grid]; see examples/batch.toml")
    p.add_argument("--out", type=Path, default=Path("batch"), help="table path; .csv and .parquet are written")
    p.add_argument("--serial", action="store_true", help="run the tasks one by one in this process (no Ray)")
    p.add_argument("--address", default=None, help="a Ray cluster's address (default: $RAY_ADDRESS, else a local Ray)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_batch)

    p = sub.add_parser("tune", help="search the detector's parameters over many logs with Ray Tune; the best detector.toml and a trials table")
    p.add_argument("target", choices=("detector",), help="what to tune")
    p.add_argument("spec", type=Path, help="tune spec (TOML): [[logs]], [objective], [search], [space]; see examples/tune.toml")
    p.add_argument("--out", type=Path, default=Path("tune"), help="trials table path; .csv and .parquet are written")
    p.add_argument("--best", type=Path, default=None, help="the best trial's detector config (default: OUT.detector.toml)")
    p.add_argument("--serial", action="store_true", help="run the trials one by one in this process (no Ray, no early stopping)")
    p.add_argument("--address", default=None, help="a Ray cluster's address (default: $RAY_ADDRESS, else a local Ray)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser(
        "demo",
        help="explore a simulated hall while people walk through it: demo.rrd, summary.png, a table "
        "and a JSON line",
    )
    _closed_loop_arguments(p, 240.0)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("navigate", help="drive to a goal in a simulated scenario among walking people")
    p.add_argument("--goal", default="8,-6", help="goal X,Y in metres, world frame; exit status 1 if not reached")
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


def _report(kind: str, message: str) -> None:
    # The bag reader names its Python argument; on the command line it is --topic.
    message = message.replace("choose one with topic=", "choose one with --topic")
    print(f"dynslam: {kind}: {message}", file=sys.stderr)


def _quiet_stdout() -> None:
    """After the reader of standard output went away: send what is still buffered to
    /dev/null, so that the interpreter's last flush does not report the broken pipe."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass  # not a real file (a test's capture): nothing is flushed at exit


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the command line; returns the exit status (:data:`EXIT_STATUS`)."""
    parser = _parser()
    stdout = _Stdout(sys.stdout)
    saved = sys.stdout
    sys.stdout = stdout  # type: ignore[assignment]
    command = "COMMAND"
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        try:
            args = parser.parse_args(argv)  # --help and --version write to stdout too
            command = args.command
            status = int(args.func(args))
            stdout.flush()
            return status
        except BrokenPipeError as e:
            if stdout.broken:
                sys.stdout = saved
                _quiet_stdout()
                return 0
            _report("error", f"{e.filename + ': ' if e.filename else ''}{e.strerror or e}")
            return 2
        except UsageError as e:
            _report("usage error", f"{e} (see 'dynslam {command} --help')")
            return 2
        except DynslamError as e:
            _report("error", str(e))
            return 2
        except OSError as e:
            where = f"{e.filename}: " if e.filename else ""
            _report("error", f"{where}{e.strerror or e}")
            return 2
        except KeyboardInterrupt:
            print("dynslam: interrupted", file=sys.stderr)
            return 130
        finally:
            if sys.stdout is stdout:
                sys.stdout = saved


if __name__ == "__main__":
    sys.exit(main())
