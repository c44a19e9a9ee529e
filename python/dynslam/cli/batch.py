"""Batch runs: many logs, scenarios and parameter settings, one table, on Ray.

A spec (TOML) names what to run::

    [[logs]]                                  # recorded logs: detect and slam
    glob = "../shared/data/*.log.gz"          # relative to the spec's folder
    commands = ["detect", "slam"]
    poses = "log"                             # detect: the log's poses, or "fixed"
    truth = "{dir}/{stem}.truth.json"         # optional: detections scored (F1); {dir} is the
    relations = "{dir}/{stem}.relations"      # log's folder. Optional: slam scored (relations)

    [[scenarios]]                             # closed-loop runs in the simulator
    name = "demo-hall"
    commands = ["navigate", "explore"]
    seeds = [0, 1, 2]                         # or {first = 0, count = 100}
    goal = [8.0, -6.0]                        # navigate only
    max_time = 240.0

    [grid]                                    # every combination is run with every input
    "detector.lag" = [0.0, 3.0]
    "run.autonomy.navigation.max_speed" = [0.6, 0.8]  # run.*: ClosedLoopConfig's, dotted into its tables

Each (input, command, setting) is one task. Tasks run on Ray (the ``dynslam[scale]`` extra): on
all local cores by default, on a cluster with ``address`` (``RAY_ADDRESS``); ``serial=True``
runs them in this process and gives the same rows. A task that raises or whose worker dies is
tried once more, then reported as a row with its ``error``; the other rows are unaffected.
Rows hold the parameters, the input, the figures the single command prints, and ``wall_s``.
"""

from __future__ import annotations

import glob as globbing
import itertools
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dynslam.errors import DynslamError
from dynslam.io.config import read_text
from dynslam.io.datasets import log_name

__all__ = ["COMMANDS", "Task", "detector_config", "load_spec", "log_tasks", "run_task", "run_batch", "write_table"]

#: What a task can run: the single commands whose figures the rows hold.
COMMANDS = ("detect", "slam", "navigate", "explore")
_LOG_COMMANDS = {"detect", "slam"}
_SCENARIO_COMMANDS = {"navigate", "explore"}
#: Grid prefixes: the part of the system each parameter sets.
_PREFIXES = ("detector.", "slam.", "run.")


@dataclass(frozen=True)
class Task:
    """One run: a command on an input with one setting of the grid."""

    command: str
    #: Log path or scenario name.
    input: str
    #: Grid parameters ("detector.lag" ...), plus the input's own settings (poses, seed ...).
    params: dict[str, Any] = field(default_factory=dict)
    #: Truth file (detect) or relations file (slam), if any.
    reference: str | None = None

    def key(self) -> str:
        """A label for progress and errors."""
        settings = ", ".join(f"{k}={v}" for k, v in sorted(self.params.items()))
        return f"{self.command} {self.input}" + (f" ({settings})" if settings else "")


def load_spec(path: str | Path) -> list[Task]:
    """The tasks of the spec at ``path``; an error names the file and the key at fault."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib

    path = Path(path)
    try:
        spec = tomllib.loads(read_text(path, "batch spec"))
    except tomllib.TOMLDecodeError as error:
        raise DynslamError(f"{path}: batch spec: {error}") from None
    unknown = sorted(set(spec) - {"logs", "scenarios", "grid"})
    if unknown:
        raise DynslamError(f"{path}: unknown key(s) {', '.join(unknown)} (logs, scenarios, grid)")
    grid = _grid(spec.get("grid", {}), path)
    inputs = [*_log_inputs(spec.get("logs", []), path), *_scenario_inputs(spec.get("scenarios", []), path)]
    if not inputs:
        raise DynslamError(f"{path}: no logs matched and no scenarios given")
    tasks = []
    for command, name, own, reference in inputs:
        for setting in grid:
            tasks.append(Task(command, name, {**own, **_applicable(command, setting)}, reference))
    # A parameter that a command ignores would repeat its run once per value.
    unique = list(dict.fromkeys((t.command, t.input, json.dumps(t.params, sort_keys=True), t.reference) for t in tasks))
    return [Task(c, i, json.loads(p), r) for c, i, p, r in unique]


def _grid(table: dict[str, Any], path: Path) -> list[dict[str, Any]]:
    keys = sorted(table)
    for key in keys:
        if not key.startswith(_PREFIXES):
            raise DynslamError(f"{path}: grid key {key!r}: expected detector.*, slam.* or run.*")
        if not isinstance(table[key], list) or not table[key]:
            raise DynslamError(f"{path}: grid key {key!r}: expected a non-empty list of values")
    return [dict(zip(keys, values)) for values in itertools.product(*(table[k] for k in keys))]


def _applicable(command: str, setting: dict[str, Any]) -> dict[str, Any]:
    """The grid parameters ``command`` uses: the detector's for detection and the closed loop,
    SLAM's for slam, run.* (closed-loop settings) for the closed loop."""
    wanted = {"detect": ("detector.",), "slam": ("slam.",), "navigate": ("detector.", "run."), "explore": ("detector.", "run.")}
    return {k: v for k, v in setting.items() if k.startswith(wanted[command])}


def _log_inputs(entries: list[dict[str, Any]], path: Path) -> Iterator[tuple[str, str, dict[str, Any], str | None]]:
    for n, entry in enumerate(entries):
        where = f"{path}: logs[{n}]"
        _only(entry, {"glob", "path", "commands", "poses", "truth", "relations"}, where)
        commands = _commands(entry, _LOG_COMMANDS, where)
        pattern = entry.get("glob") or entry.get("path")
        if not isinstance(pattern, str):
            raise DynslamError(f"{where}: give glob or path")
        matched = sorted(str(Path(m).resolve()) for m in globbing.glob(str(path.parent / pattern)))
        if not matched:
            raise DynslamError(f"{where}: {pattern!r} matches no file")
        poses = entry.get("poses", "log")
        if poses not in ("log", "fixed"):
            raise DynslamError(f"{where}: poses = {poses!r}: expected 'log' or 'fixed'")
        for log in matched:
            stem, folder = log_name(log), str(Path(log).parent)
            for command in commands:
                template = entry.get("truth") if command == "detect" else entry.get("relations")
                reference = str((path.parent / template.format(stem=stem, dir=folder)).resolve()) if template else None
                own = {"poses": poses} if command == "detect" else {}
                yield command, log, own, reference


def log_tasks(entries: list[dict[str, Any]], path: Path) -> list[Task]:
    """The tasks of ``[[logs]]`` entries of the spec at ``path``, without a grid (dynslam tune
    reads its logs so); errors name the file and the entry."""
    return [Task(c, name, own, ref) for c, name, own, ref in _log_inputs(entries, path)]


def _scenario_inputs(entries: list[dict[str, Any]], path: Path) -> Iterator[tuple[str, str, dict[str, Any], None]]:
    for n, entry in enumerate(entries):
        where = f"{path}: scenarios[{n}]"
        _only(entry, {"name", "commands", "seeds", "goal", "max_time", "people"}, where)
        commands = _commands(entry, _SCENARIO_COMMANDS, where)
        name = entry.get("name")
        if not isinstance(name, str):
            raise DynslamError(f"{where}: name: expected a scenario name or world file")
        seeds = entry.get("seeds", [0])
        if isinstance(seeds, dict):
            seeds = list(range(int(seeds.get("first", 0)), int(seeds.get("first", 0)) + int(seeds.get("count", 1))))
        if not isinstance(seeds, list) or not all(isinstance(s, int) for s in seeds):
            raise DynslamError(f"{where}: seeds: expected a list of integers or {{first, count}}")
        for command in commands:
            if command == "navigate" and "goal" not in entry:
                raise DynslamError(f"{where}: navigate needs goal = [x, y]")
            for seed in seeds:
                own: dict[str, Any] = {"seed": seed}
                for key in ("max_time", "people"):
                    if key in entry:
                        own[key] = entry[key]
                if command == "navigate":
                    own["goal"] = [float(v) for v in entry["goal"]]
                yield command, name, own, None


def _only(entry: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise DynslamError(f"{where}: unknown key(s) {', '.join(unknown)}")


def _commands(entry: dict[str, Any], allowed: set[str], where: str) -> list[str]:
    commands = entry.get("commands", sorted(allowed))
    bad = [c for c in commands if c not in allowed]
    if bad:
        raise DynslamError(f"{where}: commands {bad}: expected some of {sorted(allowed)}")
    return list(commands)



# --------------------------------------------------------------------------------------------
# One task


def run_task(task: Task) -> dict[str, Any]:
    """The row of ``task``: its parameters, input, figures and wall time (raises on failure)."""
    t0 = time.perf_counter()
    runners: dict[str, Callable[[Task], dict[str, Any]]] = {
        "detect": _detect, "slam": _slam, "navigate": _closed_loop, "explore": _closed_loop,
    }
    figures = runners[task.command](task)
    return {**_row_head(task), **figures, "wall_s": round(time.perf_counter() - t0, 3), "error": None}


def _row_head(task: Task) -> dict[str, Any]:
    return {"command": task.command, "input": task.input, **{k: _cell(v) for k, v in task.params.items()}}


def _cell(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, list | dict) else value


def detector_config(params: dict[str, Any], source: str) -> Any:
    """The :class:`~dynslam.perception.detection.DetectorConfig` of the ``detector.*`` keys of ``params``
    (``detector.tracking.gate`` sets ``[tracking] gate``); errors name ``source``."""
    return _detector_config(params, source)


def _detector_config(params: dict[str, Any], source: str) -> Any:
    from dynslam.perception.detection import DetectorConfig

    data: dict[str, Any] = {}
    for key, value in params.items():
        if key.startswith("detector."):
            _set_dotted(data, key.removeprefix("detector."), value)
    return DetectorConfig.from_dict(data, source)


def _detect(task: Task) -> dict[str, Any]:
    import numpy as np

    from dynslam.eval.detections import evaluate, write_detections
    from dynslam.io.datasets import open_dataset
    from dynslam.perception.detection import detect_log

    config = _detector_config(task.params, task.key())
    fixed = task.params.get("poses") == "fixed"
    records: list[dict[str, Any]] = []
    run = detect_log(
        open_dataset(task.input),
        config,
        on_objects=lambda _scan, objects: records.extend(o.to_record() for o in objects),
        fixed_pose=np.zeros(3) if fixed else None,
    )
    if run.scans == 0:
        raise DynslamError(f"{task.input}: no scans")
    figures: dict[str, Any] = {
        **run.summary(),
        "objects_per_100_scans": round(100.0 * run.objects / run.scans, 3),
    }
    if task.reference is not None:
        with tempfile.TemporaryDirectory() as folder:
            detections = Path(folder) / "detections.jsonl"
            write_detections(detections, records)
            result = evaluate(detections, task.reference)
        figures.update(precision=result.precision, recall=result.recall, f1=result.f1)
    return figures


def _slam(task: Task) -> dict[str, Any]:
    from dynslam.eval.slam import evaluate_files, write_poses
    from dynslam.io.datasets import open_dataset
    from dynslam.perception.slam import Slam

    settings = {k.removeprefix("slam."): v for k, v in task.params.items() if k.startswith("slam.")}
    slam = Slam(settings, keep_scans=False)
    t0 = time.perf_counter()
    scans = 0
    for scan in open_dataset(task.input):
        slam.update(scan)
        scans += 1
    if scans == 0:
        raise DynslamError(f"{task.input}: no scans")
    slam.finish()
    seconds = time.perf_counter() - t0
    figures: dict[str, Any] = {
        "scans": scans, "keyframes": slam.keyframes, "loop_closures": slam.loop_closures,
        "ms_per_scan": round(1000.0 * seconds / scans, 4),
    }
    if task.reference is not None:
        stamps, poses = slam.trajectory_arrays()
        with tempfile.TemporaryDirectory() as folder:
            written = Path(folder) / "poses.txt"
            write_poses(written, stamps, poses)
            errors = evaluate_files(written, task.reference).to_dict()
        figures.update({f"relations_{k}": v for k, v in errors.items() if isinstance(v, int | float)})
    return figures


def _closed_loop(task: Task) -> dict[str, Any]:
    from dynslam.sim.closed_loop import ClosedLoopConfig, run

    # run.* keys are the ClosedLoopConfig's, dotted into its tables ("run.autonomy.resolution",
    # "run.autonomy.navigation.max_speed"); the detector's come from detector.*.
    data: dict[str, Any] = {}
    for key, value in task.params.items():
        if key.startswith("run."):
            _set_dotted(data, key.removeprefix("run."), value)
    goal = task.params.get("goal")
    autonomy = data.setdefault("autonomy", {})
    autonomy["mode"] = "goal" if task.command == "navigate" else "explore"
    autonomy["goal"] = None if goal is None else [float(goal[0]), float(goal[1])]
    autonomy["detector"] = _detector_config(task.params, task.key()).to_dict()
    data.update(
        scenario=task.input,
        seed=int(task.params["seed"]),
        **{k: task.params[k] for k in ("max_time", "people") if k in task.params},
    )
    metrics = run(ClosedLoopConfig.from_dict(data, task.key())).metrics.to_dict()
    return {k: v for k, v in metrics.items() if k not in ("scenario", "seed", "mode")}


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """``data[a][b] = value`` for ``key`` "a.b"."""
    *tables, name = key.split(".")
    for table in tables:
        data = data.setdefault(table, {})
    data[name] = value


# --------------------------------------------------------------------------------------------
# Many tasks


def run_batch(
    tasks: Iterable[Task],
    *,
    serial: bool = False,
    address: str | None = None,
    num_cpus: int | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Runs ``tasks`` and returns their rows in task order (``on_row`` sees each as it ends).

    Without ``serial`` the tasks are Ray tasks (``address``: a cluster's, else a local Ray on
    ``num_cpus`` cores). A task that raises or loses its worker is tried once more; then its row
    has the ``error`` and no figures.
    """
    tasks = list(tasks)
    if serial:
        done_rows = []
        for task in tasks:
            row = _attempt(task, tries=2)
            done_rows.append(row)
            if on_row is not None:
                on_row(row)
        return done_rows
    ray = _ray()
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(max_retries=1, retry_exceptions=True)(run_task)
        pending = {remote.remote(task): k for k, task in enumerate(tasks)}
        rows: list[dict[str, Any] | None] = [None] * len(tasks)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(done[0])
            try:
                row = ray.get(done[0])
            except Exception as error:  # the task's own error, or its worker's death, after the retry
                row = _failed(tasks[k], _reason(error))
            rows[k] = row
            if on_row is not None:
                on_row(row)
        return [row for row in rows if row is not None]
    finally:
        if started_here:
            ray.shutdown()


def _attempt(task: Task, tries: int) -> dict[str, Any]:
    for attempt in range(tries):
        try:
            return run_task(task)
        except Exception as error:
            if attempt + 1 == tries:
                return _failed(task, _reason(error))
    raise AssertionError("unreachable")  # pragma: no cover


def _failed(task: Task, reason: str) -> dict[str, Any]:
    return {**_row_head(task), "wall_s": None, "error": reason}


def _reason(error: BaseException) -> str:
    """The one line a table cell can hold: Ray wraps a task's exception in its own."""
    cause = getattr(error, "cause", None)
    if isinstance(cause, BaseException):
        error = cause
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[-1] if text else ''}"


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise DynslamError(
            "dynslam batch needs Ray: pip install 'dynslam[scale]' (or run with --serial)"
        ) from None
    return ray


def write_table(rows: list[dict[str, Any]], out: str | Path) -> list[Path]:
    """Writes ``rows`` as ``out`` with .csv and .parquet suffixes (one column per key seen, in
    order of first appearance; empty where a row lacks it); returns the files written."""
    import csv
    import io

    from dynslam.io.outputs import write_bytes, write_text

    columns = list(dict.fromkeys(k for row in rows for k in row))
    base = Path(out)
    base = base.with_suffix("") if base.suffix in (".csv", ".parquet") else base
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv(row.get(k)) for k in columns})
    written = [write_text(base.with_suffix(".csv"), text.getvalue())]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table = pa.table({k: [row.get(k) for row in rows] for k in columns})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    written.append(write_bytes(base.with_suffix(".parquet"), sink.getvalue().to_pybytes()))
    return written


def _csv(value: Any) -> Any:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return value

