"""Soak bench for SLAM: hours of simulated driving around one loop, memory and time per scan.

    python benches/soak.py [--scans 36000] [--every 1000] [--speed 1.0] [--keep-scans]
                           [--walker] [--config JSON] [--json OUT|-]

The simulator drives a 360° lidar (the default SICK LD-OEM model: 720 beams, 10 Hz, realistic
noise) around a 25 m loop (a rounded rectangle around a central block in an 11 m x 7.5 m room
with pillars and shelves), lap after lap, for ``--scans`` scans (36,000 = one hour at 10 Hz),
and feeds every scan to :class:`dynslam.perception.slam.Slam` without odometry, as ``dynslam slam
--no-log-poses`` does; ``keep_scans`` is off unless ``--keep-scans`` (a robot running for hours
builds its map incrementally). Every ``--every`` scans it prints the process's resident memory
(VmRSS), the median and 95th percentile milliseconds per scan of SLAM alone over those scans
(the simulator is timed apart) and the 95th percentile of the thread's CPU time per scan (which
other work on a shared machine does not inflate), keyframes, loop closures, match warnings and the laps driven.

The VM's CPU speed drifts by up to 2x over minutes, so a raw p95 says as much about the machine
as about SLAM. Every ``--ref-every`` scans the bench therefore times a **reference**: a fresh
``Slam`` fed the run's first ``--ref-scans`` scans, the same work each time (thread CPU time).
``ref ms`` is the block's median reference time per scan and ``p95/ref`` the block's CPU p95 in
units of it: a SLAM whose work per scan grows with the run shows as a rising ``p95/ref``, a
machine that slows down does not.

At the end: RSS growth per 1000 scans after the first lap (least squares over the reports whose
whole block of scans lies after it) and how flat the p95 is over those reports, wall, CPU and in
reference units: largest over smallest, the trend (the change of the least-squares line from the
first report to the last) and the blocks within 20 % of the median. The issue's targets: growth
under 1 MB per 1000 scans, p95 flat within 20 %.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from dynslam import _core
from dynslam.perception.slam import Slam
from dynslam.sim import to_scan

#: The loop the sensor drives: a rounded rectangle of 8.7 m x 4.5 m, corners of radius 0.8 m:
#: 25.0 m a lap.
LOOP_W, LOOP_H, CORNER = 8.7, 4.5, 0.8


def loop_waypoints(spacing: float = 0.5) -> list[tuple[float, float]]:
    """One lap of waypoints about ``spacing`` m apart, counter-clockwise from the middle of the
    bottom side. Even spacing matters: the simulator's open paths are uniform Catmull-Rom
    splines, which make cusps (turns of 100°+ in one scan) where long legs meet short ones."""
    w, h, r = LOOP_W / 2, LOOP_H / 2, CORNER
    total = loop_length()
    n = max(8, round(total / spacing))
    straight_x, straight_y, arc = 2 * (w - r), 2 * (h - r), math.pi * r / 2
    # The perimeter as pieces: (length, point at distance s into the piece).
    pieces = [
        (straight_x / 2, lambda s: (s, -h)),
        (arc, lambda s: (w - r + r * math.cos(-math.pi / 2 + s / r), -h + r + r * math.sin(-math.pi / 2 + s / r))),
        (straight_y, lambda s: (w, -h + r + s)),
        (arc, lambda s: (w - r + r * math.cos(s / r), h - r + r * math.sin(s / r))),
        (straight_x, lambda s: (w - r - s, h)),
        (arc, lambda s: (-w + r + r * math.cos(math.pi / 2 + s / r), h - r + r * math.sin(math.pi / 2 + s / r))),
        (straight_y, lambda s: (-w, h - r - s)),
        (arc, lambda s: (-w + r + r * math.cos(math.pi + s / r), -h + r + r * math.sin(math.pi + s / r))),
        (straight_x / 2, lambda s: (-w + r + s, -h)),
    ]
    pts = []
    for k in range(n):
        s = k * total / n
        for length, at in pieces:
            if s <= length:
                pts.append(at(s))
                break
            s -= length
    return pts


def loop_length() -> float:
    w, h, r = LOOP_W, LOOP_H, CORNER
    return 2 * (w - 2 * r) + 2 * (h - 2 * r) + 2 * math.pi * r


def world_toml(laps: int, speed: float, walker: bool) -> str:
    lap = loop_waypoints()
    path = lap * laps + [lap[0]]
    fmt = ", ".join(f"[{x:.4f}, {y:.4f}]" for x, y in path)
    mover = (
        """
[[movers]]
kind = "person"
name = "walker"
path = [[-4.8, 3.2], [4.8, 3.2]]
speed = 0.8
end = "pingpong"
wander = 0.2
"""
        if walker
        else ""
    )
    return f"""name = "soak-loop"
description = "A 25 m loop around a central block, driven lap after lap"
scans = 1
[lidar]
noise = "realistic"
[sensor]
path = [{fmt}]
speed = {speed}
[[walls]]
points = [[-5.5, -3.75], [5.5, -3.75], [5.5, 3.75], [-5.5, 3.75]]
closed = true
[[boxes]]
center = [0.0, 0.0]
size = [5.0, 1.2]
[[boxes]]
center = [-5.2, 0.5]
size = [0.5, 1.6]
[[circles]]
center = [3.0, 2.9]
radius = 0.2
[[circles]]
center = [-2.0, -3.0]
radius = 0.25
[[boxes]]
center = [4.6, -3.3]
size = [1.2, 0.5]
{mover}"""


def rss_mb() -> float:
    """Resident memory of this process in MB (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


def flat(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """How flat ``y`` (one figure per block) is over the run: largest over smallest, the change
    of its least-squares line from the first block to the last (a cost that grows with the run
    shows here, block-to-block noise averages out), and how many blocks lie within 20 % of the
    median."""
    slope, icept = np.polyfit(x, y, 1)
    first, last = slope * x[0] + icept, slope * x[-1] + icept
    return {
        "ratio": float(y.max() / y.min()),
        "trend": float(last / first - 1.0),
        "within": float(np.sum(np.abs(y / np.median(y) - 1.0) <= 0.2)),
    }


def reference_ms(scans: list[object], config: str) -> float:
    """Thread CPU milliseconds per scan of a fresh ``Slam`` fed ``scans``: fixed work, to tell
    the machine's speed at this moment from the run's own cost."""
    ref = Slam(json.loads(config), keep_scans=False)
    c0 = time.thread_time()
    for scan in scans:
        ref.update(scan)
    return (time.thread_time() - c0) * 1e3 / len(scans)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scans", type=int, default=36_000, help="scans to drive (36,000: 1 h at 10 Hz)")
    ap.add_argument("--every", type=int, default=1000, help="report every N scans")
    ap.add_argument("--speed", type=float, default=1.0, help="driving speed (m/s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep-scans", action="store_true", help="Slam(keep_scans=True), as `dynslam slam` did")
    ap.add_argument("--walker", action="store_true", help="a person walking to and fro across the loop")
    ap.add_argument("--config", default="{}", help="JSON object of SlamConfig overrides")
    ap.add_argument("--ref-every", type=int, default=100, help="time the reference every N scans")
    ap.add_argument("--ref-scans", type=int, default=30, help="scans of the reference workload")
    ap.add_argument("--json", default=None, help="write the reports as JSON to a file, or - for stdout")
    args = ap.parse_args(argv)
    if args.scans < 1 or args.every < 1 or not args.speed > 0 or args.ref_every < 1 or args.ref_scans < 2:
        ap.error("--scans, --every, --speed and --ref-every must be positive, --ref-scans at least 2")

    lap_scans = loop_length() / args.speed * 10.0
    laps = int(math.ceil(args.scans / lap_scans)) + 1
    sim = _core.Simulator.from_toml(world_toml(laps, args.speed, args.walker), "soak-loop", seed=args.seed)
    angles = np.asarray(sim.angles, dtype=np.float64)
    slam = Slam(json.loads(args.config), keep_scans=args.keep_scans)
    print(
        f"soak: {args.scans} scans at 10 Hz around a {loop_length():.1f} m loop at {args.speed} m/s "
        f"({lap_scans:.0f} scans a lap), keep_scans={args.keep_scans}, walker={args.walker}"
    )
    print(
        f"{'scans':>7} {'laps':>6} {'RSS MB':>8} {'p50 ms':>7} {'p95 ms':>7} {'max ms':>7} {'cpu p95':>7} "
        f"{'ref ms':>7} {'p95/ref':>7} {'kf':>6} {'loops':>6} {'warn':>5} {'sim s':>6}"
    )
    reports = []
    times: list[float] = []
    cpu: list[float] = []
    ref_scans: list[object] = []
    refs: list[float] = []
    sim_s = 0.0
    for k in range(1, args.scans + 1):
        t0 = time.perf_counter()
        s = sim.step()
        scan = to_scan(sim, s, angles)
        # No odometry, as `dynslam slam --no-log-poses`.
        scan.pose = None
        if len(ref_scans) < args.ref_scans:
            ref_scans.append(scan)
        t1, c1 = time.perf_counter(), time.thread_time()
        slam.update(scan)
        times.append((time.perf_counter() - t1) * 1e3)
        cpu.append((time.thread_time() - c1) * 1e3)
        sim_s += t1 - t0
        if k % args.ref_every == 0 and len(ref_scans) == args.ref_scans:
            refs.append(reference_ms(ref_scans, args.config))
        if k % args.every == 0 or k == args.scans:
            ms = np.asarray(times)
            cpu95 = float(np.percentile(np.asarray(cpu), 95))
            ref = float(np.median(refs)) if refs else math.nan
            r = {
                "scans": k,
                "laps": k / lap_scans,
                "rss_mb": rss_mb(),
                "p50_ms": float(np.percentile(ms, 50)),
                "p95_ms": float(np.percentile(ms, 95)),
                "max_ms": float(ms.max()),
                "cpu_p95_ms": cpu95,
                "ref_ms": ref,
                "p95_per_ref": cpu95 / ref,
                "keyframes": slam.keyframes,
                "loop_closures": slam.loop_closures,
                "warnings": slam.warnings["total"],
            }
            reports.append(r)
            print(
                f"{k:>7} {r['laps']:>6.1f} {r['rss_mb']:>8.1f} {r['p50_ms']:>7.2f} {r['p95_ms']:>7.2f} "
                f"{r['max_ms']:>7.1f} {r['cpu_p95_ms']:>7.2f} {r['ref_ms']:>7.2f} {r['p95_per_ref']:>7.2f} "
                f"{r['keyframes']:>6} {r['loop_closures']:>6} {r['warnings']:>5} {sim_s:>6.1f}",
                flush=True,
            )
            times, cpu, refs = [], [], []
    t0 = time.perf_counter()
    slam.finish()
    finish_s = time.perf_counter() - t0
    # Reports whose whole block of scans lies after the first lap (the lap that maps).
    after = [r for r in reports if (r["scans"] - args.every) / lap_scans >= 1.0 and r["scans"] % args.every == 0]
    growth = math.nan
    flatness: dict[str, dict[str, float]] = {}
    if len(after) >= 2:
        x = np.array([r["scans"] for r in after], dtype=np.float64) / 1000.0
        growth = float(np.polyfit(x, np.array([r["rss_mb"] for r in after]), 1)[0])
        for key in ("p95_ms", "cpu_p95_ms", "p95_per_ref", "ref_ms"):
            flatness[key] = flat(x, np.array([r[key] for r in after]))
    print(f"after the first lap ({len(after)} blocks): RSS growth {growth:.2f} MB per 1000 scans (target < 1); finish() {finish_s:.1f} s")
    print(f"{'':>22} {'largest/smallest':>16} {'trend':>8} {'within 20 % of median':>22}")
    for key, label in (("p95_ms", "wall p95"), ("cpu_p95_ms", "CPU p95"), ("p95_per_ref", "CPU p95 / reference"), ("ref_ms", "reference (machine)")):
        if key in flatness:
            f = flatness[key]
            print(f"{label:>22} {f['ratio']:>16.2f} {f['trend'] * 100:>+7.1f}% {f['within']:>15.0f} of {len(after)}")
    if args.json:
        text = json.dumps(
            {"args": vars(args), "reports": reports, "rss_growth_mb_per_1000": growth,
             "flatness": flatness, "finish_seconds": finish_s},
            indent=2,
        )
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
