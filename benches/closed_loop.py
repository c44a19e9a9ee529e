"""Closed-loop runs in the simulator: navigation to a goal and exploration among walking people.

    python benches/closed_loop.py [--runs 20] [--first-seed 0] [--modes goal,explore]
                                  [--scenario demo-hall] [--goal 8,-6] [--max-time 240]
                                  [--people yielding,oblivious] [--jobs 2] [--json out.json]

Each run is one seed of the scenario (the people's paths, speeds and timing change with it). It
prints one line per run and a Markdown table of the totals: collisions (a person's or cart's
footprint closer than 0.1 m to the robot's), goals reached where a path exists, time, path length
against the shortest path in the static map, stops and re-plans, and for exploration the share of
the reachable free space mapped. ``--people`` runs the same seeds with people and carts that give
way to the robot (``yielding``, after their reaction time) and with people who walk their schedule
through it (``oblivious``, the worst case); the table has a row for each.

The runs are ``dynslam batch`` tasks (:func:`dynslam.cli.batch.run_batch`, ``navigate`` and
``explore`` tasks): with ``--jobs N`` above 1 on a local Ray of N CPUs (the ``dynslam[scale]``
extra), else one after the other in this process. A run that fails twice is reported and the
others are tabled.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import fields
from pathlib import Path

from dynslam.cli.batch import Task, run_batch
from dynslam.sim.closed_loop import RunMetrics


def _task(scenario: str, people: str, mode: str, seed: int, goal: tuple[float, ...], max_time: float) -> Task:
    """The batch task of one run: navigate (mode goal) or explore."""
    params: dict = {"seed": seed, "max_time": max_time, "people": people}
    if mode == "goal":
        params["goal"] = list(goal)
    return Task("navigate" if mode == "goal" else "explore", scenario, params)


def _metrics(row: dict) -> dict:
    """A batch row as the run's metrics: RunMetrics.to_dict() (its fields, in order) and wall_s."""
    given = {"scenario": row["input"], "mode": "goal" if row["command"] == "navigate" else "explore"}
    return {**{f.name: given.get(f.name, row.get(f.name)) for f in fields(RunMetrics)}, "wall_s": row["wall_s"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--modes", default="goal,explore")
    parser.add_argument("--scenario", default="demo-hall")
    parser.add_argument("--goal", default="8,-6")
    parser.add_argument("--max-time", type=float, default=240.0)
    parser.add_argument("--people", default="yielding", help="comma-separated: yielding, oblivious")
    parser.add_argument("--jobs", type=int, default=1, help="runs at once (CPUs of a local Ray; 1: one after the other in this process); wall s is per run")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    goal = tuple(float(v) for v in args.goal.split(","))
    peoples, modes = args.people.split(","), args.modes.split(",")
    tasks = [_task(args.scenario, people, mode, seed, goal, args.max_time)
             for people in peoples for mode in modes for seed in range(args.first_seed, args.first_seed + args.runs)]
    failed = []
    # Runs end in any order on Ray; their lines are printed in run order, as they were.
    ended: dict[tuple, dict] = {}
    order = iter([(t.command, t.params["seed"], t.params["people"]) for t in tasks])
    upcoming = [next(order, None)]

    def ended_one(row: dict) -> None:
        ended[(row["command"], row["seed"], row["people"])] = row
        while upcoming[0] is not None and upcoming[0] in ended:
            report(ended.pop(upcoming[0]))
            upcoming[0] = next(order, None)

    def report(row: dict) -> None:
        if row["error"] is not None:
            failed.append(row)
            print(f"{row['people']} {row['command']} seed {row['seed']}: failed: {row['error']}", file=sys.stderr, flush=True)
            return
        m = _metrics(row)
        mode, seed = m["mode"], m["seed"]
        extra = (f"reached {m['goal_reached']} in {m['time_to_goal_s']} s, path x{m['path_ratio']:.2f}"
                 if mode == "goal" and m["path_ratio"] else f"coverage {m['coverage']}, complete {m['exploration_complete']}")
        print(f"{m['people']} {mode} seed {seed}: collisions {m['collisions']} ({m['collisions_at_rest']} at rest, min gap {m['min_mover_gap']:.2f} m), "
              f"{extra}, stops {m['stops']}, replans {sum(m['replans'].values())}, "
              f"{m['time_s']:.1f} s simulated in {m['wall_s']:.1f} s, {m['ms_per_cycle']:.1f} ms/cycle",
              file=sys.stderr, flush=True)

    done = run_batch(tasks, serial=args.jobs <= 1, num_cpus=args.jobs, on_row=ended_one)
    rows = [_metrics(row) for row in done if row["error"] is None]
    print("| people | mode | runs | collisions (at rest) | runs with a collision | min gap (m) | goal reached | coverage min / mean | "
          "complete | sim time mean (s) | path / shortest mean (max) | stops mean | re-plans mean | ms/cycle mean (p95 max) | wall s mean |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for people, mode in ((p, m) for p in peoples for m in modes):
        rs = [r for r in rows if r["mode"] == mode and r["people"] == people]
        if not rs:
            continue
        coll = f"{sum(r['collisions'] for r in rs)} ({sum(r['collisions_at_rest'] for r in rs)})"
        with_coll = sum(1 for r in rs if r["collisions"])
        gap = min(r["min_mover_gap"] for r in rs)
        if mode == "goal":
            exists = [r for r in rs if r["path_exists"]]
            reached = f"{sum(1 for r in exists if r['goal_reached'])}/{len(exists)}"
            ratios = [r["path_ratio"] for r in rs if r["path_ratio"]]
            ratio = f"{statistics.mean(ratios):.2f} ({max(ratios):.2f})" if ratios else "-"
            cov, complete = "-", "-"
        else:
            reached, ratio = "-", "-"
            covs = [r["coverage"] for r in rs]
            cov = f"{min(covs):.3f} / {statistics.mean(covs):.3f}"
            complete = f"{sum(1 for r in rs if r['exploration_complete'])}/{len(rs)}"
        print(f"| {people} | {mode} | {len(rs)} | {coll} | {with_coll} | {gap:.2f} | {reached} | {cov} | {complete} | "
              f"{statistics.mean(r['time_s'] for r in rs):.1f} | {ratio} | "
              f"{statistics.mean(r['stops'] for r in rs):.1f} | {statistics.mean(sum(r['replans'].values()) for r in rs):.1f} | "
              f"{statistics.mean(r['ms_per_cycle'] for r in rs):.1f} ({max(r['ms_per_cycle_p95'] for r in rs):.1f}) | "
              f"{statistics.mean(r['wall_s'] for r in rs):.1f} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
