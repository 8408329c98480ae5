"""Pose geometry: the distance is a metric, tau is an exact, invertible twist integration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from common.geometry import ActionSet, pose_distance, quat_angle, quat_exp, quat_log, quat_mul, tau

finite = st.floats(-2.0, 2.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
# Random unit quaternions from 4 normals (uniform on SO(3) in the limit).
quat = (
    st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)
pose = st.tuples(vec3, quat)
twist = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 6).map(np.array)
w_rot = st.floats(0.0, 1.0)


@given(pose, pose, w_rot)
def test_distance_is_symmetric_and_nonnegative(a, b, w):
    d_ab = pose_distance(a[0], a[1], b[0], b[1], w)
    assert d_ab >= 0.0
    assert d_ab == pytest.approx(pose_distance(b[0], b[1], a[0], a[1], w), abs=1e-12)


@given(pose, w_rot)
def test_distance_to_itself_is_zero_and_q_equals_minus_q(a, w):
    assert pose_distance(a[0], a[1], a[0], a[1], w) == pytest.approx(0.0, abs=1e-7)
    assert pose_distance(a[0], a[1], a[0], -a[1], w) == pytest.approx(0.0, abs=1e-7)


@given(pose, pose, pose, w_rot)
def test_distance_satisfies_triangle_inequality(a, b, c, w):
    d = lambda x, y: float(pose_distance(x[0], x[1], y[0], y[1], w))  # noqa: E731
    assert d(a, c) <= d(a, b) + d(b, c) + 1e-9


def test_angle_of_a_known_rotation():
    q90 = quat_exp(np.array([0.0, 0.0, np.pi / 2]))
    assert quat_angle(np.array([0, 0, 0, 1.0]), q90) == pytest.approx(np.pi / 2)
    assert pose_distance(np.zeros(3), np.array([0, 0, 0, 1.0]), np.array([0.3, 0.4, 0]), q90, 0.1) == pytest.approx(
        0.5 + 0.1 * np.pi / 2
    )


@given(pose, st.floats(0.001, 1.0))
def test_tau_with_zero_twist_is_identity(s, dt):
    p, q = tau(s[0], s[1], np.zeros(6), dt)
    np.testing.assert_allclose(p, s[0], atol=1e-15)
    np.testing.assert_allclose(q, s[1], atol=1e-15)


@settings(max_examples=200)
@given(pose, twist, st.floats(0.001, 1.0))
def test_tau_then_minus_u_returns_to_start(s, u, dt):
    p1, q1 = tau(s[0], s[1], u, dt)
    p2, q2 = tau(p1, q1, -u, dt)
    np.testing.assert_allclose(p2, s[0], atol=1e-12)
    assert pose_distance(s[0], s[1], p2, q2, 1.0) < 1e-7


def test_tau_moves_the_origin_straight_and_rotates_in_base_frame():
    p, q = tau(np.array([0.5, 0, 1.0]), np.array([0, 0, 0, 1.0]), np.array([0.1, 0, 0, 0, 0, 0.5]), 0.2)
    np.testing.assert_allclose(p, [0.52, 0, 1.0])
    assert quat_angle(np.array([0, 0, 0, 1.0]), q) == pytest.approx(0.1)


def test_tau_broadcasts_over_states_and_actions():
    U = ActionSet().twists
    p, q = tau(np.zeros((5, 1, 3)), np.tile([0, 0, 0, 1.0], (5, 1, 1)), U[None], 0.02)
    assert p.shape == (5, 12, 3) and q.shape == (5, 12, 4)


def test_action_set_has_twelve_modal_unit_actions():
    U = ActionSet(linear_speed=0.2, angular_speed=0.4)
    tw = U.twists
    assert tw.shape == (12, 6)
    np.testing.assert_allclose(np.abs(tw).sum(axis=1), [0.2] * 6 + [0.4] * 6)
    assert [U.mode_of(i) for i in (0, 5, 6, 11)] == ["position", "position", "angular", "angular"]


@pytest.mark.parametrize("i", range(12))
def test_nearest_action_recovers_each_unit_action(i):
    U = ActionSet()
    noisy = U.twists[i] * 0.7 + 0.01 * np.sign(np.arange(6) - 2.5)
    assert U.nearest(noisy) == i


def test_nearest_action_is_none_for_rest_and_nonfinite():
    U = ActionSet()
    assert U.nearest(np.zeros(6)) is None
    assert U.nearest(np.full(6, 1e-4)) is None
    assert U.nearest(np.array([np.nan, 0, 0, 0, 0, 0])) is None


@pytest.mark.parametrize("field,value", [("linear_speed", 0.0), ("angular_speed", -1.0), ("linear_speed", np.inf)])
def test_action_set_rejects_bad_speeds_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ActionSet(**{field: value})


@given(st.tuples(*[st.floats(-3.0, 3.0, allow_nan=False)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) < 3.1))
def test_quat_log_inverts_quat_exp(v):
    np.testing.assert_allclose(quat_log(quat_exp(v)), v, atol=1e-9)


def test_quat_mul_composes_rotations_about_one_axis():
    a, b = quat_exp(np.array([0, 0, 0.3])), quat_exp(np.array([0, 0, 0.5]))
    np.testing.assert_allclose(quat_mul(a, b), quat_exp(np.array([0, 0, 0.8])), atol=1e-15)
    x90, y90 = quat_exp(np.array([np.pi / 2, 0, 0])), quat_exp(np.array([0, np.pi / 2, 0]))
    # Rotating about x then about (the new) y differs from the other order: not commutative.
    assert quat_angle(quat_mul(x90, y90), quat_mul(y90, x90)) > 1.0


def test_to_pose_normalizes_and_picks_w_nonnegative():
    from common.geometry import pose_arrays, to_pose

    pose = to_pose(np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 2.0, -2.0]))
    assert pose.position == (0.1, 0.2, 0.3)
    np.testing.assert_allclose(pose.orientation, [0.0, 0.0, -np.sqrt(0.5), np.sqrt(0.5)])
    p, q = pose_arrays(pose)
    assert np.linalg.norm(q) == pytest.approx(1.0) and q[3] >= 0.0


def test_quat_log_inverts_the_exponential_the_short_way():
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        r = quat_log(q)
        assert np.linalg.norm(r) <= np.pi + 1e-12
        assert float(quat_angle(quat_exp(r), q)) < 1e-9
    assert quat_log(np.array([0.0, 0.0, 0.0, 1.0])) == pytest.approx([0.0, 0.0, 0.0])
