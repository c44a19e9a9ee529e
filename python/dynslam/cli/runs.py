"""The commands that run the autonomy in the simulator or over many inputs: ``batch``, ``tune``,
``demo`` and ``navigate``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Literal

from dynslam.cli.common import Commands, UsageError
from dynslam.errors import DynslamError

__all__ = ["add_commands"]


def add_commands(sub: Commands) -> None:
    """``batch``, ``tune``, ``demo`` and ``navigate``."""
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
    _closed_loop_arguments(p, None)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("navigate", help="drive to a goal in a simulated scenario among walking people")
    # The goal across demo-hall, the default scenario, and a shorter time cap than exploring's.
    p.add_argument("--goal", default="8,-6", help="goal X,Y in metres, world frame; exit status 1 if not reached")
    _closed_loop_arguments(p, 150.0)
    p.set_defaults(func=_cmd_navigate)


def _closed_loop(args: argparse.Namespace, mode: Literal["goal", "explore"], goal: tuple[float, float] | None) -> int:
    """One closed-loop run with the rerun recording, the summary picture, the config it ran with
    (``config.json``, which ``ClosedLoopConfig.read`` reads back), the table and the JSON summary
    line."""
    import math
    import time
    from dataclasses import replace

    from tqdm import tqdm

    from dynslam.sim.closed_loop import ClosedLoopConfig, run
    from dynslam.viz.rerun import NullVisualizer, RerunVisualizer
    from dynslam.viz.summary import format_summary_table, write_summary_png

    defaults = ClosedLoopConfig()
    config = replace(
        defaults,
        autonomy=replace(defaults.autonomy, mode=mode, goal=goal),
        scenario=args.scenario,
        seed=args.seed,
        max_time=args.max_time,
        use_slam=not args.true_poses,
        people=args.people,
    )
    config.validate()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    # Written before the run, so that a run that fails can be run again as it was.
    written = config.write(out / "config.json")
    rrd = None if args.no_rerun else out / f"{args.name}.rrd"
    viz: Any = NullVisualizer()
    if not args.no_rerun or args.spawn:
        try:
            viz = RerunVisualizer(path=rrd, spawn=args.spawn)
        except DynslamError as missing:
            # An on-robot install has no viz extra: the run, its table and JSON still come.
            print(f"dynslam: warning: {missing}", file=sys.stderr)
            rrd = None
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
        # The run ends when it is done (goal reached, explored), mostly before the time cap.
        bar.total = max(done[0], 1)
        bar.refresh()
    finally:
        bar.close()
        viz.close()
    wall = time.perf_counter() - t0
    png: Path | None = None
    try:
        png = write_summary_png(result.record, out / "summary.png")
    except DynslamError as missing:
        print(f"dynslam: warning: {missing}", file=sys.stderr)
    metrics = result.metrics.to_dict()
    metrics["wall_s"] = wall
    print(format_summary_table(metrics))
    if rrd is not None:
        print(f"recording: {rrd}")
    if png is not None:
        print(f"picture:   {png}")
    print(f"config:    {written}")
    # The last line, as every command's: one JSON object (NaN, which JSON has not, as null).
    def finite(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: finite(x) for k, x in v.items()}
        return None if isinstance(v, float) and not math.isfinite(v) else v

    line = {
        **finite(metrics),
        "recording": None if rrd is None else str(rrd),
        "picture": None if png is None else str(png),
        "config": str(written),
    }
    print(json.dumps(line, allow_nan=False))
    # navigate: a goal not reached is a result below its bar.
    return 1 if mode == "goal" and not result.metrics.goal_reached else 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from dynslam.cli.batch import load_spec, run_batch, write_table
    from dynslam.io.outputs import check_outputs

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

    from dynslam.cli.batch import write_table
    from dynslam.cli.tune import Trial, best_trial, load_tune_spec, run_tune, table_rows, write_detector_toml
    from dynslam.io.outputs import check_outputs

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

    def count(status: str) -> int:
        return sum(t.status == status for t in trials)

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


def _closed_loop_arguments(p: argparse.ArgumentParser, max_time: float | None) -> None:
    """The options of a closed-loop run; their defaults are
    :class:`~dynslam.sim.closed_loop.ClosedLoopConfig`'s (``max_time`` None: its too)."""
    from dynslam.sim.closed_loop import ClosedLoopConfig

    defaults = ClosedLoopConfig()
    p.add_argument("--scenario", default=defaults.scenario, help="built-in scenario or world file")
    p.add_argument("--seed", type=int, default=defaults.seed, help="seed of the people's paths and the noise")
    # As sim: a run's files in one ignored folder, not loose in the current one (a repository).
    p.add_argument("--out", type=Path, default=Path("dynslam-out"), help="folder for the .rrd, summary.png and config.json")
    p.add_argument("--max-time", type=float, default=defaults.max_time if max_time is None else max_time,
                   help="simulated seconds at most")
    p.add_argument("--spawn", action="store_true", help="open the rerun viewer as well")
    p.add_argument("--no-rerun", action="store_true", help="no .rrd recording")
    p.add_argument("--true-poses", action="store_true", help="the simulator's poses instead of SLAM")
    p.add_argument(
        "--people",
        choices=("yielding", "oblivious"),
        default=defaults.people,
        help="people and carts give way to the robot as in a working hall (yielding), or walk through it "
        "(oblivious: the worst case)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
