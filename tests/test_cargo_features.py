"""`cargo test -p dynslam-core --release` reuses the wheel's build only while every crate the two
share is built with the same features (see crates/workspace-hack/Cargo.toml): compare them."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINE = re.compile(r"(\S+ v\S+)(?: \([^)]*\))*? \[(.*)\]$")


def _features(package: str, edges: str) -> dict[str, set[str]]:
    out = subprocess.run(
        ["cargo", "tree", "--offline", "--locked", "-p", package, "-e", edges, "-f", "{p} [{f}]",
         "--prefix", "none", "--no-dedupe"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    if out.returncode != 0:
        pytest.skip(f"cargo tree could not run offline: {out.stderr.strip()[:200]}")
    found: dict[str, set[str]] = {}
    for line in out.stdout.splitlines():
        m = LINE.match(line.strip())
        if m:
            found.setdefault(m.group(1), set()).add(m.group(2))
    return found


def test_parse_reads_packages_and_features() -> None:
    m = LINE.match("syn v3.0.10 (proc-macro) [clone-impls,full]")
    assert m and m.group(1) == "syn v3.0.10" and m.group(2) == "clone-impls,full"
    m = LINE.match("dynslam-core v0.1.0 (/x/crates/dynslam-core) []")
    assert m and m.group(1) == "dynslam-core v0.1.0" and m.group(2) == ""


@pytest.mark.skipif(shutil.which("cargo") is None or not (ROOT / "Cargo.lock").exists(), reason="needs cargo and the sources")
def test_core_tests_build_shared_crates_with_the_wheels_features() -> None:
    wheel = _features("dynslam-py", "normal,build")
    tests = _features("dynslam-core", "normal,build,dev")
    assert "nalgebra v0.34.2" in wheel or any(k.startswith("nalgebra ") for k in wheel)
    differing = {k: (wheel[k], tests[k]) for k in set(wheel) & set(tests) if wheel[k] != tests[k]}
    assert not differing, f"features differ (add them to crates/workspace-hack): {differing}"
    # Only the test-only crates are new: proptest and what it needs, and the feature crate.
    extra = {k.split()[0] for k in set(tests) - set(wheel)}
    assert "proptest" in extra and "criterion" not in extra and "pathfinding" not in extra
    assert len(extra) <= 12, sorted(extra)
