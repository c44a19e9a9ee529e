"""SLAM honest when it fails, and maps bounded in size (issue 15, section 3).

The built-in ``open-field-follow`` scenario is a degenerate recording: a narrow (86°), short
(5.6 m) lidar crossing an open field 1.2 m behind a walker, without odometry. Measured (seed 1,
``--no-log-poses``): trusting every match, steps of up to 2.32 m between scans at 10 Hz (11 over
0.5 m); with the match-quality check no step beyond the speed limit and 999 of 1000 scans flagged
(981 unmatched, 18 under-constrained). The simulated busy hall, 360° with walls in view, raises
no warning.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dynslam.cli import main
from dynslam.errors import DynslamError
from dynslam.io.datasets import Scan, open_dataset
from dynslam.perception.occupancy import DEFAULT_MAX_MAP_CELLS, build_map, check_map_size, map_extent
from dynslam.perception.slam import Slam

#: The settings before the check: every match trusted, no speed limits (and no keyframe reuse,
#: which came later).
TRUSTING = {"min_constraint": 0.0, "max_speed": 1e4, "max_turn_rate": 1e6, "fallback_decay": 1e6, "reuse_keyframes": False}


@pytest.fixture(scope="module")
def field_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("field")
    assert main(["sim", "open-field-follow", "--out", str(out), "--seed", "1", "--quiet"]) == 0
    return out / "open-field-follow.clf"


def _steps(slam: Slam) -> np.ndarray:
    _stamps, poses = slam.trajectory_arrays()
    assert np.all(np.isfinite(poses))
    return np.hypot(*np.diff(poses[:, :2], axis=0).T)


def _run(log: Path, **config: float | bool) -> Slam:
    slam = Slam(config)
    for scan in open_dataset(log, use_poses=False):
        slam.update(scan)
        q = slam.last_update
        assert set(q) >= {"points", "inliers", "constraint", "weakest", "reach", "fallback"}
        assert all(0.0 <= c <= 1.0 for c in q["constraint"]) and 0.0 <= q["weakest"] <= 1.0
        assert q["fallback"] == (q["under_constrained"] or q["jump"] or q["unmatched"])
    slam.finish()
    return slam


def test_open_field_path_ran_away_before_and_stays_within_the_limits_now(field_log: Path) -> None:
    before = _run(field_log, **TRUSTING)
    steps = _steps(before)
    assert steps.max() > 1.0 and np.count_nonzero(steps > 0.5) >= 3, steps.max()
    assert before.warnings["under_constrained"] == 0 and before.warnings["jumps"] == 0

    now = _run(field_log)
    steps = _steps(now)
    config = now.config
    # 10 Hz: at most max_speed / 10 plus the slack between scans.
    assert steps.max() <= config["max_speed"] * 0.1 + config["jump_slack_translation"] + 1e-9
    w = now.warnings
    assert w["under_constrained"] > 0 and w["total"] > 900, w
    assert w["total"] == w["unmatched"] + w["jumps"] + w["under_constrained"]


def test_slam_command_counts_the_warnings_and_says_so(
    field_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "poses.txt"
    assert main(["slam", str(field_log), "--out", str(out), "--no-log-poses", "--quiet"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    w = summary["match_warnings"]
    assert w["total"] > 900 and w["under_constrained"] > 0, w
    assert "could not be matched reliably" in captured.err and "dynslam: warning:" in captured.err


def test_good_simulated_log_raises_no_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "busy-hall", "--out", str(tmp_path), "--quiet"]) == 0
    out = tmp_path / "poses.txt"
    assert main(["slam", str(tmp_path / "busy-hall.clf"), "--out", str(out), "--no-log-poses", "--quiet"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["match_warnings"]["total"] <= 1, summary
    assert "matched reliably" not in captured.err


def test_map_over_the_cell_limit_is_refused_before_anything_is_written(
    field_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, prefix = tmp_path / "poses.txt", tmp_path / "maps" / "field"
    status = main([
        "slam", str(field_log), "--out", str(out), "--no-log-poses", "--quiet",
        "--map", str(prefix), "--max-map-cells", "1000",
    ])
    err = capsys.readouterr().err
    assert status == 2
    assert "--max-map-cells" in err and "more than the limit of 1,000" in err, err
    assert not out.exists() and not list(tmp_path.glob("maps/field*"))
    assert main(["slam", str(field_log), "--out", str(out), "--max-map-cells", "0", "--quiet"]) == 2


def test_map_extent_holds_every_return_and_the_limit_is_checked_first() -> None:
    assert map_extent([], []) is None
    # A hand-made scan: a return 4 m ahead and a beam without return to the left.
    angles = np.array([0.0, np.pi / 2])
    scan = Scan(
        index=0, stamp=0.0, ranges=np.array([4.0, 30.0]), angles=angles,
        range_min=0.1, range_max=30.0,
    )
    pose = np.array([1.0, 2.0, 0.0])
    x0, y0, x1, y1 = map_extent([scan], [pose])
    # The return at (5, 2); the no-return beam cleared 5 m up to (1, 7).
    assert (x0, y0) == pytest.approx((1.0, 2.0)) and (x1, y1) == pytest.approx((5.0, 7.0))
    assert check_map_size([scan], [pose], 0.05, 10_000) is not None
    with pytest.raises(DynslamError, match="more than the limit of 100"):
        check_map_size([scan], [pose], 0.05, 100)
    with pytest.raises(DynslamError, match="more than the limit"):
        build_map([scan], [pose], max_cells=100, remove_dynamic=False)
    grid, _ = build_map([scan], [pose], max_cells=DEFAULT_MAX_MAP_CELLS, remove_dynamic=False)
    assert grid.shape[0] * grid.shape[1] > 0
