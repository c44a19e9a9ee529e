"""Batch runs (dynslam.cli.batch): the spec, rows equal to the single commands', and failures that
are reported without losing the other rows, serially and on a local Ray of 2 CPUs."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from dynslam import sim
from dynslam.cli import main
from dynslam.cli.batch import Task, load_spec, run_batch, write_table
from dynslam.errors import DynslamError

# Figures that do not depend on timing: what must agree exactly.
EXACT = ("scans", "cycles", "objects", "tracks", "objects_per_100_scans", "precision", "recall", "f1",
         "keyframes", "loop_closures")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("batch")
    for name in ("stationary-walker", "wall-walker"):
        sim.simulate(name, folder / name, seed=1)
    (folder / "spec.toml").write_text(
        '[[logs]]\nglob = "*/*.clf"\ncommands = ["detect", "slam"]\ntruth = "{dir}/{stem}.truth.json"\n\n'
        '[grid]\n"detector.lag" = [0.0, 3.0]\n"detector.min_fill" = [0.25]\n'
    )
    return folder


def _exact(row: dict) -> dict:
    return {k: row[k] for k in ("command", "input", *EXACT, "detector.lag") if k in row}


def test_spec_expands_the_grid_only_over_the_commands_that_use_it(logs: Path) -> None:
    tasks = load_spec(logs / "spec.toml")
    detect = [t for t in tasks if t.command == "detect"]
    slam = [t for t in tasks if t.command == "slam"]
    assert len(detect) == 4 and len(slam) == 2  # two logs; the detector grid does not repeat slam
    assert {t.params["detector.lag"] for t in detect} == {0.0, 3.0}
    assert all(t.reference and t.reference.endswith(".truth.json") for t in detect)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("bogus = 1\n", "unknown key"),
        ('[[logs]]\nglob = "nothing-*.clf"\n', "matches no file"),
        ('[[logs]]\nglob = "*/*.clf"\ncommands = ["navigate"]\n', "commands"),
        ('[[scenarios]]\nname = "demo-hall"\ncommands = ["navigate"]\n', "goal"),
        ('[[logs]]\nglob = "*/*.clf"\n[grid]\n"lag" = [1.0]\n', "detector.*"),
        ("[[logs]\n", "batch spec"),
    ],
)
def test_a_bad_spec_names_the_file_and_the_key(logs: Path, text: str, message: str) -> None:
    spec = logs / "bad.toml"
    spec.write_text(text)
    with pytest.raises(DynslamError, match=message) as error:
        load_spec(spec)
    assert "bad.toml" in str(error.value)


def test_serial_rows_equal_the_single_commands(logs: Path, capsys) -> None:
    rows = run_batch(load_spec(logs / "spec.toml"), serial=True)
    assert all(row["error"] is None for row in rows)
    for row in (r for r in rows if r["command"] == "detect"):
        config = logs / f"lag{row['detector.lag']}.toml"
        config.write_text(f"lag = {row['detector.lag']}\nmin_fill = 0.25\n")
        out = logs / "det.jsonl"
        assert main(["detect", row["input"], "--config", str(config), "--out", str(out), "--quiet"]) == 0
        single = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert {k: row[k] for k in ("scans", "cycles", "objects", "tracks")} == {
            k: single[k] for k in ("scans", "cycles", "objects", "tracks")
        }
        truth = row["input"].removesuffix(".clf") + ".truth.json"
        assert main(["eval", str(out), truth, "--json"]) == 0
        scored = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert row["f1"] == pytest.approx(scored["f1"], abs=0, rel=0)
    for row in (r for r in rows if r["command"] == "slam"):
        assert main(["slam", row["input"], "--out", str(logs / "poses.txt"), "--quiet"]) == 0
        single = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert (row["scans"], row["keyframes"], row["loop_closures"]) == (
            single["scans"], single["keyframes"], single["loop_closures"]
        )


def test_a_failing_task_is_a_reported_row_and_the_others_are_complete(logs: Path) -> None:
    junk = logs / "junk.log"
    junk.write_bytes(b"\x00\x01 not a log \xff\n" * 10)
    good = Task("detect", str(logs / "stationary-walker" / "stationary-walker.clf"), {"poses": "log"})
    rows = run_batch([good, Task("detect", str(junk), {"poses": "log"}), good], serial=True)
    assert rows[1]["error"] and "junk.log" in rows[1]["error"] and rows[1].get("objects") is None
    assert rows[0]["error"] is None and _exact(rows[0]) == _exact(rows[2])


def test_the_table_is_written_as_csv_and_parquet(logs: Path) -> None:
    rows = [
        {"command": "detect", "input": "a", "objects": 3, "f1": 0.5, "error": None},
        {"command": "slam", "input": "b", "keyframes": 2, "error": "DynslamError: b: no scans"},
    ]
    files = write_table(rows, logs / "table")
    assert [f.suffix for f in files] == [".csv", ".parquet"]
    lines = files[0].read_text().splitlines()
    assert lines[0] == "command,input,objects,f1,error,keyframes"
    assert lines[2] == "slam,b,,,DynslamError: b: no scans,2"
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(files[1]).to_pylist()
    assert table[0]["objects"] == 3 and table[1]["keyframes"] == 2 and table[1]["objects"] is None


# --------------------------------------------------------------------------------------------
# On Ray


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_rows_equal_the_serial_rows(logs: Path, local_ray) -> None:
    tasks = load_spec(logs / "spec.toml")
    serial = run_batch(tasks, serial=True)
    distributed = run_batch(tasks)
    assert [_exact(r) for r in distributed] == [_exact(r) for r in serial]
    assert all(r["error"] is None for r in distributed)


def _readers_of(path: Path) -> list[int]:
    """Pids of the processes that have ``path`` open (a task reading its log)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if any(os.readlink(fd) == str(path) for fd in (entry / "fd").iterdir()):
                pids.append(int(entry.name))
        except OSError:  # gone, or not ours to read
            continue
    return pids


def test_a_killed_worker_and_a_raising_task_are_reported_and_the_rest_complete(logs: Path, local_ray) -> None:
    busy = logs / "busy-hall"
    sim.simulate("busy-hall", busy, seed=2)
    long_task = Task("slam", str(busy / "busy-hall.clf"))
    quick = Task("detect", str(logs / "stationary-walker" / "stationary-walker.clf"), {"poses": "log"})
    raising = Task("detect", str(logs / "missing.clf"), {"poses": "log"})
    killed: list[int] = []
    stop = threading.Event()

    def killer() -> None:
        # Kill the worker reading the long task's log, on its first try and on its retry.
        while not stop.is_set() and len(killed) < 2:
            for pid in _readers_of(Path(long_task.input)):
                if pid not in killed:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
            time.sleep(0.02)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        rows = run_batch([quick, long_task, raising, quick])
    finally:
        stop.set()
        thread.join()
    assert len(killed) == 2, killed
    assert rows[1]["error"] and rows[1].get("keyframes") is None, rows[1]
    assert rows[2]["error"] and "missing.clf" in rows[2]["error"], rows[2]
    serial = run_batch([quick], serial=True)[0]
    assert _exact(rows[0]) == _exact(serial) == _exact(rows[3])
