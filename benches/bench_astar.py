"""Grid A* from Python: dynslam's A* (through the binding) against a plain-Python heapq A*, on
the same 1000 x 1000 grids and corner-to-corner queries as ``benches/astar.rs``.

    python benches/bench_astar.py            # about 15 s
    python benches/bench_astar.py --json -   # the figures as JSON too

Grids: ``_core.testing.bench_grid(kind, 1000, 1)`` for kind open, cluttered, maze (the generator of
``dynslam_core::nav::testgrid``, which the criterion bench uses too); query (1, 1) -> (998, 998).
Cost model on both sides: 8-connected, orthogonal step 1, diagonal sqrt(2), no corner cutting,
octile heuristic. The peer is A* as a Python user would write it: the grid as a flat list, a
dict of g-costs and parents, a closed set, ``heapq`` entries (f, h, cell) so that ties on f go to
the cell nearer the goal (as dynslam and the ``pathfinding`` crate do). The script exits 1 if the
two costs differ by more than 1e-9 relative.
"""

from __future__ import annotations

import argparse
import gc
import heapq
import json
import math
import statistics
import sys
import time

import numpy as np

from dynslam import _core

SIZE = 1000
SEED = 1
KINDS = ("open", "cluttered", "maze")
SQRT2 = math.sqrt(2.0)


def peer_astar(grid: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> tuple[float, list[tuple[int, int]]] | None:
    """Plain-Python A*: 8-connected, octile heuristic, no corner cutting; (cost, cells) or None."""
    h, w = grid.shape
    blocked = grid.ravel().tolist()
    sx, sy = start
    gx, gy = goal
    s, t = sy * w + sx, gy * w + gx
    if blocked[t]:
        return None
    d2 = SQRT2 - 1.0

    def octile(i: int) -> float:
        dx = abs(i % w - gx)
        dy = abs(i // w - gy)
        return dx + d2 * dy if dx > dy else dy + d2 * dx

    g = {s: 0.0}
    parent = {s: -1}
    closed = set()
    h0 = octile(s)
    heap = [(h0, h0, s)]
    while heap:
        _, _, i = heapq.heappop(heap)
        if i in closed:
            continue
        closed.add(i)
        if i == t:
            cells = []
            while i != -1:
                cells.append((i % w, i // w))
                i = parent[i]
            return g[t], cells[::-1]
        x, y = i % w, i // w
        gi = g[i]
        left = x > 0 and not blocked[i - 1]
        right = x + 1 < w and not blocked[i + 1]
        down = y > 0 and not blocked[i - w]
        up = y + 1 < h and not blocked[i + w]
        moves = []
        if left:
            moves.append((i - 1, 1.0))
        if right:
            moves.append((i + 1, 1.0))
        if down:
            moves.append((i - w, 1.0))
            if left and not blocked[i - w - 1]:
                moves.append((i - w - 1, SQRT2))
            if right and not blocked[i - w + 1]:
                moves.append((i - w + 1, SQRT2))
        if up:
            moves.append((i + w, 1.0))
            if left and not blocked[i + w - 1]:
                moves.append((i + w - 1, SQRT2))
            if right and not blocked[i + w + 1]:
                moves.append((i + w + 1, SQRT2))
        for j, step in moves:
            if j in closed:
                continue
            cand = gi + step
            if cand < g.get(j, math.inf):
                g[j] = cand
                parent[j] = i
                hj = octile(j)
                heapq.heappush(heap, (cand + hj, hj, j))
    return None


def timed(fn, reps: int) -> tuple[list[float], object]:  # noqa: ANN001
    times = []
    result = None
    gc.disable()
    try:
        for _ in range(reps):
            t0 = time.perf_counter()
            result = fn()
            times.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    return times, result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=20, help="timed dynslam queries per grid (after 2 warm-up)")
    ap.add_argument("--peer-reps", type=int, default=3, help="timed peer queries per grid (at least 10 on the open grid)")
    ap.add_argument("--json", help="write the figures as JSON to this file ('-' for stdout)")
    args = ap.parse_args()
    start, goal = (1, 1), (SIZE - 2, SIZE - 2)
    rows = []
    ok = True
    print(f"grids {SIZE}x{SIZE}, seed {SEED}, query {start} -> {goal}")
    print(f"{'grid':<10} {'blocked':>8} {'cost':>12} {'path':>6} {'dynslam ms':>11} {'peer ms':>10} {'peer/dynslam':>13}")
    for kind in KINDS:
        grid = _core.testing.bench_grid(kind, SIZE, SEED)
        for _ in range(2):
            _core.testing.astar_grid(grid, start, goal)
        ours_t, ours = timed(lambda: _core.testing.astar_grid(grid, start, goal), args.reps)
        peer_reps = max(args.peer_reps, 10) if kind == "open" else args.peer_reps
        peer_t, peer = timed(lambda: peer_astar(grid, start, goal), peer_reps)
        assert ours is not None and peer is not None, f"{kind}: no path"
        cost, cells = ours
        peer_cost, peer_cells = peer
        agree = abs(cost - peer_cost) <= 1e-9 * max(cost, 1.0)
        ok &= agree
        med_ours = statistics.median(ours_t) * 1e3
        med_peer = statistics.median(peer_t) * 1e3
        rows.append(
            {
                "grid": kind,
                "blocked": float(grid.mean()),
                "cost": cost,
                "peer_cost": peer_cost,
                "costs_agree": agree,
                "path_cells": len(cells),
                "peer_path_cells": len(peer_cells),
                "dynslam_ms": med_ours,
                "dynslam_reps": len(ours_t),
                "peer_ms": med_peer,
                "peer_reps": len(peer_t),
                "ratio": med_peer / med_ours,
            }
        )
        flag = "" if agree else f"  COST MISMATCH (peer {peer_cost:.9f})"
        print(
            f"{kind:<10} {grid.mean():>8.3f} {cost:>12.6f} {len(cells):>6} {med_ours:>11.3f} {med_peer:>10.1f} "
            f"{med_peer / med_ours:>12.0f}x{flag}"
        )
    print("costs agree (1e-9 relative):", "yes" if ok else "NO")
    if args.json:
        text = json.dumps(rows, indent=2)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w") as f:
                f.write(text + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
