"""Detector tuning: a search over the detector's parameters against an objective over many logs,
on Ray Tune.

A spec (TOML) names the logs, the objective, the search and its space::

    [[logs]]                                  # as in dynslam batch: glob or path, poses, truth
    path = "../shared/data/csail-robotlaser1.log"
    people_free = true                        # counts against the objective's constraint

    [[logs]]
    path = "../shared/data/people-stationary-robot.bag"
    poses = "fixed"
    truth = "runs/people-stationary-robot.truth.json"

    [objective]
    maximise = "f1"                           # f1, recall or precision: the mean over the logs
    max_objects_per_100_scans = 2.0           # with truth, subject to at most this many objects
    penalty = 1.0                             # per 100 scans on each people_free log

    [search]
    method = "grid"                           # grid, random, or optuna (where installed)
    samples = 1                               # random/optuna: trials; grid: repeats of the grid
    seed = 0
    early_stopping = true                     # ASHA over the logs, in spec order
    grace = 1                                 # logs a trial runs before it can be cut
    reduction_factor = 2                      # ASHA keeps the best 1/reduction_factor per rung
    max_concurrent = 4                        # trials at once (default: as many as CPUs)

    [space]                                   # detector.* keys, as in dynslam batch's grid
    "detector.min_travel" = [0.0, 0.2, 0.5]   # a list: grid values (random/optuna: a choice)
    "detector.noise_sigmas" = {uniform = [2.5, 4.5]}  # random/optuna: uniform, loguniform,
                                              # randint = [low, high) or choice = [...]

**The objective.** Ray Tune has no constraints, so the constraint is a penalty: a trial's
``objective`` is its ``score`` (the mean of ``maximise`` over the logs with truth; 0 when none
has been run yet) minus ``penalty`` times its ``excess``, the sum over the people_free logs of
the objects per 100 scans above ``max_objects_per_100_scans``. A trial is ``feasible`` when it
ran every log and its excess is 0; the best trial is the feasible one with the highest score
(the first of equals), never an infeasible one, whatever its objective.

**Early stopping.** Each trial runs the logs one at a time, in spec order, and reports its running
objective after each (``logs_done``); with ``early_stopping`` an ASHA scheduler cuts a trial whose
running objective is already below the best share of the trials at the same number of logs. Put
the cheap people_free logs first: a trial that breaks the constraint there is cut before it runs
the long logs. A cut trial is ``stopped`` in the table, never the best.

Each log of a trial is one :func:`dynslam.cli.batch.run_task`: its figures are those of ``dynslam
detect`` (and ``dynslam eval``) with the same parameters. ``serial=True`` runs a grid or random
search in this process without Ray and without early stopping (a grid gives Ray's trials; a
random search draws its own samples from the same seed, not Tune's).
"""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import json
import logging
import math
import os
import random
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dynslam.cli.batch import Task, detector_config, log_tasks, run_task
from dynslam.io.config import read_text
from dynslam.errors import DynslamError

__all__ = ["METRICS", "METHODS", "TuneSpec", "Trial", "load_tune_spec", "score", "run_tune", "best_trial",
           "table_rows", "write_detector_toml"]

#: What the objective can maximise: a figure of a detect task with truth.
METRICS = ("f1", "recall", "precision")
#: Search methods.
METHODS = ("grid", "random", "optuna")
_DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")


@dataclass(frozen=True)
class TuneSpec:
    """A loaded tuning spec."""

    path: Path
    #: One detect task per log, in spec order, without the searched parameters.
    tasks: list[Task]
    #: Per task: whether the log counts against the constraint.
    people_free: list[bool]
    #: Searched parameter -> ("grid", values) or (distribution, arguments).
    space: dict[str, tuple[str, list[Any]]]
    maximise: str = "f1"
    max_objects_per_100_scans: float | None = None
    penalty: float = 1.0
    method: str = "grid"
    samples: int = 1
    seed: int | None = 0
    early_stopping: bool = True
    grace: int = 1
    reduction_factor: float = 2.0
    max_concurrent: int | None = None

    def trials(self) -> int:
        """How many trials the search runs."""
        if self.method == "grid":
            return self.samples * math.prod(len(args) for _, args in self.space.values())
        return self.samples

    def inputs(self) -> list[str]:
        """The files the search reads: the spec, logs and truths (outputs must not be one)."""
        return [str(self.path), *(t.input for t in self.tasks), *(t.reference for t in self.tasks if t.reference)]


@dataclass
class Trial:
    """One setting of the searched parameters and what its logs gave."""

    number: int
    params: dict[str, Any]
    #: The rows of the logs run (batch rows: parameters, input, figures, wall_s, error).
    rows: list[dict[str, Any]] = field(default_factory=list)
    #: "complete" (every log), "stopped" (cut early) or "error".
    status: str = "complete"
    error: str | None = None
    figures: dict[str, Any] = field(default_factory=dict)


def _toml(path: Path) -> dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        return tomllib.loads(read_text(path, "tune spec"))
    except tomllib.TOMLDecodeError as error:
        raise DynslamError(f"{path}: tune spec: {error}") from None


def load_tune_spec(path: str | Path) -> TuneSpec:
    """The spec at ``path``; an error names the file and the key at fault."""
    path = Path(path)
    spec = _toml(path)
    _only(spec, {"logs", "objective", "search", "space"}, f"{path}")
    entries = spec.get("logs", [])
    if not isinstance(entries, list) or not entries:
        raise DynslamError(f"{path}: logs: expected [[logs]] entries")
    tasks: list[Task] = []
    people_free: list[bool] = []
    for n, entry in enumerate(entries):
        where = f"{path}: logs[{n}]"
        entry = dict(entry)
        free = entry.pop("people_free", False)
        if not isinstance(free, bool):
            raise DynslamError(f"{where}: people_free: expected true or false")
        if entry.setdefault("commands", ["detect"]) != ["detect"]:
            raise DynslamError(f"{where}: commands: dynslam tune detector runs detect only")
        # batch's own reading of [[logs]]; its errors say logs[0]: renumbered to this entry.
        try:
            found = log_tasks([entry], path)
        except DynslamError as error:
            raise DynslamError(str(error).replace(f"{path}: logs[0]", where)) from None
        tasks += found
        people_free += [free] * len(found)

    objective = spec.get("objective", {})
    _only(objective, {"maximise", "max_objects_per_100_scans", "penalty"}, f"{path}: objective")
    maximise = objective.get("maximise", "f1")
    if maximise not in METRICS:
        raise DynslamError(f"{path}: objective.maximise = {maximise!r}: expected one of {', '.join(METRICS)}")
    limit = objective.get("max_objects_per_100_scans")
    if limit is not None and (not isinstance(limit, int | float) or isinstance(limit, bool) or limit < 0):
        raise DynslamError(f"{path}: objective.max_objects_per_100_scans: expected a number >= 0")
    penalty = objective.get("penalty", 1.0)
    if not isinstance(penalty, int | float) or isinstance(penalty, bool) or penalty < 0:
        raise DynslamError(f"{path}: objective.penalty: expected a number >= 0")
    if not any(t.reference for t in tasks):
        raise DynslamError(f"{path}: logs: no log has truth (truth = ...): nothing to maximise")
    if limit is not None and not any(people_free):
        raise DynslamError(f"{path}: objective.max_objects_per_100_scans: no log is people_free")

    search = spec.get("search", {})
    _only(search, {"method", "samples", "seed", "early_stopping", "grace", "reduction_factor", "max_concurrent"},
          f"{path}: search")
    method = search.get("method", "grid")
    if method not in METHODS:
        raise DynslamError(f"{path}: search.method = {method!r}: expected one of {', '.join(METHODS)}")
    if method == "optuna" and importlib.util.find_spec("optuna") is None:
        raise DynslamError(
            f"{path}: search.method = 'optuna' needs Optuna, which is not installed: pip install optuna "
            "(or use method = 'random' or 'grid')"
        )
    samples = search.get("samples", 1 if method == "grid" else 10)
    grace = search.get("grace", 1)
    concurrent = search.get("max_concurrent")
    for key, value in (("samples", samples), ("grace", grace), ("max_concurrent", concurrent or 1)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise DynslamError(f"{path}: search.{key}: expected an integer >= 1")
    seed = search.get("seed", 0)
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise DynslamError(f"{path}: search.seed: expected an integer")
    factor = search.get("reduction_factor", 2)
    if not isinstance(factor, int | float) or isinstance(factor, bool) or factor <= 1:
        raise DynslamError(f"{path}: search.reduction_factor: expected a number > 1")
    early = search.get("early_stopping", True)
    if not isinstance(early, bool):
        raise DynslamError(f"{path}: search.early_stopping: expected true or false")

    space = _space(spec.get("space", {}), path, method)
    return TuneSpec(path, tasks, people_free, space, maximise, None if limit is None else float(limit),
                    float(penalty), method, samples, seed, early, grace, float(factor), concurrent)


def _space(table: Any, path: Path, method: str) -> dict[str, tuple[str, list[Any]]]:
    if not isinstance(table, dict) or not table:
        raise DynslamError(f"{path}: space: expected a [space] table of detector.* parameters")
    space: dict[str, tuple[str, list[Any]]] = {}
    for key in sorted(table):
        where = f"{path}: space key {key!r}"
        value = table[key]
        if not key.startswith("detector."):
            raise DynslamError(f"{where}: expected detector.* (a DetectorConfig field)")
        if isinstance(value, list):
            if not value:
                raise DynslamError(f"{where}: expected a non-empty list of values")
            kind, args = "grid", value
        elif isinstance(value, dict) and len(value) == 1 and next(iter(value)) in _DISTRIBUTIONS:
            kind, args = next(iter(value.items()))
            if method == "grid":
                raise DynslamError(f"{where}: {kind} needs method = 'random' or 'optuna' (a grid takes a list)")
            if not isinstance(args, list) or not args or (kind != "choice" and len(args) != 2):
                raise DynslamError(f"{where}: {kind}: expected [low, high]" if kind != "choice" else
                                   f"{where}: choice: expected a non-empty list")
            if kind != "choice" and not (args[0] < args[1]):
                raise DynslamError(f"{where}: {kind}: expected low < high")
            if kind == "loguniform" and args[0] <= 0:
                raise DynslamError(f"{where}: loguniform: expected low > 0")
        else:
            raise DynslamError(
                f"{where}: expected a list of values or one of {{{' | '.join(f'{d} = [...]' for d in _DISTRIBUTIONS)}}}"
            )
        # Every value the search may take must make a detector: an unknown key or a bad value
        # is an error now, not a failed trial later.
        for probe in (args if kind in ("grid", "choice") else args[:1]):
            detector_config({key: probe}, where)
        space[key] = (kind, list(args))
    return space


def _only(entry: Any, allowed: set[str], where: str) -> None:
    if not isinstance(entry, dict):
        raise DynslamError(f"{where}: expected a table")
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise DynslamError(f"{where}: unknown key(s) {', '.join(unknown)} ({', '.join(sorted(allowed))})")


# --------------------------------------------------------------------------------------------
# The objective


def score(spec: TuneSpec, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The running objective of a trial after ``rows`` (the first logs of ``spec``, in order):
    ``score`` (mean of ``maximise`` over the logs with truth run), ``excess`` (objects per 100
    scans above the limit, summed over the people_free logs run), ``objective`` = score - penalty
    * excess, and ``feasible`` (every log run and no excess)."""
    values, excess = [], 0.0
    for task, free, row in zip(spec.tasks, spec.people_free, rows):
        if task.reference is not None:
            value = row.get(spec.maximise)
            values.append(0.0 if value is None or math.isnan(value) else float(value))
        if free and spec.max_objects_per_100_scans is not None:
            excess += max(0.0, float(row["objects_per_100_scans"]) - spec.max_objects_per_100_scans)
    mean = sum(values) / len(values) if values else 0.0
    return {
        "objective": mean - spec.penalty * excess, "score": mean, "excess": excess,
        "feasible": len(rows) == len(spec.tasks) and excess == 0.0, "logs_done": len(rows),
    }


def best_trial(trials: Iterable[Trial]) -> Trial | None:
    """The complete, feasible trial with the highest score (the first of equals), or None."""
    best = None
    for trial in trials:
        if trial.status == "complete" and trial.figures.get("feasible"):
            if best is None or trial.figures["score"] > best.figures["score"]:
                best = trial
    return best


def _task(base: Task, params: dict[str, Any]) -> Task:
    return replace(base, params={**base.params, **params})


def _plain(value: Any) -> Any:
    """A sampled value as a plain Python one (Tune samples numpy scalars)."""
    return value.item() if hasattr(value, "item") else value


# --------------------------------------------------------------------------------------------
# The search


def run_tune(
    spec: TuneSpec,
    *,
    serial: bool = False,
    address: str | None = None,
    num_cpus: int | None = None,
    on_trial: Callable[[Trial], None] | None = None,
) -> list[Trial]:
    """Runs the search of ``spec``; returns its trials in the order they were made.

    Without ``serial``: Ray Tune trials (``address``: a cluster's, else a local Ray on
    ``num_cpus`` cores), each one CPU, with ASHA early stopping if the spec asks for it.
    ``serial``: a grid or random search in this process, every trial run to the end.
    """
    if serial:
        return _serial(spec, on_trial)
    return _on_ray(spec, address, num_cpus, on_trial)


def _serial(spec: TuneSpec, on_trial: Callable[[Trial], None] | None) -> list[Trial]:
    if spec.method == "optuna":
        raise DynslamError(f"{spec.path}: search.method = 'optuna' runs on Ray Tune only (not --serial)")
    keys = list(spec.space)
    if spec.method == "grid":
        settings = [dict(zip(keys, values)) for values in itertools.product(*(spec.space[k][1] for k in keys))]
        settings = settings * spec.samples
    else:
        rng = random.Random(spec.seed)
        settings = [{k: _sample(rng, *spec.space[k]) for k in keys} for _ in range(spec.samples)]
    trials = []
    for number, params in enumerate(settings):
        trial = Trial(number, params)
        try:
            for base in spec.tasks:
                trial.rows.append(run_task(_task(base, params)))
        except Exception as error:
            trial.status, trial.error = "error", _reason(error)
        trial.figures = score(spec, trial.rows)
        trials.append(trial)
        if on_trial is not None:
            on_trial(trial)
    return trials


def _sample(rng: random.Random, kind: str, args: list[Any]) -> Any:
    if kind in ("grid", "choice"):
        return rng.choice(args)
    if kind == "uniform":
        return rng.uniform(args[0], args[1])
    if kind == "loguniform":
        return math.exp(rng.uniform(math.log(args[0]), math.log(args[1])))
    return rng.randrange(int(args[0]), int(args[1]))  # randint: [low, high) as Tune's


def _tune() -> Any:
    try:
        import ray
        from ray import tune
    except ImportError:
        raise DynslamError(
            "dynslam tune needs Ray Tune: pip install 'dynslam[scale]' (or run with --serial)"
        ) from None
    return ray, tune


def _trainable(config: dict[str, Any], spec: TuneSpec) -> None:
    """One Ray Tune trial: the logs one at a time, the running objective reported after each."""
    from ray import tune

    params = {k: _plain(v) for k, v in config.items()}
    rows: list[dict[str, Any]] = []
    for base in spec.tasks:
        rows.append(run_task(_task(base, params)))
        # The rows so far travel as JSON: a metric must be a number or a string to Tune.
        tune.report({**score(spec, rows), "rows": json.dumps(rows)})


def _param_space(spec: TuneSpec, tune: Any) -> dict[str, Any]:
    space = {}
    for key, (kind, args) in spec.space.items():
        if kind == "grid":
            space[key] = tune.grid_search(args) if spec.method == "grid" else tune.choice(args)
        elif kind == "randint":
            space[key] = tune.randint(int(args[0]), int(args[1]))
        else:
            space[key] = getattr(tune, kind)(*args) if kind != "choice" else tune.choice(args)
    return space


def _on_ray(spec: TuneSpec, address: str | None, num_cpus: int | None,
            on_trial: Callable[[Trial], None] | None) -> list[Trial]:
    ray, tune = _tune()
    from ray.tune.schedulers import ASHAScheduler, FIFOScheduler
    from ray.tune.search.basic_variant import BasicVariantGenerator

    if spec.method == "optuna":
        from ray.tune.search.optuna import OptunaSearch

        search_alg: Any = OptunaSearch(seed=spec.seed)
        concurrent = spec.max_concurrent  # Tune wraps a Searcher in its ConcurrencyLimiter
    else:
        # The generator limits its own trials at once (Tune ignores max_concurrent_trials for it).
        search_alg = BasicVariantGenerator(random_state=spec.seed, max_concurrent=spec.max_concurrent or 0)
        concurrent = None
    scheduler: Any = FIFOScheduler()
    if spec.early_stopping and len(spec.tasks) > 1:
        scheduler = ASHAScheduler(
            time_attr="logs_done", max_t=len(spec.tasks),
            grace_period=min(spec.grace, len(spec.tasks)), reduction_factor=spec.reduction_factor,
        )

    class Progress(tune.Callback):  # type: ignore[misc,name-defined]
        def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
            if on_trial is not None:
                on_trial(_from_tune(spec, 0, trial.config, trial.last_result, None))

        def on_trial_error(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
            if on_trial is not None:
                on_trial(_from_tune(spec, 0, trial.config, trial.last_result, "error"))

    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        with tempfile.TemporaryDirectory(prefix="dynslam-tune-") as storage:
            tuner = tune.Tuner(
                tune.with_parameters(_trainable, spec=spec),
                param_space=_param_space(spec, tune),
                tune_config=tune.TuneConfig(
                    search_alg=search_alg, scheduler=scheduler, num_samples=spec.samples,
                    metric="objective", mode="max", max_concurrent_trials=concurrent,
                    # A trial's actor runs the next trial: dynslam and the core are imported once.
                    reuse_actors=True,
                ),
                run_config=tune.RunConfig(
                    storage_path=storage, name="tune", verbose=0, callbacks=[Progress()],
                    # A trial whose task raised or whose worker died is run once more, as in batch.
                    failure_config=tune.FailureConfig(max_failures=1),
                ),
            )
            with _quiet_tune():
                results = tuner.fit()
            found = []
            for result in results:
                error = None if result.error is None else _reason(result.error)
                found.append((str((result.metrics or {}).get("trial_id", result.path)), result.config or {},
                              result.metrics or {}, error))
    finally:
        if started_here:
            ray.shutdown()
    found.sort(key=lambda item: item[0])
    return [_from_tune(spec, n, config, metrics, error) for n, (_, config, metrics, error) in enumerate(found)]


@contextlib.contextmanager
def _quiet_tune() -> Iterator[None]:
    """Tune's own console output off (its legacy reporter honours verbose=0; the new one prints a
    header box whatever the verbosity) and its INFO log lines: the progress bar is ours."""
    old = os.environ.get("RAY_AIR_NEW_OUTPUT")
    os.environ["RAY_AIR_NEW_OUTPUT"] = "0"
    loggers = [logging.getLogger(name) for name in ("ray.tune", "ray.train")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("RAY_AIR_NEW_OUTPUT", None)
        else:
            os.environ["RAY_AIR_NEW_OUTPUT"] = old
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _from_tune(spec: TuneSpec, number: int, config: dict[str, Any], metrics: dict[str, Any] | None,
               error: str | None) -> Trial:
    metrics = metrics or {}
    rows = json.loads(metrics["rows"]) if "rows" in metrics else []
    trial = Trial(number, {k: _plain(v) for k, v in config.items()}, rows)
    trial.figures = score(spec, rows)
    if error is not None:
        trial.status, trial.error = "error", error
    elif len(rows) < len(spec.tasks):
        trial.status = "stopped"
    return trial


def _reason(error: BaseException) -> str:
    """The one line of a trial's error (Tune wraps the task's own)."""
    cause = getattr(error, "cause", None) or error.__cause__
    if isinstance(cause, BaseException):
        error = cause
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[-1] if text else ''}"


# --------------------------------------------------------------------------------------------
# Outputs


def table_rows(trials: list[Trial]) -> list[dict[str, Any]]:
    """The trials table: one row per log a trial ran (the batch row of that log), headed by the
    trial's number, status, objective, score, excess, feasibility and whether it is the best; a
    trial that failed has one more row, with its parameters and its error."""
    best = best_trial(trials)
    rows = []
    for trial in trials:
        head = {
            "trial": trial.number, "status": trial.status,
            **{k: trial.figures.get(k) for k in ("objective", "score", "excess", "feasible", "logs_done")},
            "best": trial is best,
        }
        failed = [{**{k: _cell(v) for k, v in trial.params.items()}, "error": trial.error}] if trial.error else []
        rows += [{**head, **row} for row in [*trial.rows, *failed]]
    return rows


def _cell(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, list | dict) else value


def write_detector_toml(path: str | Path, params: dict[str, Any], comment: str = "") -> Path:
    """Writes the detector.* ``params`` as a detector config (``dynslam detect --config``), the
    other parameters at their defaults; ``comment`` lines head the file."""
    from dynslam.io.outputs import write_text

    detector_config(params, str(path))  # the values checked as detect will check them
    top: dict[str, Any] = {}
    tables: dict[str, dict[str, Any]] = {}
    for key, value in sorted(params.items()):
        if not key.startswith("detector."):
            continue
        *parts, name = key.removeprefix("detector.").split(".")
        (tables.setdefault(".".join(parts), {}) if parts else top)[name] = _plain(value)
    lines = [f"# {line}" if line else "#" for line in comment.splitlines()]
    lines += [f"{k} = {_toml_value(v)}" for k, v in top.items()]
    for table, values in tables.items():
        lines += ["", f"[{table}]", *(f"{k} = {_toml_value(v)}" for k, v in values.items())]
    return write_text(path, "\n".join(lines) + "\n")


def _toml_value(value: Any) -> str:
    # Numbers, booleans, strings and lists of them: JSON spells them as TOML does.
    if isinstance(value, float) and not math.isfinite(value):
        raise DynslamError(f"not a finite number: {value}")
    return json.dumps(value)
