"""The benchmarks' scaffolding (``dynslam._core.testing``): not part of the public API."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["astar_grid", "bench_grid"]

def astar_grid(
    blocked: npt.NDArray[np.uint8], start: tuple[int, int], goal: tuple[int, int]
) -> tuple[float, npt.NDArray[np.int64]] | None:
    """A* on a binary grid (non-zero blocked), GIL released: (cost, cells (n, 2) of (ix, iy))."""

def bench_grid(kind: str, size: int, seed: int) -> npt.NDArray[np.uint8]:
    """The benchmark grid "open", "cluttered" or "maze" (1 blocked), as benches/astar.rs uses."""
