"""SLAM evaluation: Kümmerle relation errors (validated on FR079), the ATE and the file readers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynslam.errors import DynslamError, LogFormatError
from dynslam.eval.slam import (
    FR079_OFFSET,
    RelationErrors,
    absolute_trajectory_error,
    evaluate_files,
    read_poses,
    read_relations,
    relation_errors,
    write_poses,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def shared(name: str) -> Path:
    """A file of the shared real data; the test is skipped when the data is absent."""
    path = DATA / name
    if not path.exists():
        pytest.skip(f"shared data file {path} is absent")
    return path


# --- helpers ----------------------------------------------------------------------------------


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ∘ b for single SE(2) poses."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array(
        [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]], dtype=np.float64
    )


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """inv(a) ∘ b for single SE(2) poses."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    d = math.remainder(b[2] - a[2], 2 * math.pi)
    return np.array([c * dx + s * dy, -s * dx + c * dy, d])


def wiggly_trajectory(n: int = 60, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Stamps 0.25 s apart and poses along a curving, turning path."""
    rng = np.random.default_rng(seed)
    stamps = 0.25 * np.arange(n, dtype=np.float64)
    poses = np.zeros((n, 3))
    for k in range(1, n):
        step = np.array(
            [0.3 + 0.1 * rng.random(), 0.05 * rng.standard_normal(), 0.2 * rng.standard_normal()]
        )
        poses[k] = compose(poses[k - 1], step)
    poses[:, 2] = np.vectorize(lambda a: math.remainder(a, 2 * math.pi))(poses[:, 2])
    return stamps, poses


def true_relations(
    stamps: np.ndarray, poses: np.ndarray, pairs: list[tuple[int, int]]
) -> np.ndarray:
    """Relations rows (t1 t2 dx dy dz roll pitch yaw) exactly consistent with the poses."""
    rows = []
    for i, j in pairs:
        d = between(poses[i], poses[j])
        rows.append([stamps[i], stamps[j], d[0], d[1], 0.0, 0.0, 0.0, d[2]])
    return np.array(rows)


# --- FR079 validation against the figures of shared/data/README.md ---------------------------


@pytest.fixture(scope="module")
def fr079_poses(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A POSES file of the FR079 log's own (GMapping-corrected) laser poses and ipc stamps."""
    from dynslam.io.datasets import open_dataset

    ds = open_dataset(shared("fr079-corrected.log.gz"))
    stamps, poses = [], []
    for scan in ds:
        assert scan.pose is not None
        stamps.append(scan.stamp)
        poses.append(scan.pose)
    path = tmp_path_factory.mktemp("fr079") / "fr079.poses"
    write_poses(path, np.array(stamps), np.array(poses))
    return path


def test_fr079_own_trajectory_reproduces_readme_figures(fr079_poses: Path) -> None:
    relations_path = shared("fr079.relations")
    result = evaluate_files(fr079_poses, relations_path, offset=FR079_OFFSET, tolerance=0.05)
    assert result.matched == 1065
    assert result.matched + result.skipped == 1685
    assert result.translational_mean == pytest.approx(0.058, abs=0.002)
    assert result.translational_std == pytest.approx(0.041, abs=0.002)
    assert result.rotational_mean_deg == pytest.approx(0.70, abs=0.03)
    assert result.rotational_std_deg == pytest.approx(0.65, abs=0.03)
    # Close to the published GMapping figure (0.061 ± 0.044 m), far below scan matching alone.
    assert result.translational_mean < 0.1


def test_fr079_without_offset_matches_nothing(fr079_poses: Path) -> None:
    result = evaluate_files(fr079_poses, shared("fr079.relations"), offset=0.0)
    assert result.matched == 0
    assert result.skipped == 1685
    assert math.isnan(result.translational_mean)
    assert result.to_dict()["translational_mean_m"] is None
    assert "check the offset" in result.format_table()


# --- relation errors --------------------------------------------------------------------------


def test_identity_trajectory_has_zero_error() -> None:
    stamps, poses = wiggly_trajectory()
    pairs = [(k, k + 3) for k in range(0, 50, 2)] + [(5, 40), (40, 5)]
    relations = true_relations(stamps, poses, pairs)
    result = relation_errors(stamps, poses, relations)
    assert result.matched == len(pairs) and result.skipped == 0
    np.testing.assert_allclose(result.translational, 0.0, atol=1e-12)
    np.testing.assert_allclose(result.rotational, 0.0, atol=1e-12)
    assert result.translational_mean == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(result.pose_indices, np.array(pairs))


def test_rigidly_moved_trajectory_has_zero_error() -> None:
    """Relations are relative: moving the whole estimate rigidly changes nothing."""
    stamps, poses = wiggly_trajectory()
    relations = true_relations(stamps, poses, [(k, k + 4) for k in range(50)])
    moved = np.array([compose(np.array([5.0, -3.0, 2.0]), p) for p in poses])
    result = relation_errors(stamps, moved, relations)
    np.testing.assert_allclose(result.translational, 0.0, atol=1e-9)
    np.testing.assert_allclose(result.rotational, 0.0, atol=1e-9)


def test_constant_relation_offset_gives_expected_errors() -> None:
    """Every true motion is the estimated one followed by a known (0.03, -0.04, 2°) motion."""
    stamps, poses = wiggly_trajectory()
    pairs = [(k, k + 2) for k in range(55)]
    bias = np.array([0.03, -0.04, math.radians(2.0)])
    relations = true_relations(stamps, poses, pairs)
    for row in relations:
        true = compose(row[[2, 3, 7]], bias)
        row[[2, 3, 7]] = true
    result = relation_errors(stamps, poses, relations)
    # e = inv(δ*) ∘ δ = inv(bias): translation norm |bias_xy|, rotation |bias_θ|.
    np.testing.assert_allclose(result.translational, 0.05, atol=1e-12)
    np.testing.assert_allclose(result.rotational, math.radians(2.0), atol=1e-12)
    assert result.translational_std == pytest.approx(0.0, abs=1e-12)
    assert result.rotational_mean_deg == pytest.approx(2.0)
    assert result.translational_squared_mean == pytest.approx(0.0025)
    assert result.rotational_squared_mean_deg2 == pytest.approx(4.0)


def test_rotational_error_wraps() -> None:
    stamps = np.array([0.0, 1.0])
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi - 0.01]])
    relations = np.array([[0.0, 1.0, 1.0, 0.0, 0, 0, 0, -math.pi + 0.01]])
    result = relation_errors(stamps, poses, relations)
    assert result.rotational[0] == pytest.approx(0.02, abs=1e-12)


def test_heading_error_at_t1_shows_as_translation() -> None:
    """A pose at t1 turned by α turns the estimated motion (length L) by α: error 2L sin(α/2)."""
    stamps = np.array([0.0, 1.0])
    alpha = math.radians(10.0)
    poses = np.array([[0.0, 0.0, alpha], [1.0, 0.0, alpha]])
    relations = np.array([[0.0, 1.0, 1.0, 0.0, 0, 0, 0, 0.0]])
    result = relation_errors(stamps, poses, relations)
    assert result.translational[0] == pytest.approx(2 * math.sin(alpha / 2))
    assert result.rotational[0] == pytest.approx(0.0, abs=1e-12)


def test_offset_and_tolerance_matching() -> None:
    stamps = np.array([0.0, 0.1, 0.2, 0.3])
    poses = np.column_stack((stamps, np.zeros(4), np.zeros(4)))
    offset = 100.0
    relations = np.array(
        [
            [100.0, 100.2, 0.2, 0, 0, 0, 0, 0],  # exact
            [100.05, 100.24, 0.2, 0, 0, 0, 0, 0],  # 0.05 off (boundary) and 0.04 off: matched
            [100.0, 100.36, 0.3, 0, 0, 0, 0, 0],  # 0.06 past the last pose: skipped
            [99.9, 100.1, 0.1, 0, 0, 0, 0, 0],  # before the first pose: skipped
        ]
    )
    result = relation_errors(stamps, poses, relations, offset=offset, tolerance=0.05)
    assert (result.matched, result.skipped) == (2, 2)
    np.testing.assert_array_equal(result.relation_rows, [0, 1])
    np.testing.assert_array_equal(result.pose_indices, [[0, 2], [0, 2]])
    np.testing.assert_allclose(result.translational, 0.0, atol=1e-12)
    wider = relation_errors(stamps, poses, relations, offset=offset, tolerance=0.11)
    assert (wider.matched, wider.skipped) == (4, 0)


def test_empty_inputs() -> None:
    stamps, poses = wiggly_trajectory(5)
    result = relation_errors(stamps, poses, np.zeros((0, 8)))
    assert (result.matched, result.skipped) == (0, 0)
    one = true_relations(stamps, poses, [(0, 1)])
    result = relation_errors(np.zeros(0), np.zeros((0, 3)), one)
    assert (result.matched, result.skipped) == (0, 1)
    json.dumps(result.to_dict(), allow_nan=False)


def test_bad_arrays_raise() -> None:
    stamps, poses = wiggly_trajectory(5)
    relations = true_relations(stamps, poses, [(0, 1)])
    with pytest.raises(DynslamError, match="must be"):
        relation_errors(stamps, poses[:, :2], relations)
    with pytest.raises(DynslamError, match="non-decreasing"):
        relation_errors(stamps[::-1], poses, relations)
    with pytest.raises(DynslamError, match=r"\(m, 8\)"):
        relation_errors(stamps, poses, relations[:, :7])
    with pytest.raises(DynslamError, match="tolerance"):
        relation_errors(stamps, poses, relations, tolerance=-1.0)


def test_summary_output() -> None:
    stamps, poses = wiggly_trajectory()
    relations = true_relations(stamps, poses, [(k, k + 1) for k in range(10)])
    relations[:, 2] += 0.1
    result = relation_errors(stamps, poses, relations)
    assert isinstance(result, RelationErrors)
    d = result.to_dict()
    assert d["matched"] == 10 and d["skipped"] == 0
    assert d["translational_mean_m"] == pytest.approx(0.1)
    json.dumps(d, allow_nan=False)
    table = result.format_table()
    assert "0.100 ± 0.000" in table and "10 (skipped 0)" in table


# --- absolute trajectory error ----------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(
    x=st.floats(-50, 50),
    y=st.floats(-50, 50),
    theta=st.floats(-math.pi, math.pi),
    align=st.sampled_from(["first", "se2"]),
)
def test_ate_alignment_recovers_rigid_transform(
    x: float, y: float, theta: float, align: str
) -> None:
    _stamps, truth = wiggly_trajectory(40, seed=3)
    transform = np.array([x, y, theta])
    est = np.array([compose(transform, p) for p in truth])
    ate = absolute_trajectory_error(est, truth, align=align)  # type: ignore[arg-type]
    assert ate.rmse == pytest.approx(0.0, abs=1e-9)
    assert ate.max == pytest.approx(0.0, abs=1e-9)
    assert ate.rotational_rmse_deg == pytest.approx(0.0, abs=1e-7)
    # The alignment is the inverse of the transform applied to the truth.
    back = compose(ate.transform, transform)
    assert back[0] == pytest.approx(0.0, abs=1e-9)
    assert back[1] == pytest.approx(0.0, abs=1e-9)
    assert math.remainder(back[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_ate_known_errors() -> None:
    truth = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    est = truth.copy()
    est[2, 1] = 0.4
    first = absolute_trajectory_error(est, truth, align="first")
    np.testing.assert_allclose(first.translational, [0, 0, 0.4, 0], atol=1e-12)
    assert first.rmse == pytest.approx(0.2)
    assert first.mean == pytest.approx(0.1)
    assert first.max == pytest.approx(0.4)
    # The least-squares fit spreads the error over the poses: never worse in the RMSE sense.
    fit = absolute_trajectory_error(est, truth, align="se2")
    assert fit.rmse < first.rmse
    # A constant shift of every pose: the fit removes it, first-pose alignment removes it too.
    shifted = truth + np.array([0.5, -0.2, 0.0])
    fit_shifted = absolute_trajectory_error(shifted, truth, align="se2")
    assert fit_shifted.rmse == pytest.approx(0.0, abs=1e-12)


def test_ate_degenerate_and_bad_input() -> None:
    one = np.array([[1.0, 2.0, 0.3]])
    ate = absolute_trajectory_error(one + 1.0, one, align="se2")
    assert ate.rmse == pytest.approx(0.0, abs=1e-12)
    still = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert absolute_trajectory_error(still, still, align="se2").rmse == pytest.approx(0.0)
    json.dumps(ate.to_dict(), allow_nan=False)
    assert "ATE rmse" in ate.format_table()
    with pytest.raises(DynslamError, match="must both be"):
        absolute_trajectory_error(one, np.zeros((2, 3)))
    with pytest.raises(DynslamError, match="must both be"):
        absolute_trajectory_error(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(DynslamError, match="align"):
        absolute_trajectory_error(one, one, align="sim3")  # type: ignore[arg-type]
    with pytest.raises(DynslamError, match="finite"):
        absolute_trajectory_error(one * np.nan, one)


# --- files ------------------------------------------------------------------------------------


def test_poses_round_trip(tmp_path: Path) -> None:
    stamps, poses = wiggly_trajectory(20)
    path = tmp_path / "p.poses"
    write_poses(path, stamps, poses)
    got_stamps, got_poses = read_poses(path)
    np.testing.assert_array_equal(got_stamps, stamps)
    np.testing.assert_array_equal(got_poses, poses)


def test_read_poses_comments_blanks_and_equal_stamps(tmp_path: Path) -> None:
    path = tmp_path / "p.poses"
    path.write_text(
        "# stamp x y theta\n\n1.0 0 0 0\n  \n1.0 1 2 3  # same stamp\n2.5 -1 1e-3 0.5\n"
    )
    stamps, poses = read_poses(path)
    np.testing.assert_array_equal(stamps, [1.0, 1.0, 2.5])
    np.testing.assert_array_equal(poses[1], [1.0, 2.0, 3.0])
    empty = tmp_path / "empty.poses"
    empty.write_text("# nothing\n")
    stamps, poses = read_poses(empty)
    assert stamps.shape == (0,) and poses.shape == (0, 3)


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("1 0 0 0\n1 2 3\n", 2, "expected 4 fields"),
        ("# c\n1 0 0 0 5\n", 2, "found 5"),
        ("1 0 0 0\n\n2 0 x 0\n", 3, "y: not a number: 'x'"),
        ("1 0 0 nan\n", 1, "theta: not finite"),
        ("inf 0 0 0\n", 1, "stamp: not finite"),
        ("1 0 0 0\n2 0 0 0\n# c\n1.5 0 0 0\n", 4, "non-decreasing"),
    ],
)
def test_read_poses_errors_name_file_and_line(
    tmp_path: Path, text: str, line: int, message: str
) -> None:
    path = tmp_path / "bad.poses"
    path.write_text(text)
    with pytest.raises(LogFormatError, match=rf"^{path}:{line}: .*{message}") as info:
        read_poses(path)
    assert info.value.line == line and info.value.path == str(path)


def test_read_poses_not_utf8_and_missing(tmp_path: Path) -> None:
    path = tmp_path / "bin.poses"
    path.write_bytes(b"1 0 0 0\n\xff\xfe 0 0 0\n")
    with pytest.raises(LogFormatError, match=rf"^{path}:2: not UTF-8"):
        read_poses(path)
    with pytest.raises(DynslamError, match="cannot read"):
        read_poses(tmp_path / "absent.poses")


def test_read_relations(tmp_path: Path) -> None:
    path = tmp_path / "r.relations"
    path.write_text(
        "# t1 t2 dx dy dz roll pitch yaw\n1 2 0.5 0.1 0 0 0 0.2\n\n0.5 3 1 1 0 0 0 -0.1\n"
    )
    relations = read_relations(path)
    assert relations.shape == (2, 8)
    np.testing.assert_array_equal(relations[1], [0.5, 3, 1, 1, 0, 0, 0, -0.1])
    path.write_text("1 2 0.5 0.1 0 0 0 0.2\n1 2 0.5 0.1 0 0 0\n")
    with pytest.raises(LogFormatError, match=rf"^{path}:2: expected 8 fields"):
        read_relations(path)
    path.write_text("1 2 0.5 0.1 0 0 0 yaw\n")
    with pytest.raises(LogFormatError, match=rf"^{path}:1: yaw: not a number"):
        read_relations(path)


def test_read_shared_relations() -> None:
    relations = read_relations(shared("fr079.relations"))
    assert relations.shape == (1685, 8)
    np.testing.assert_array_equal(relations[:, [4, 5, 6]], 0.0)
