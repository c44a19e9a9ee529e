"""Scoring a SLAM trajectory: relative-motion errors (Kümmerle et al. 2009) and the absolute error.

**Relation errors** follow Kümmerle et al., "On measuring the accuracy of SLAM algorithms"
(Autonomous Robots 27, 2009). A *relation* is a ground-truth motion ``δ*`` from time ``t1`` to
time ``t2``, expressed in the robot's frame at ``t1``. For each relation the estimated motion is

    δ = P(t1)⁻¹ ∘ P(t2)                      (SE(2), P the estimated pose at that time)

and its error is ``e = δ ⊖ δ* = δ*⁻¹ ∘ δ``, the estimated motion seen from the true one.
The translational error is ``|(e_x, e_y)|`` (metres; equal to ``|t - t*|``, the distance between the
two motions' translations) and the rotational error ``|wrap(e_θ)| = |wrap(θ - θ*)|`` (radians,
reported in degrees). The paper reports the mean and standard deviation of both, and also of their
squares; :class:`RelationErrors` has all of them.

Relation times may use another clock than the poses: ``offset`` is subtracted from both relation
times (1211.46 s for FR079, see ``shared/data/README.md``), and each time is matched to the pose
whose stamp is nearest, if that is within ``tolerance`` (0.05 s). A relation whose two times do not
both match is skipped and counted, not an error. Only the planar part of a relation is used
(``dx dy yaw``; ``dz roll pitch`` are ignored).

**Absolute trajectory error** (:func:`absolute_trajectory_error`) compares an estimate with a
ground truth known pose by pose (a simulated run): the estimate is aligned to the truth, either by
its first pose or by the least-squares rigid (SE(2)) fit of the positions (Horn / Umeyama without
scale), and the position errors that remain are summarised.

File formats:

- POSES: one line a scan, ``stamp x y theta`` (what ``dynslam slam`` writes); stamps in seconds
  and non-decreasing. ``#`` starts a comment; blank lines are allowed.
- RELATIONS: one line a relation, ``t1 t2 dx dy dz roll pitch yaw`` (the Freiburg ``.relations``
  format); same comment rules.

A malformed line raises :class:`~dynslam.errors.LogFormatError` whose message starts with
``path:line:``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from os import PathLike
from typing import Any, Literal

import numpy as np

from dynslam.errors import DynslamError, LogFormatError
from dynslam.geometry import between, compose, rotate, wrap

__all__ = [
    "ATE",
    "DEFAULT_TOLERANCE",
    "FR079_OFFSET",
    "RelationErrors",
    "absolute_trajectory_error",
    "check_trajectory",
    "evaluate_files",
    "read_poses",
    "read_relations",
    "relation_errors",
    "write_poses",
]

#: Default half-width (seconds) of the window in which a relation time finds its pose.
DEFAULT_TOLERANCE = 0.05
#: Seconds to subtract from FR079's relation times to reach the log's clock (shared/data/README.md).
FR079_OFFSET = 1211.46

# Slack on the tolerance comparison, so that a time printed as exactly ``tolerance`` away (the
# logs print 0.1 s resolution) is not lost to binary rounding of the subtraction.
_TOLERANCE_SLACK = 1e-9

_POSE_FIELDS = ("stamp", "x", "y", "theta")
_RELATION_FIELDS = ("t1", "t2", "dx", "dy", "dz", "roll", "pitch", "yaw")


# --------------------------------------------------------------------------------------------
# Files


def _read_table(
    path: str | PathLike[str], names: tuple[str, ...]
) -> tuple[np.ndarray, list[int]]:
    """The rows of a whitespace-separated numeric file, with the 1-based line of each row.

    Every value must be a finite number and every row must have ``len(names)`` fields.
    """
    source = str(path)
    rows: list[list[float]] = []
    lines: list[int] = []
    try:
        stream = open(path, "rb")  # binary, so that a line that is not UTF-8 has its number
    except OSError as error:
        raise DynslamError(f"{source}: cannot read: {error.strerror or error}") from error
    with stream:
        for number, raw in enumerate(stream, start=1):
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as error:
                raise LogFormatError(source, number, f"not UTF-8 text ({error.reason})") from None
            text = text.split("#", 1)[0].strip()
            if not text:
                continue
            parts = text.split()
            if len(parts) != len(names):
                raise LogFormatError(
                    source,
                    number,
                    f"expected {len(names)} fields ({' '.join(names)}), found {len(parts)}",
                )
            row = []
            for name, part in zip(names, parts):
                try:
                    value = float(part)
                except ValueError:
                    raise LogFormatError(
                        source, number, f"{name}: not a number: {part!r}"
                    ) from None
                if not math.isfinite(value):
                    raise LogFormatError(source, number, f"{name}: not finite: {part!r}")
                row.append(value)
            rows.append(row)
            lines.append(number)
    table = np.array(rows, dtype=np.float64).reshape(len(rows), len(names))
    return table, lines


def read_poses(path: str | PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read a POSES file: ``(stamps (n,), poses (n, 3))`` with poses ``[x, y, theta]``.

    Stamps must be non-decreasing (equal stamps are allowed). Raises
    :class:`~dynslam.errors.LogFormatError` (``path:line: ...``) on a wrong field count, a value
    that is not a number or not finite, or a stamp earlier than the one before it; and
    :class:`~dynslam.errors.DynslamError` when the file cannot be read. An empty file holds zero
    poses.
    """
    table, lines = _read_table(path, _POSE_FIELDS)
    stamps = np.ascontiguousarray(table[:, 0])
    back = np.flatnonzero(np.diff(stamps) < 0.0)
    if back.size:
        k = int(back[0]) + 1
        raise LogFormatError(
            str(path),
            lines[k],
            f"stamp {stamps[k]!r} is earlier than the previous one ({stamps[k - 1]!r}, "
            f"line {lines[k - 1]}); stamps must be non-decreasing",
        )
    return stamps, np.ascontiguousarray(table[:, 1:4])


def write_poses(path: str | PathLike[str], stamps: np.ndarray, poses: np.ndarray) -> None:
    """Write a POSES file :func:`read_poses` reads back exactly (numbers as ``repr``).

    ``stamps`` (n,) must be finite and non-decreasing and ``poses`` (n, 3) finite, else
    :class:`~dynslam.errors.DynslamError`; nothing is written then.
    """
    stamps, poses = check_trajectory(stamps, poses)
    lines = ["# stamp x y theta\n"]
    lines += [
        f"{s!r} {x!r} {y!r} {t!r}\n"
        for s, (x, y, t) in zip(stamps.tolist(), poses.tolist())
    ]
    with open(path, "w", encoding="utf-8") as stream:
        stream.writelines(lines)


def read_relations(path: str | PathLike[str]) -> np.ndarray:
    """Read a RELATIONS file: an (m, 8) array of ``t1 t2 dx dy dz roll pitch yaw`` rows.

    Raises :class:`~dynslam.errors.LogFormatError` (``path:line: ...``) on a wrong field count or a
    value that is not a finite number. Rows keep the file's order (relations are not sorted).
    """
    table, _lines = _read_table(path, _RELATION_FIELDS)
    return table


def check_trajectory(stamps: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``stamps`` (n,) and ``poses`` (n, 3) as float arrays, finite, stamps non-decreasing; else
    :class:`DynslamError`."""
    stamps = np.asarray(stamps, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if stamps.ndim != 1 or poses.shape != (stamps.size, 3):
        raise DynslamError(
            f"stamps {stamps.shape} and poses {poses.shape} must be (n,) and (n, 3)"
        )
    if not (np.all(np.isfinite(stamps)) and np.all(np.isfinite(poses))):
        raise DynslamError("stamps and poses must be finite")
    if np.any(np.diff(stamps) < 0.0):
        raise DynslamError("stamps must be non-decreasing")
    return stamps, poses


# --------------------------------------------------------------------------------------------
# Relation errors


def _stats(values: np.ndarray) -> tuple[float, float]:
    """Mean and (population) standard deviation; NaN for no values."""
    if values.size == 0:
        return math.nan, math.nan
    return float(np.mean(values)), float(np.std(values))


def _json_number(value: float) -> float | None:
    return None if math.isnan(value) else value


@dataclass
class RelationErrors:
    """The per-relation errors of one trajectory, and their summary.

    Means and standard deviations are NaN when no relation matched (``to_dict`` gives None for
    them then). Standard deviations are population ones (``ddof=0``).
    """

    #: Translational error of each matched relation, metres (k,).
    translational: np.ndarray
    #: Rotational error of each matched relation, radians in [0, pi] (k,).
    rotational: np.ndarray
    #: Relations whose two times both found a pose.
    matched: int
    #: Relations skipped because a time found no pose within the tolerance.
    skipped: int
    #: Row of each matched relation in the relations array (k,).
    relation_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    #: Pose indices [i, j] that each matched relation's t1 and t2 found (k, 2).
    pose_indices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.intp))
    #: The offset and tolerance used, seconds.
    offset: float = 0.0
    tolerance: float = DEFAULT_TOLERANCE

    @property
    def translational_mean(self) -> float:
        """Mean translational error, metres."""
        return _stats(self.translational)[0]

    @property
    def translational_std(self) -> float:
        """Standard deviation of the translational error, metres."""
        return _stats(self.translational)[1]

    @property
    def rotational_mean(self) -> float:
        """Mean rotational error, radians."""
        return _stats(self.rotational)[0]

    @property
    def rotational_std(self) -> float:
        """Standard deviation of the rotational error, radians."""
        return _stats(self.rotational)[1]

    @property
    def rotational_mean_deg(self) -> float:
        """Mean rotational error, degrees."""
        return math.degrees(self.rotational_mean)

    @property
    def rotational_std_deg(self) -> float:
        """Standard deviation of the rotational error, degrees."""
        return math.degrees(self.rotational_std)

    @property
    def translational_squared_mean(self) -> float:
        """Mean squared translational error, m² (the paper's "squared error")."""
        return _stats(self.translational**2)[0]

    @property
    def translational_squared_std(self) -> float:
        """Standard deviation of the squared translational error, m²."""
        return _stats(self.translational**2)[1]

    @property
    def rotational_squared_mean_deg2(self) -> float:
        """Mean squared rotational error, deg²."""
        return _stats(np.degrees(self.rotational) ** 2)[0]

    @property
    def rotational_squared_std_deg2(self) -> float:
        """Standard deviation of the squared rotational error, deg²."""
        return _stats(np.degrees(self.rotational) ** 2)[1]

    def to_dict(self) -> dict[str, Any]:
        """The summary as JSON-ready plain values (no arrays; None where undefined)."""
        figures = {
            "translational_mean_m": self.translational_mean,
            "translational_std_m": self.translational_std,
            "rotational_mean_deg": self.rotational_mean_deg,
            "rotational_std_deg": self.rotational_std_deg,
            "translational_squared_mean_m2": self.translational_squared_mean,
            "translational_squared_std_m2": self.translational_squared_std,
            "rotational_squared_mean_deg2": self.rotational_squared_mean_deg2,
            "rotational_squared_std_deg2": self.rotational_squared_std_deg2,
            "translational_max_m": (
                float(np.max(self.translational)) if self.translational.size else math.nan
            ),
            "rotational_max_deg": (
                math.degrees(float(np.max(self.rotational))) if self.rotational.size else math.nan
            ),
        }
        return {
            "matched": self.matched,
            "skipped": self.skipped,
            "offset_s": self.offset,
            "tolerance_s": self.tolerance,
            **{key: _json_number(value) for key, value in figures.items()},
        }

    def format_table(self) -> str:
        """A small human-readable table of the summary."""

        def cell(mean: float, std: float, digits: int) -> str:
            if math.isnan(mean):
                return "n/a"
            return f"{mean:.{digits}f} ± {std:.{digits}f}"

        rows = [
            ("relations matched", f"{self.matched} (skipped {self.skipped})"),
            ("translational error [m]", cell(self.translational_mean, self.translational_std, 3)),
            ("rotational error [deg]", cell(self.rotational_mean_deg, self.rotational_std_deg, 2)),
            (
                "squared transl. error [m²]",
                cell(self.translational_squared_mean, self.translational_squared_std, 4),
            ),
            (
                "squared rot. error [deg²]",
                cell(self.rotational_squared_mean_deg2, self.rotational_squared_std_deg2, 2),
            ),
        ]
        width = max(len(name) for name, _ in rows)
        text = "\n".join(f"{name:<{width}}  {value}" for name, value in rows)
        if self.matched == 0:
            text += (
                f"\nno relation matched a pose within ±{self.tolerance} s after subtracting "
                f"{self.offset} s: check the offset and the tolerance"
            )
        return text


def _nearest(
    stamps: np.ndarray, times: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """For each time, the index of the nearest stamp (the earlier on a tie) and whether it is
    within ``tolerance``. ``stamps`` must be sorted and non-empty."""
    n = stamps.size
    right = np.clip(np.searchsorted(stamps, times, side="left"), 0, n - 1)
    left = np.clip(right - 1, 0, n - 1)
    # With duplicate stamps, searchsorted(side="left") already gives the first of equal ones.
    take_left = np.abs(stamps[left] - times) <= np.abs(stamps[right] - times)
    index = np.where(take_left, left, right)
    ok = np.abs(stamps[index] - times) <= tolerance + _TOLERANCE_SLACK
    return index, ok


def relation_errors(
    stamps: np.ndarray,
    poses: np.ndarray,
    relations: np.ndarray,
    offset: float = 0.0,
    tolerance: float = DEFAULT_TOLERANCE,
) -> RelationErrors:
    """The Kümmerle relation errors of the trajectory ``(stamps (n,), poses (n, 3))``.

    ``relations`` is an (m, 8) array as :func:`read_relations` returns (only columns t1, t2, dx,
    dy and yaw are used). ``offset`` seconds are subtracted from both relation times before each
    is matched to the pose with the nearest stamp, within ``tolerance`` seconds; relations that do
    not match at both ends are counted in ``skipped``. Raises
    :class:`~dynslam.errors.DynslamError` on malformed arrays (wrong shapes, non-finite values,
    stamps that decrease) or a negative or non-finite tolerance or offset.
    """
    stamps, poses = check_trajectory(stamps, poses)
    relations = np.asarray(relations, dtype=np.float64)
    if relations.ndim != 2 or relations.shape[1] != len(_RELATION_FIELDS):
        if relations.size == 0:
            relations = relations.reshape(0, len(_RELATION_FIELDS))
        else:
            raise DynslamError(f"relations {relations.shape} must be (m, 8)")
    if not np.all(np.isfinite(relations)):
        raise DynslamError("relations must be finite")
    if not (math.isfinite(offset) and math.isfinite(tolerance)) or tolerance < 0.0:
        raise DynslamError(
            f"offset ({offset}) must be finite and tolerance ({tolerance}) finite and >= 0"
        )

    m = relations.shape[0]
    empty = np.zeros(0, dtype=np.float64)
    if m == 0 or stamps.size == 0:
        return RelationErrors(empty, empty.copy(), 0, m, offset=offset, tolerance=tolerance)

    i, ok_i = _nearest(stamps, relations[:, 0] - offset, tolerance)
    j, ok_j = _nearest(stamps, relations[:, 1] - offset, tolerance)
    ok = ok_i & ok_j
    rows = np.flatnonzero(ok)
    i, j = i[rows], j[rows]

    estimated = between(poses[i], poses[j])
    truth = relations[rows][:, [2, 3, 7]]
    # e = inv(δ*) ∘ δ: its translation is R(θ*)ᵀ (t - t*), whose norm is |t - t*|.
    error = between(truth, estimated)
    translational = np.hypot(error[:, 0], error[:, 1])
    rotational = np.abs(wrap(error[:, 2]))
    return RelationErrors(
        translational=translational,
        rotational=rotational,
        matched=int(rows.size),
        skipped=int(m - rows.size),
        relation_rows=rows,
        pose_indices=np.column_stack((i, j)).astype(np.intp),
        offset=float(offset),
        tolerance=float(tolerance),
    )


def evaluate_files(
    poses_path: str | PathLike[str],
    relations_path: str | PathLike[str],
    offset: float = 0.0,
    tolerance: float = DEFAULT_TOLERANCE,
) -> RelationErrors:
    """:func:`relation_errors` of a POSES file against a RELATIONS file (the CLI's work)."""
    stamps, poses = read_poses(poses_path)
    relations = read_relations(relations_path)
    return relation_errors(stamps, poses, relations, offset=offset, tolerance=tolerance)


# --------------------------------------------------------------------------------------------
# Absolute trajectory error


@dataclass
class ATE:
    """Absolute trajectory error after alignment."""

    #: Position error of each pose after alignment, metres (n,).
    translational: np.ndarray
    #: Heading error of each pose after alignment, radians in [0, pi] (n,).
    rotational: np.ndarray
    #: The rigid transform [x, y, theta] applied to the estimate (aligned = transform ∘ est).
    transform: np.ndarray
    #: How the estimate was aligned: ``"first"`` or ``"se2"``.
    align: str

    @property
    def rmse(self) -> float:
        """Root-mean-square position error, metres."""
        return float(np.sqrt(np.mean(self.translational**2)))

    @property
    def mean(self) -> float:
        """Mean position error, metres."""
        return float(np.mean(self.translational))

    @property
    def max(self) -> float:
        """Largest position error, metres."""
        return float(np.max(self.translational))

    @property
    def rotational_rmse_deg(self) -> float:
        """Root-mean-square heading error, degrees."""
        return math.degrees(float(np.sqrt(np.mean(self.rotational**2))))

    def to_dict(self) -> dict[str, Any]:
        """The summary as JSON-ready plain values."""
        return {
            "align": self.align,
            "poses": int(self.translational.size),
            "rmse_m": self.rmse,
            "mean_m": self.mean,
            "max_m": self.max,
            "rotational_rmse_deg": self.rotational_rmse_deg,
            "transform": [float(v) for v in self.transform],
        }

    def format_table(self) -> str:
        """A small human-readable table of the summary."""
        rows = [
            ("poses", f"{self.translational.size} (aligned by {self.align})"),
            ("ATE rmse [m]", f"{self.rmse:.4f}"),
            ("ATE mean [m]", f"{self.mean:.4f}"),
            ("ATE max [m]", f"{self.max:.4f}"),
            ("heading rmse [deg]", f"{self.rotational_rmse_deg:.3f}"),
        ]
        width = max(len(name) for name, _ in rows)
        return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def _align_first(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """The transform taking est[0] onto truth[0]: truth[0] ∘ inv(est[0])."""
    theta = float(truth[0, 2] - est[0, 2])
    x, y = truth[0, :2] - rotate(theta, est[0, :2])
    return np.array([x, y, float(wrap(theta))])


def _align_se2(est: np.ndarray, truth: np.ndarray) -> np.ndarray | None:
    """The rigid transform minimising Σ |R p_est + t - p_truth|² (Horn/Umeyama in 2D, no scale),
    or None when the positions do not fix the rotation (fewer than two distinct positions)."""
    p, q = est[:, :2], truth[:, :2]
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    a, b = p - pc, q - qc
    # Σ a·b = |H| cos θ, Σ a×b = |H| sin θ, for the cross-covariance of the centred positions.
    dot = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    spread = float(np.sum(a * a) + np.sum(b * b))
    if spread == 0.0 or math.hypot(dot, cross) <= 1e-12 * spread:
        return None
    theta = math.atan2(cross, dot)
    t = qc - rotate(theta, pc)
    return np.array([t[0], t[1], theta])


def absolute_trajectory_error(
    est: np.ndarray, truth: np.ndarray, align: Literal["first", "se2"] = "first"
) -> ATE:
    """The absolute trajectory error of ``est`` (n, 3) against ``truth`` (n, 3), pose by pose.

    ``align="first"`` moves the estimate rigidly so that its first pose is the truth's first pose;
    ``align="se2"`` uses the least-squares rigid fit of the positions (Horn / Umeyama without
    scale), which falls back to ``"first"`` when the positions cannot fix a rotation (a single
    pose, or all positions equal); ``align`` then still says ``"se2"``. Raises
    :class:`~dynslam.errors.DynslamError` on shapes that differ or are not (n, 3) with n >= 1,
    non-finite values, or an unknown ``align``.
    """
    est = np.asarray(est, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if est.ndim != 2 or est.shape[1:] != (3,) or est.shape != truth.shape or est.shape[0] == 0:
        raise DynslamError(
            f"est {est.shape} and truth {truth.shape} must both be (n, 3) with n >= 1"
        )
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(truth))):
        raise DynslamError("est and truth must be finite")
    if align == "first":
        transform = _align_first(est, truth)
    elif align == "se2":
        fitted = _align_se2(est, truth)
        transform = _align_first(est, truth) if fitted is None else fitted
    else:
        raise DynslamError(f"align must be 'first' or 'se2', not {align!r}")
    aligned = compose(transform, est)
    translational = np.hypot(aligned[:, 0] - truth[:, 0], aligned[:, 1] - truth[:, 1])
    rotational = np.abs(wrap(aligned[:, 2] - truth[:, 2]))
    return ATE(translational, rotational, transform, align)
