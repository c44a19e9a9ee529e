"""What a Ray task costs over a direct call: `dynslam batch`'s scheduling overhead.

    python benches/batch_overhead.py [--tasks 40]

Runs the same detect tasks (the 16-scan stationary-walker log, about 0.1 s each) three ways:
directly in this process one after the other (``run_batch(serial=True)``), on a local Ray with one
CPU (tasks one at a time: the difference per task is the overhead), and on a local Ray with two
CPUs. Ray's start-up is timed apart. Prints one table; figures go in ``benches/README.md``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dynslam import sim
from dynslam.cli.batch import Task, run_batch


def _timed(tasks: list[Task], **options: object) -> float:
    t0 = time.perf_counter()
    rows = run_batch(tasks, **options)  # type: ignore[arg-type]
    assert all(r["error"] is None for r in rows), rows
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=40)
    args = parser.parse_args()
    import ray

    with tempfile.TemporaryDirectory() as folder:
        run = sim.simulate("stationary-walker", Path(folder), seed=0)
        tasks = [Task("detect", str(run.log_path), {"poses": "log"})] * args.tasks
        run_batch(tasks[:2], serial=True)  # imports and caches warmed
        direct = _timed(tasks, serial=True)
        print("| way | tasks | wall s | per task ms |\n|---|---|---|---|")
        print(f"| direct (serial) | {args.tasks} | {direct:.2f} | {1000 * direct / args.tasks:.1f} |")
        for cpus in (1, 2):
            t0 = time.perf_counter()
            ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
            startup = time.perf_counter() - t0
            run_batch(tasks[:cpus])  # workers started and dynslam imported in them
            wall = _timed(tasks)
            ray.shutdown()
            print(f"| Ray, {cpus} CPU (start-up {startup:.1f} s apart) | {args.tasks} | {wall:.2f} | {1000 * wall / args.tasks:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
