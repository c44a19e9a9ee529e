"""SE(2) maths: poses, points and angles in the plane, written once.

A pose is ``[x, y, theta]``: the position (m) and heading (rad, counter-clockwise from the x axis)
of a frame (the robot's, the laser's, a mover's) in its parent frame (the map's, the world's). Every
function takes one pose of shape (3,) or a stack of shape (..., 3), and points or vectors of shape
(2,) or (..., 2); stacks broadcast against each other as numpy broadcasts. ``compose(a, b)`` is
``a ∘ b``: the pose ``b``, given in ``a``'s frame, in ``a``'s parent frame. Headings out of
:func:`compose` and :func:`between` are wrapped by :func:`wrap`, as ``atan2(sin, cos)``.

The order of the arithmetic (``x + c * px - s * py``, ...) is the one the seeded closed-loop
figures were made with: a reordering changes results in the last bits, which the loop's
decisions can amplify.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["FloatArray", "between", "compose", "pose_tuple", "rotate", "to_body", "to_world", "wrap"]

FloatArray = npt.NDArray[np.float64]


def _float(values: npt.ArrayLike) -> FloatArray:
    return np.asarray(values, dtype=np.float64)


def wrap(angle: npt.ArrayLike) -> FloatArray:
    """``angle`` (rad) wrapped into [-pi, pi]: the heading of the direction (cos, sin). Only an
    angle within rounding of -pi comes out as -pi; pi stays pi."""
    angle = _float(angle)
    return np.arctan2(np.sin(angle), np.cos(angle))


def compose(a: npt.ArrayLike, b: npt.ArrayLike) -> FloatArray:
    """The pose ``a ∘ b``: ``b``, given in the frame of ``a``, in ``a``'s parent frame."""
    a, b = _float(a), _float(b)
    xy = to_world(a, b[..., :2])
    return np.concatenate((xy, wrap(a[..., 2] + b[..., 2])[..., None]), axis=-1)


def between(a: npt.ArrayLike, b: npt.ArrayLike) -> FloatArray:
    """The pose ``a⁻¹ ∘ b``: ``b`` (given in the parent frame of ``a``) in the frame of ``a``."""
    a, b = _float(a), _float(b)
    xy = to_body(a, b[..., :2])
    return np.concatenate((xy, wrap(b[..., 2] - a[..., 2])[..., None]), axis=-1)


def to_world(pose: npt.ArrayLike, points: npt.ArrayLike) -> FloatArray:
    """``points`` given in the frame of ``pose``, in its parent frame."""
    pose, points = _float(pose), _float(points)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    px, py = points[..., 0], points[..., 1]
    return np.stack((pose[..., 0] + c * px - s * py, pose[..., 1] + s * px + c * py), axis=-1)


def to_body(pose: npt.ArrayLike, points: npt.ArrayLike) -> FloatArray:
    """``points`` given in the parent frame of ``pose``, in the frame of ``pose``."""
    pose, points = _float(pose), _float(points)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    dx, dy = points[..., 0] - pose[..., 0], points[..., 1] - pose[..., 1]
    return np.stack((c * dx + s * dy, -s * dx + c * dy), axis=-1)


def rotate(theta: npt.ArrayLike, vectors: npt.ArrayLike) -> FloatArray:
    """``vectors`` (velocities, directions: no position) turned by ``theta`` (rad); a frame at
    heading ``theta`` sees world vectors turned by ``-theta``."""
    theta, vectors = _float(theta), _float(vectors)
    c, s = np.cos(theta), np.sin(theta)
    vx, vy = vectors[..., 0], vectors[..., 1]
    return np.stack((c * vx - s * vy, s * vx + c * vy), axis=-1)


def pose_tuple(pose: npt.ArrayLike) -> tuple[float, float, float]:
    """One pose as three Python floats, as records and messages hold it."""
    x, y, theta = _float(pose)
    return (float(x), float(y), float(theta))
