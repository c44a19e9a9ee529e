"""Properties of the SE(2) maths in dynslam.geometry."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dynslam.geometry import between, compose, rotate, to_body, to_world, wrap

# Positions within a large hall and any heading, wrapped or not.
coord = st.floats(-100.0, 100.0)
angle = st.floats(-20.0, 20.0)
pose = st.tuples(coord, coord, angle).map(np.array)
points = arrays(np.float64, st.tuples(st.integers(0, 8), st.just(2)), elements=coord)


def _same_pose(p: np.ndarray, q: np.ndarray) -> None:
    np.testing.assert_allclose(p[..., :2], q[..., :2], atol=1e-9)
    # Headings compared as directions: pi and -pi are one heading.
    np.testing.assert_allclose(np.abs(wrap(p[..., 2] - q[..., 2])), 0.0, atol=1e-9)


@given(pose, pose, pose)
def test_compose_is_associative(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    _same_pose(compose(compose(a, b), c), compose(a, compose(b, c)))


@given(pose, pose)
def test_between_undoes_compose(a: np.ndarray, b: np.ndarray) -> None:
    _same_pose(between(a, compose(a, b)), compose(np.zeros(3), b))


@given(pose, pose)
def test_compose_of_between_is_the_pose(a: np.ndarray, b: np.ndarray) -> None:
    _same_pose(compose(a, between(a, b)), compose(np.zeros(3), b))


@given(arrays(np.float64, st.integers(0, 16), elements=st.floats(-1e6, 1e6)))
def test_wrap_is_the_same_direction_within_one_turn(theta: np.ndarray) -> None:
    w = wrap(theta)
    # [-pi, pi]: -pi comes out for an input of exactly -pi (sin(-pi) < 0), as math.atan2 gives.
    assert np.all((w >= -math.pi) & (w <= math.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(theta), atol=1e-9)
    np.testing.assert_allclose(np.sin(w), np.sin(theta), atol=1e-9)


@given(st.floats(-math.pi + 1e-9, math.pi))
def test_wrap_keeps_wrapped_angles(theta: float) -> None:
    assert math.isclose(float(wrap(theta)), theta, abs_tol=1e-12)


def test_wrap_edges() -> None:
    # The convention of math.atan2(sin, cos), which the closed loop's numbers were made with.
    assert float(wrap(math.pi)) == math.pi
    assert float(wrap(-math.pi)) == -math.pi
    assert math.isclose(float(wrap(3 * math.pi)), math.pi, rel_tol=1e-15)
    assert abs(float(wrap(2 * math.pi))) < 1e-15


@given(pose, points)
def test_to_world_inverts_to_body(p: np.ndarray, pts: np.ndarray) -> None:
    np.testing.assert_allclose(to_world(p, to_body(p, pts)), pts, atol=1e-9)
    np.testing.assert_allclose(to_body(p, to_world(p, pts)), pts, atol=1e-9)


@given(pose, pose)
def test_compose_places_the_origin_of_b(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(compose(a, b)[:2], to_world(a, b[:2]), atol=1e-12)


@given(angle, points)
def test_rotate_keeps_lengths_and_turns_back(theta: float, v: np.ndarray) -> None:
    turned = rotate(theta, v)
    np.testing.assert_allclose(np.hypot(*turned.T), np.hypot(*v.T), atol=1e-9)
    np.testing.assert_allclose(rotate(-theta, turned), v, atol=1e-9)
    # A vector is what to_body does to a displacement: no position.
    np.testing.assert_allclose(rotate(-theta, v), to_body([0.0, 0.0, theta], v), atol=1e-12)


def test_broadcasts_stacks_of_poses() -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-5, 5, (7, 3))
    b = rng.uniform(-5, 5, (7, 3))
    stacked = compose(a, b)
    assert stacked.shape == (7, 3)
    for k in range(7):
        np.testing.assert_array_equal(stacked[k], compose(a[k], b[k]))
    np.testing.assert_array_equal(between(a, b)[2], between(a[2], b[2]))


def test_known_values() -> None:
    quarter = np.array([1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(compose(quarter, [1.0, 0.0, math.pi / 2]), [1.0, 3.0, math.pi], atol=1e-12)
    np.testing.assert_allclose(to_body(quarter, [1.0, 3.0]), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rotate(math.pi / 2, [1.0, 0.0]), [0.0, 1.0], atol=1e-12)
