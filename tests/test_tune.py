"""Detector tuning (dynslam.cli.tune, dynslam tune detector): the spec, the objective and its
constraint, the best config against the trials table, and the table's figures against single
runs, serially and on a local Ray of 2 CPUs with ASHA early stopping."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from dynslam import sim
from dynslam.cli.batch import Task, run_task
from dynslam.cli import main
from dynslam.perception.detection import DetectorConfig
from dynslam.errors import DynslamError
from dynslam.cli.tune import best_trial, load_tune_spec, run_tune, score, table_rows

# Figures that do not depend on timing: what must agree exactly.
EXACT = ("scans", "cycles", "objects", "tracks", "objects_per_100_scans", "precision", "recall", "f1")

# stationary-walker (seed 1) gives 68.75 objects per 100 scans at min_travel 0 and 56.25 at 0.3:
# with it marked people-free and a limit of 60, the trials of min_travel 0 are infeasible, and
# they score the higher F1 on wall-walker. The feasible best is min_travel 0.3.
SPEC = """\
[[logs]]
path = "stationary-walker/stationary-walker.clf"
people_free = true

[[logs]]
path = "wall-walker/wall-walker.clf"
truth = "{dir}/{stem}.truth.json"

[objective]
maximise = "f1"
max_objects_per_100_scans = 60.0
penalty = 1.0

[search]
method = "grid"

[space]
"detector.min_travel" = [0.0, 0.3]
"detector.noise_sigmas" = [3.0, 5.0]
"""


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("tune")
    for name in ("stationary-walker", "wall-walker"):
        sim.simulate(name, folder / name, seed=1)
    (folder / "spec.toml").write_text(SPEC)
    return folder


def _exact(row: dict) -> dict:
    return {k: row.get(k) for k in EXACT}


def test_the_objective_penalises_the_people_free_excess_and_feasibility_needs_every_log(logs: Path) -> None:
    spec = load_tune_spec(logs / "spec.toml")
    assert [t.command for t in spec.tasks] == ["detect", "detect"] and spec.people_free == [True, False]
    assert spec.trials() == 4
    over = {"objects_per_100_scans": 68.75}
    assert score(spec, [over]) == {"objective": -8.75, "score": 0.0, "excess": 8.75, "feasible": False, "logs_done": 1}
    full = score(spec, [{"objects_per_100_scans": 50.0}, {"objects_per_100_scans": 90.0, "f1": 0.5}])
    assert (full["objective"], full["feasible"]) == (0.5, True)


def test_serial_best_is_the_best_feasible_trial_and_the_table_equals_single_runs(logs: Path, capsys) -> None:
    out = logs / "serial"
    assert main(["tune", "detector", str(logs / "spec.toml"), "--out", str(out), "--serial", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["trials"] == 4 and summary["complete"] == 4 and summary["stopped"] == 0
    with open(out.with_suffix(".csv")) as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 8  # 4 trials x 2 logs
    trials: dict[str, list[dict]] = {}
    for row in rows:
        trials.setdefault(row["trial"], []).append(row)
    # The infeasible trials (min_travel 0) have the higher objective-free score: never chosen.
    infeasible = [t for t in trials.values() if t[0]["feasible"] == "False"]
    feasible = [t for t in trials.values() if t[0]["feasible"] == "True"]
    assert {t[0]["detector.min_travel"] for t in infeasible} == {"0.0"} and len(feasible) == 2
    assert max(float(t[0]["score"]) for t in infeasible) > max(float(t[0]["score"]) for t in feasible)
    best = max(feasible, key=lambda t: float(t[0]["score"]))
    assert [t[0]["best"] for t in trials.values()].count("True") == 1 and best[0]["best"] == "True"
    assert summary["best"]["trial"] == int(best[0]["trial"])
    # The detector config written is that trial's, and dynslam detect loads it.
    config = DetectorConfig.from_toml(Path(f"{out}.detector.toml"))
    assert (config.min_travel, config.noise_sigmas) == (float(best[0]["detector.min_travel"]),
                                                        float(best[0]["detector.noise_sigmas"]))
    # Each row's figures are those of dynslam detect and eval with its parameters.
    for row in best:
        assert main(["detect", row["input"], "--config", f"{out}.detector.toml", "--out", str(logs / "d.jsonl"),
                     "--quiet"]) == 0
        single = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert {k: int(row[k]) for k in ("scans", "cycles", "objects", "tracks")} == {
            k: single[k] for k in ("scans", "cycles", "objects", "tracks")}
        if row["f1"]:
            assert main(["eval", str(logs / "d.jsonl"), row["input"].removesuffix(".clf") + ".truth.json", "--json"]) == 0
            assert float(row["f1"]) == json.loads(capsys.readouterr().out.strip().splitlines()[-1])["f1"]


def test_a_spec_without_a_feasible_trial_writes_no_config_and_exits_1(logs: Path, capsys) -> None:
    spec = logs / "strict.toml"
    spec.write_text(SPEC.replace("max_objects_per_100_scans = 60.0", "max_objects_per_100_scans = 1.0"))
    out = logs / "strict"
    assert main(["tune", "detector", str(spec), "--out", str(out), "--serial", "--quiet"]) == 1
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["best"] is None and summary["feasible"] == 0
    assert out.with_suffix(".csv").exists() and not Path(f"{out}.detector.toml").exists()


def test_outputs_never_overwrite_an_input(logs: Path, capsys) -> None:
    spec = logs / "spec.toml"
    before = spec.read_text()
    assert main(["tune", "detector", str(spec), "--out", str(logs / "t"), "--best", str(spec), "--serial",
                 "--quiet"]) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err and spec.read_text() == before


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (SPEC.replace('"detector.min_travel"', '"detector.min_travell"'), "min_travell"),
        (SPEC.replace('"detector.min_travel"', '"min_travel"'), "space key 'min_travel'"),
        (SPEC.replace('"detector.noise_sigmas" = [3.0, 5.0]', '"detector.noise_sigmas" = [-1.0]'), "noise_sigmas"),
        (SPEC.replace('"detector.noise_sigmas" = [3.0, 5.0]', '"detector.noise_sigmas" = {uniform = [2, 4]}'),
         "needs method = 'random'"),
        (SPEC.replace('maximise = "f1"', 'maximise = "f2"'), "objective.maximise"),
        (SPEC.replace('method = "grid"', 'method = "annealing"'), "search.method"),
        (SPEC.replace("people_free = true", "people_free = true\ncommands = [\"slam\"]"), r"logs\[0\]: commands"),
        (SPEC.replace("[search]", "[search]\nbogus = 1"), "search: unknown key"),
        (SPEC.replace('path = "wall-walker', 'path = "nothing'), r"logs\[1\]: 'nothing"),
    ],
)
def test_a_bad_spec_names_the_file_and_the_key(logs: Path, text: str, message: str) -> None:
    spec = logs / "bad.toml"
    spec.write_text(text)
    with pytest.raises(DynslamError, match=message) as error:
        load_tune_spec(spec)
    assert "bad.toml" in str(error.value)


def test_optuna_when_missing_is_a_clear_error(logs: Path, monkeypatch) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "optuna" else real(name, *a))
    spec = logs / "optuna.toml"
    spec.write_text(SPEC.replace('method = "grid"', 'method = "optuna"'))
    with pytest.raises(DynslamError, match="pip install optuna") as error:
        load_tune_spec(spec)
    assert "optuna.toml" in str(error.value)


def test_a_failing_log_makes_its_trial_an_error_row_never_the_best(logs: Path) -> None:
    (logs / "junk.clf").write_bytes(b"\x00\x01 not a log \xff\n" * 10)
    spec = logs / "junk.toml"
    spec.write_text(SPEC.replace('path = "wall-walker/wall-walker.clf"', 'path = "junk.clf"\ntruth = "x.json"')
                    .replace('truth = "{dir}/{stem}.truth.json"\n', "", 1))
    trials = run_tune(load_tune_spec(spec), serial=True)
    assert all(t.status == "error" and "junk.clf" in (t.error or "") for t in trials) and best_trial(trials) is None
    table = table_rows(trials)
    assert len(table) == 8 and sum(1 for r in table if r["error"]) == 4  # the good log's rows stay


def test_without_ray_the_error_says_how_to_install_it(logs: Path, monkeypatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(DynslamError, match=r"pip install 'dynslam\[scale\]' \(or run with --serial\)"):
        run_tune(load_tune_spec(logs / "spec.toml"))


# --------------------------------------------------------------------------------------------
# On Ray Tune


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.tune")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_tune_best_is_the_best_feasible_and_rows_equal_run_task(logs: Path, local_ray) -> None:
    spec = load_tune_spec(logs / "spec.toml")
    trials = run_tune(spec)
    assert len(trials) == 4 and all(t.status in ("complete", "stopped") for t in trials)
    # Trials run two at a time: which ASHA cuts depends on the order they report in, but only
    # a min_travel 0 trial (excess 8.75 after the people-free log) can be below the rung's best.
    stopped = [t for t in trials if t.status == "stopped"]
    assert all(len(t.rows) == 1 and t.params["detector.min_travel"] == 0.0 for t in stopped)
    best = best_trial(trials)
    assert best is not None and best.figures["feasible"] and best.params["detector.min_travel"] == 0.3
    complete = [t for t in trials if t.status == "complete"]
    assert best.figures["score"] == max(t.figures["score"] for t in complete if t.figures["feasible"])
    table = table_rows(trials)
    assert sum(1 for r in table if r["best"]) == len(best.rows)
    # Every row is a single run_task of its log with the trial's parameters, exactly.
    for trial in trials:
        for base, row in zip(spec.tasks, trial.rows):
            single = run_task(Task("detect", base.input, {**base.params, **trial.params}, base.reference))
            assert _exact(row) == _exact(single)


def test_asha_cuts_a_trial_already_worse(logs: Path, local_ray) -> None:
    # One trial at a time, in grid order (min_travel varies fastest): after the first log the
    # rung holds -8.75 (min_travel 0) and 0 (min_travel 0.3), so the third trial (min_travel 0,
    # -8.75) is below the rung's best half and is cut; the fourth (0) is not.
    spec = logs / "asha.toml"
    spec.write_text(SPEC.replace('method = "grid"', 'method = "grid"\nmax_concurrent = 1'))
    trials = run_tune(load_tune_spec(spec))
    assert [t.status for t in trials] == ["complete", "complete", "stopped", "complete"]
    assert trials[2].params == {"detector.min_travel": 0.0, "detector.noise_sigmas": 5.0}
    assert len(trials[2].rows) == 1 and best_trial(trials) is trials[1]


def test_optuna_search_samples_the_space_and_finds_the_feasible_best(logs: Path, local_ray) -> None:
    pytest.importorskip("optuna")
    spec_path = logs / "optuna-run.toml"
    spec_path.write_text(
        SPEC.replace('method = "grid"', 'method = "optuna"\nsamples = 6\nseed = 3').replace(
            '"detector.noise_sigmas" = [3.0, 5.0]', '"detector.noise_sigmas" = {uniform = [3.0, 5.0]}'
        )
    )
    spec = load_tune_spec(spec_path)
    trials = run_tune(spec)
    assert len(trials) == 6 and all(t.status in ("complete", "stopped") for t in trials)
    for t in trials:
        assert t.params["detector.min_travel"] in (0.0, 0.3)
        assert 3.0 <= t.params["detector.noise_sigmas"] <= 5.0
    # Optuna's sampler proposes its own values, not the grid's.
    assert len({t.params["detector.noise_sigmas"] for t in trials}) > 2
    best = best_trial(trials)
    # Seeded, the sampler's first six draws hold both min_travel values; only 0.3 is feasible.
    assert best is not None and best.figures["feasible"] and best.params["detector.min_travel"] == 0.3
    for trial in trials:
        for base, row in zip(spec.tasks, trial.rows):
            single = run_task(Task("detect", base.input, {**base.params, **trial.params}, base.reference))
            assert _exact(row) == _exact(single)
