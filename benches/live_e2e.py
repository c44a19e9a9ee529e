"""The live loop end to end, N times: `dynslam.live.run_live` against `dynslam.sim.robot.SimulatedRobot`
(LD-OEM emulator on 127.0.0.1 TCP, robot endpoint over the simulated LoRa modem with loss on
both sides), in real time. Prints per run: reached, time, collisions, min gap, commands
sent/acked/failed, retries, latency median/p95/max, duty cycle; with --readme, appends the
section "Live loop end to end" to benches/README.md with these measured figures.

    python benches/live_e2e.py                     # 3 runs, 20 % loss, watchdog 2 s
    python benches/live_e2e.py --runs 5 --loss 0.0 --watchdog 3 --heartbeat 1.0
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORLD = ROOT / "tests" / "data" / "e2e-room.toml"
GOAL = (2.5, -0.5)


def one(run: int, args: argparse.Namespace, key_file: Path) -> dict:
    from dynslam.live.config import LinkConfig, LiveConfig, OutputsConfig
    from dynslam.live.e2e import run_e2e

    config = LiveConfig(link=LinkConfig(heartbeat_s=args.heartbeat), outputs=OutputsConfig(status=False, print_summary=False))
    r = run_e2e(
        args.world, GOAL, key_file, seed=args.seed + run, loss=args.loss, radio_seed=100 + run,
        channel=f"bench{run}", watchdog_s=args.watchdog, max_time=args.max_time, config=config,
    )
    s = r.live
    sent = s.commands
    return {
        "run": run,
        "seed": args.seed + run,
        "reached": r.reached,
        "host_reached": bool(s.goal_reached),
        "time_s": s.time_to_goal_s,
        "elapsed_s": s.elapsed_s,
        "goal_error_m": r.goal_error,
        "collisions": r.robot["collisions"],
        "min_gap_m": r.robot["min_gap_m"],
        "distance_m": r.robot["distance_m"],
        "commands": sent,
        "paths": s.paths_sent,
        "velocities": s.velocities_sent,
        "stops_sent": s.stops_sent,
        "stale_stops": s.stale_stops,
        "acked": s.acked,
        "failed": s.failed,
        "preempted": s.preempted,
        "retries": s.retries,
        "frames_sent": s.frames_sent,
        "heartbeats": s.heartbeats,
        "latency_median_ms": s.latency_median_ms,
        "latency_p95_ms": s.latency_p95_ms,
        "latency_max_ms": s.latency_max_ms,
        "airtime_s": s.airtime_s,
        "duty_cycle": s.duty_cycle,
        "robot_airtime_s": r.robot["airtime_s"],
        "watchdog_stops": r.robot["watchdog_stops"],
        "watchdog_stops_seen": s.watchdog_stops_seen,
        "rejected_robot": sum(r.robot["rejected"].values()),
        "rejected_host": sum(s.rejected.values()),
        "nav_stops": s.stops,
        "evasive_cycles": s.evasive_cycles,
        "ms_per_cycle": s.ms_per_cycle,
        "ms_per_cycle_p95": s.ms_per_cycle_p95,
        "scans": s.scans,
        "scans_skipped": s.scans_skipped,
        "stop_acked": s.stop_acked,
        "reason": s.reason,
    }


def _f(v, fmt="{:.0f}") -> str:
    return "-" if v is None else fmt.format(v)


def table(rows: list[dict]) -> str:
    head = (
        "| run | reached | time s | collisions | min gap m | commands sent / acked / failed / pre-empted | retries "
        "| latency median / p95 / max ms | duty cycle | watchdog stops |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['run']} | {'yes' if r['reached'] else 'NO'} | {_f(r['time_s'], '{:.1f}')} | {r['collisions']} "
            f"| {r['min_gap_m']:.2f} | {r['commands']} ({r['paths']} paths, {r['velocities']} velocities, "
            f"{r['stops_sent']} stops, {r['stale_stops']} stale) / {r['acked']} / {r['failed']} / {r['preempted']} "
            f"| {r['retries']} "
            f"| {_f(r['latency_median_ms'])} / {_f(r['latency_p95_ms'])} / {_f(r['latency_max_ms'])} "
            f"| {100 * r['duty_cycle']:.1f} % | {r['watchdog_stops']} |"
        )
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--loss", type=float, default=0.2, help="packet loss each way (default 0.2)")
    p.add_argument("--watchdog", type=float, default=2.0, help="robot watchdog, s (default 2)")
    p.add_argument("--heartbeat", type=float, default=0.65, help="host heartbeat period, s (default 0.65)")
    p.add_argument("--max-time", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=0, help="world seed of the first run (+1 per run)")
    p.add_argument("--world", default=str(WORLD))
    p.add_argument("--json", type=Path, default=None, help="write the rows as JSON here")
    p.add_argument("--readme", action="store_true", help="append the section to benches/README.md")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)

    from dynslam.devices.radio import write_key_file

    tmp = Path(tempfile.mkdtemp(prefix="live-e2e-"))
    key_file = tmp / "key"
    write_key_file(key_file)
    started = datetime.now(timezone.utc)
    load0 = os.getloadavg()
    rows = []
    t0 = time.perf_counter()
    for i in range(args.runs):
        row = one(i, args, key_file)
        rows.append(row)
        print(
            f"run {i}: reached {row['reached']} in {_f(row['time_s'], '{:.1f}')} s, collisions "
            f"{row['collisions']}, min gap {row['min_gap_m']:.2f} m, commands {row['commands']} / acked "
            f"{row['acked']} / failed {row['failed']}, retries {row['retries']}, latency "
            f"{_f(row['latency_median_ms'])} / {_f(row['latency_p95_ms'])} / {_f(row['latency_max_ms'])} ms, "
            f"duty cycle {100 * row['duty_cycle']:.1f} %, watchdog stops {row['watchdog_stops']}",
            flush=True,
        )
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    print()
    print(table(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2, default=float), encoding="utf-8")
    if args.readme:
        from dynslam.devices.radio import Heartbeat, encode_frame, lora_airtime_s

        hb_air = lora_airtime_s(len(encode_frame(Heartbeat(), 1, b"k" * 32)))
        hb_share = sum(r["heartbeats"] for r in rows) * hb_air / max(sum(r["airtime_s"] for r in rows), 1e-9)
        reached = sum(r["reached"] for r in rows)
        lats = [r["latency_median_ms"] for r in rows if r["latency_median_ms"] is not None]
        cmd = "python benches/live_e2e.py" + ("" if len(sys.argv) == 1 else " " + " ".join(
            a for a in sys.argv[1:] if a != "--readme"))
        text = f"""
## Live loop end to end

`live_e2e.py` runs `dynslam.live.run_live` against `dynslam.sim.robot.SimulatedRobot` in one
process, in real time: the LD-OEM emulator streams the simulated robot's scans over TCP on
127.0.0.1 (the real `LdOemClient` path), and commands go over the simulated LoRa modem
(`lorasim://`, E32 packets, 9600 baud UART, SF7 airtime) with {100 * args.loss:.0f} % packet loss on each
side to the robot's `RobotEndpoint`, which follows the waypoints itself. World
`tests/data/e2e-room.toml` (12 m x 8 m room, two people crossing), goal {GOAL} 7 m from the start,
robot watchdog {args.watchdog:g} s, heartbeat every {args.heartbeat:g} s. "Reached": the robot's *true*
position within 0.3 m of the goal at the end; collisions and gaps from the simulator's ground
truth (robot radius 0.3 m, people 0.25 m, collision below 0.1 m); latency from the first send of
a command to its acknowledgement; duty cycle = the host's airtime over the run's time.

```sh
. .venv/bin/activate
{cmd}
```

Run at {started:%H:%M} UTC on {started:%Y-%m-%d}, {os.cpu_count()} cores ({platform.processor() or platform.machine()}),
Python {platform.python_version()}, load average {load0[0]:.1f} before and {load1[0]:.1f} after (other
sessions' jobs on the machine); {args.runs} runs in {wall:.0f} s of wall time.

{table(rows)}

Reached {reached} of {len(rows)}, {sum(r['collisions'] for r in rows)} collisions in {sum(r['collisions'] > 0 for r in rows)} runs
(closest {min(r['min_gap_m'] for r in rows):.2f} m); median command latency over the runs
{statistics.median(lats) if lats else float('nan'):.0f} ms. Host-side SLAM + detection + navigation took
{statistics.mean(r['ms_per_cycle'] for r in rows):.1f} ms a cycle on average (p95 up to
{max(r['ms_per_cycle_p95'] for r in rows):.1f} ms); {sum(r['scans_skipped'] for r in rows)} scans skipped for lag.
The host's duty cycle was above 10 % in {sum(r['duty_cycle'] > 0.10 for r in rows)} of {len(rows)} runs;
heartbeats ({hb_air * 1e3:.1f} ms on air each, one whenever nothing else was sent for the heartbeat
period) were {100 * hb_share:.0f} % of the host's airtime, commands and their retries the rest
({sum(r['paths'] for r in rows)} paths, {sum(r['velocities'] for r in rows)} evasive velocities, {sum(r['retries'] for r in rows)} retries in all).
"""
        readme = ROOT / "benches" / "README.md"
        old = readme.read_text(encoding="utf-8")
        mark = "\n## Live loop end to end\n"
        if mark in old:  # replace this script's own section, leave every other one alone
            i = old.index(mark)
            j = old.find("\n## ", i + len(mark))
            rest = "" if j < 0 else old[j:]
            readme.write_text(old[:i].rstrip("\n") + "\n" + text + rest, encoding="utf-8")
        else:
            readme.write_text(old.rstrip("\n") + "\n" + text, encoding="utf-8")
        print(f"\nwrote the section to {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
