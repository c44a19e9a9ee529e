"""Throughput of the LD-OEM client: profiles of 2,881 points at 20 Hz, CPU cost per profile.

    python benches/bench_lidar.py [--profiles 200] [--points 2881] [--hz 20] [--json FILE]

Two measurements, CPU time by ``time.process_time()`` of this process:

1. **decoder**: ``--profiles`` streamed 0x39FF profile frames of ``--points`` points (one
   sector, 0.125 degree step, distances varying per profile), pre-encoded, fed to
   :class:`FrameDecoder` in 64 KiB pieces (as ``recv`` hands them over), each frame parsed by
   :func:`parse_profile` and turned into ranges/angles arrays and a :class:`Scan`. Repeated
   ``--repeat`` times; the median per-profile time is reported, and the CPU share of one core
   that ``--hz`` profiles a second would take.
2. **socket**: the real path. The emulator runs in a *child process* (its CPU is not counted)
   streaming ``--points``-point profiles at ``--hz`` (pulse caps off: the real device cannot do
   2,881 points at 20 Hz); this process runs :class:`LdOemClient` (start-up, stream request,
   ``scans()``) for ``--profiles`` profiles. Reported: CPU seconds / wall seconds of the
   streaming part (the client's CPU % at that rate), and CPU µs per profile.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import numpy as np

from dynslam.devices.lidar import protocol as P
from dynslam.devices.lidar.client import LdOemClient


def make_stream(profiles: int, points: int) -> bytes:
    rng = np.random.default_rng(0)
    step = 2  # ticks: 0.125 degrees
    frames = []
    for k in range(profiles):
        d = rng.integers(128, 30 * 256, points).astype(np.uint16)
        d[rng.random(points) < 0.05] = 0
        sec = {
            "number": 0,
            "step_ticks": step,
            "t_start_ms": (50 * k) & 0xFFFF,
            "start_ticks": 0,
            "distances": d,
            "t_end_ms": (50 * k + 49) & 0xFFFF,
            "end_ticks": step * (points - 1),
        }
        payload = P.encode_profile([sec], format=P.FORMAT_RANGE, profile_sent=k + 1, profile_count=k + 1)
        frames.append(P.encode_frame(payload))
    return b"".join(frames)


def bench_decoder(profiles: int, points: int, repeat: int) -> dict:
    stream = make_stream(profiles, points)
    chunk = 65536
    pieces = [stream[i : i + chunk] for i in range(0, len(stream), chunk)]
    per_profile = {"decode": [], "decode+parse": [], "decode+parse+scan": []}
    for _ in range(repeat):
        for stage in per_profile:
            dec = P.FrameDecoder()
            n = 0
            t0 = time.process_time()
            for piece in pieces:
                for f in dec.feed(piece):
                    if stage == "decode":
                        n += 1
                        continue
                    prof = P.parse_profile(f.payload)
                    r, a = prof.ranges, prof.angles
                    if stage == "decode+parse+scan":
                        prof.to_scan(range_min=0.5, range_max=250.0)
                    n += r.size > 0 and a.size > 0
            dt = time.process_time() - t0
            assert n == profiles, (stage, n)
            per_profile[stage].append(dt / profiles)
    return {
        "profiles": profiles,
        "points": points,
        "frame_bytes": len(stream) // profiles,
        "repeat": repeat,
        "us_per_profile": {k: statistics.median(v) * 1e6 for k, v in per_profile.items()},
    }


EMULATOR = """
import sys
from dynslam.devices.lidar.emulator import LdOemEmulator
step = 0.125
points = int(sys.argv[2])
e = LdOemEmulator("busy-hall", 0, port=0, motor_hz=int(sys.argv[1]), step_deg=step,
                  sectors=[(0.0, (points - 1) * step)], enforce_limits=False).start()
print(e.port, flush=True)
sys.stdin.read()
e.stop()
print(len(e.sent_counts), flush=True)
"""


def bench_socket(profiles: int, points: int, hz: int) -> dict:
    child = subprocess.Popen(
        [sys.executable, "-c", EMULATOR, str(hz), str(points)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        port = int(child.stdout.readline())
        c = LdOemClient("127.0.0.1", port, reply_timeout=2.0)
        c.connect()
        c.start_streaming()
        it = c.scans()
        first = next(it)  # the stream runs: time from here
        assert len(first) == points, len(first)
        w0, c0 = time.perf_counter(), time.process_time()
        n = 0
        for scan in it:
            n += 1
            if n == profiles:
                break
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        stats = c.stats
        c.close()
    finally:
        child.stdin.close()
        try:
            child.wait(5)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    return {
        "profiles": n,
        "points": points,
        "hz": hz,
        "wall_s": wall,
        "cpu_s": cpu,
        "cpu_percent": 100.0 * cpu / wall,
        "cpu_us_per_profile": cpu / n * 1e6,
        "rate_hz": n / wall,
        "frames_dropped": stats.frames_dropped,
        "garbage_bytes": stats.garbage_bytes,
        "reconnects": stats.reconnects,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", type=int, default=200)
    ap.add_argument("--points", type=int, default=2881)
    ap.add_argument("--hz", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5, help="repeats of the decoder bench (median)")
    ap.add_argument("--no-socket", action="store_true", help="skip the socket bench")
    ap.add_argument("--json", default=None, help="write the figures as JSON to FILE ('-': stdout)")
    args = ap.parse_args(argv)
    out = {"decoder": bench_decoder(args.profiles, args.points, args.repeat)}
    d = out["decoder"]
    print(
        f"decoder: {d['profiles']} profiles x {d['points']} points ({d['frame_bytes']} bytes a frame), "
        f"median of {d['repeat']}:"
    )
    for stage, us in d["us_per_profile"].items():
        print(f"  {stage:<18} {us:8.1f} us/profile  -> {us * args.hz / 1e4:5.2f} % of one core at {args.hz} Hz")
    if not args.no_socket:
        s = out["socket"] = bench_socket(args.profiles, args.points, args.hz)
        print(
            f"socket:  {s['profiles']} profiles x {s['points']} points at {s['rate_hz']:.1f} Hz through "
            f"LdOemClient.scans(): CPU {s['cpu_s']:.3f} s over {s['wall_s']:.2f} s wall = "
            f"{s['cpu_percent']:.2f} % of one core ({s['cpu_us_per_profile']:.0f} us CPU/profile); "
            f"dropped {s['frames_dropped']}, garbage {s['garbage_bytes']}, reconnects {s['reconnects']}"
        )
    if args.json:
        text = json.dumps(out, indent=2)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w") as fh:
                fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
