"""The LoRa command link under radio loss: N velocity commands over ``lorasim://`` with the
given loss each way; reports delivery, retries, latency, airtime and duty cycle.

Runs on a virtual clock (deterministic for a seed, faster than real time); the simulated modem
models the E32 (58-byte packets, 9600 baud UART) and the LoRa airtime.

    python benches/lora_faults.py [--commands 200] [--loss 0.2] [--sf 7] [--interval 1.0]
                                  [--seed 1] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import serial

from dynslam.devices.radio import lorasim
import dynslam.devices.radio  # noqa: F401  (registers lorasim://)
from dynslam.devices.radio.link import CommandLink
from dynslam.devices.radio.robot_side import RobotEndpoint

DT = 0.005


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commands", type=int, default=200)
    ap.add_argument("--loss", type=float, default=0.2, help="packet loss each way")
    ap.add_argument("--sf", type=int, default=7)
    ap.add_argument("--interval", type=float, default=1.0,
                    help="seconds from one command's outcome to the next command")
    ap.add_argument("--watchdog", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()

    key = os.urandom(32)
    clock = Clock()
    lorasim.reset("faults")
    lorasim.channel("faults").set_clock(clock)
    opts = f"loss={args.loss}&sf={args.sf}"
    host = serial.serial_for_url(f"lorasim://faults?side=host&{opts}&seed={args.seed}")
    rob = serial.serial_for_url(f"lorasim://faults?side=robot&{opts}&seed={args.seed + 1000}")
    link = CommandLink(host, key, clock=clock, sf=args.sf, seed=args.seed,
                       heartbeat_s=args.watchdog / 3)
    executed: list[float] = []
    robot = RobotEndpoint(rob, key, watchdog_s=args.watchdog, clock=clock, sf=args.sf,
                          on_command=lambda m: executed.append(m.vx))

    def step() -> None:
        clock.t += DT
        link.poll()
        robot.poll()

    wall = time.perf_counter()
    pendings = []
    for i in range(args.commands):
        vx = round(0.001 * (i + 1), 3)  # every command distinct
        p = link.send_velocity(vx, 0.0, 0.0)
        pendings.append((vx, p))
        while not p.done:
            step()
        end = clock.t + args.interval
        while clock.t < end:
            step()
    wall = time.perf_counter() - wall

    s = link.stats
    acked = [p for _, p in pendings if p.ok]
    delivered = set(executed)
    attempts = [p.attempts for _, p in pendings]
    lat = s.latencies_s
    ch = lorasim.channel("faults")
    out = {
        "commands": args.commands,
        "loss_each_way": args.loss,
        "sf": args.sf,
        "delivered": len(delivered),
        "executed_twice": len(executed) - len(delivered),
        "acked": len(acked),
        "failed": s.failed,
        "delivered_not_acked": len(delivered - {vx for vx, p in pendings if p.ok}),
        "retries": s.retries,
        "attempts_histogram": {str(k): attempts.count(k) for k in sorted(set(attempts))},
        "latency_ms": {"median": 1e3 * statistics.median(lat), "p95": 1e3 * pct(lat, 0.95),
                       "max": 1e3 * max(lat), "min": 1e3 * min(lat)},
        "heartbeats": s.heartbeats,
        "robot_duplicates": robot.stats.duplicates,
        "robot_watchdog_trips": robot.stats.watchdog_trips,
        "rejected_host": s.rejected,
        "rejected_robot": robot.stats.rejected,
        "packets_lost": {"host": ch.stats("host").packets_lost,
                         "robot": ch.stats("robot").packets_lost},
        "sim_time_s": clock.t,
        "airtime_host_s": s.airtime_s,
        "airtime_robot_s": robot.stats.airtime_s,
        "duty_cycle_host": s.airtime_s / clock.t,
        "duty_cycle_robot": robot.stats.airtime_s / clock.t,
        "budget_used_of_window": link.duty_cycle(),
        "budget_refusals": s.budget_refusals,
        "wall_time_s": wall,
    }
    print(f"lora_faults: {args.commands} velocity commands, loss {args.loss:.0%} each way, "
          f"SF{args.sf}, {args.interval:g} s between commands, seed {args.seed}")
    print(f"  delivered (executed by the robot): {out['delivered']}/{args.commands}, "
          f"executed twice: {out['executed_twice']}")
    print(f"  acknowledged: {out['acked']}, failed: {out['failed']} "
          f"(of which executed but not acknowledged: {out['delivered_not_acked']})")
    print(f"  retries: {s.retries}; attempts per command: {out['attempts_histogram']}; "
          f"robot re-acknowledged {robot.stats.duplicates} duplicates")
    lm = out["latency_ms"]
    print(f"  latency (first send to ack, acked commands): median {lm['median']:.0f} ms, "
          f"p95 {lm['p95']:.0f} ms, max {lm['max']:.0f} ms (min {lm['min']:.0f} ms)")
    print(f"  heartbeats: {s.heartbeats}; robot watchdog stops: {robot.stats.watchdog_trips}")
    print(f"  packets lost: host {out['packets_lost']['host']}, robot "
          f"{out['packets_lost']['robot']}")
    print(f"  airtime: host {s.airtime_s:.2f} s, robot {robot.stats.airtime_s:.2f} s over "
          f"{clock.t:.0f} s simulated: duty cycle host {out['duty_cycle_host']:.2%}, robot "
          f"{out['duty_cycle_robot']:.2%}; host budget used {out['budget_used_of_window']:.2%} "
          f"of the 1-hour window (limit {link.budget.fraction:.0%}), refusals "
          f"{s.budget_refusals}")
    print(f"  wall time {wall:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
