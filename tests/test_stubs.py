"""The type stubs of the extension match what it exports (``mypy.stubtest``, a test dependency)."""

from __future__ import annotations

import subprocess
import sys


def test_core_stubs_match_the_extension() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "dynslam._core"],
        capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "Success" in done.stdout


def test_benchmark_scaffolding_is_not_public() -> None:
    from dynslam import _core

    assert not hasattr(_core, "bench_grid") and not hasattr(_core, "astar_grid")
    assert _core.testing.bench_grid("open", 16, 0).shape == (16, 16)
