"""The type stubs of the extension match what it exports (``mypy.stubtest``, a test dependency),
and the package type-checks against them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_core_stubs_match_the_extension() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "dynslam._core"],
        capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "Success" in done.stdout


def test_package_type_checks() -> None:
    # From the repository root, so that pyproject.toml's mypy settings apply.
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "-p", "dynslam"],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "Success" in done.stdout


def test_benchmark_scaffolding_is_not_public() -> None:
    from dynslam import _core

    assert not hasattr(_core, "bench_grid") and not hasattr(_core, "astar_grid")
    assert _core.testing.bench_grid("open", 16, 0).shape == (16, 16)
