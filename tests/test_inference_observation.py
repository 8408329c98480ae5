"""The observation model: rewards (Eq. 3) against hand-computed values, the Boltzmann
likelihood (Eq. 4) and its invariances, and the fast RewardModel against the reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from common.geometry import ActionSet, pose_distance, quat_exp, tau
from services.inference.observation import boltzmann_likelihood, boltzmann_log_likelihood, rewards
from services.inference.reward_model import SERIES_ABOVE_STATES, RewardModel

U = ActionSet()
DT = 0.02
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def random_grasps(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    p = rng.uniform([0.4, -0.5, 0.7], [1.0, 0.5, 1.1], (n, 3))
    q = rng.normal(size=(n, 4))
    return p, q / np.linalg.norm(q, axis=1, keepdims=True)


def test_rewards_are_the_distance_gained_in_one_control_period():
    grasp_p, grasp_q = np.array([[1.0, 0.0, 1.0]]), IDENTITY[None]
    r = rewards(np.array([0.5, 0.0, 1.0]), IDENTITY, grasp_p, grasp_q, U.twists, DT)[0]
    step, turn = U.linear_speed * DT, 0.1 * U.angular_speed * DT
    assert r[0] == pytest.approx(step, abs=1e-15)  # +x: straight at the grasp
    assert r[1] == pytest.approx(-step, abs=1e-15)  # -x: straight away
    sideways = 0.5 - np.hypot(0.5, step)
    np.testing.assert_allclose(r[2:6], sideways, atol=1e-15)
    np.testing.assert_allclose(r[6:], -turn, atol=1e-15)  # aligned already: any turn loses
    # definition: dist(s, x) - dist(tau(s, u), x), action by action
    p1, q1 = tau(np.array([0.5, 0.0, 1.0]), IDENTITY, U.twists, DT)
    np.testing.assert_allclose(
        r,
        pose_distance(np.array([0.5, 0.0, 1.0]), IDENTITY, grasp_p, grasp_q) - pose_distance(p1, q1, grasp_p, grasp_q),
        atol=1e-16,
    )


def test_a_turn_toward_the_grasp_orientation_gains_w_rot_times_the_angle():
    grasp_q = quat_exp(np.array([0.0, 0.0, 0.5]))[None]  # 0.5 rad of yaw away
    r = rewards(np.zeros(3), IDENTITY, np.zeros((1, 3)), grasp_q, U.twists, DT, w_rot=0.2)[0]
    assert r[10] == pytest.approx(0.2 * U.angular_speed * DT, abs=1e-15)  # +yaw
    assert r[11] == pytest.approx(-0.2 * U.angular_speed * DT, abs=1e-15)  # -yaw


@pytest.mark.parametrize("n", [1, 8, SERIES_ABOVE_STATES + 44, 3000])
def test_reward_model_equals_the_reference(n):
    rng = np.random.default_rng(n)
    grasp_p, grasp_q = random_grasps(rng, n)
    model = RewardModel(grasp_p, grasp_q, U.twists, DT)
    for _ in range(5):
        p, q = rng.uniform([0.4, -0.5, 0.7], [1.0, 0.5, 1.1]), random_grasps(rng, 1)[1][0]
        np.testing.assert_allclose(
            model.rewards(p, q), rewards(p, q, grasp_p, grasp_q, U.twists, DT), rtol=0, atol=1e-15
        )


@pytest.mark.parametrize("n", [8, SERIES_ABOVE_STATES + 1])
def test_reward_model_is_exact_at_and_near_a_grasp(n):
    """Both angle paths, where the angle to the grasp is 0 or a hair's breadth and the gripper
    is on the grasp: no precision is lost to cancellation."""
    rng = np.random.default_rng(3)
    grasp_p, grasp_q = random_grasps(rng, n)
    grasp_q[1] = quat_exp(np.array([1e-9, 0.0, 0.0]))
    grasp_p[1] = grasp_p[0]
    model = RewardModel(grasp_p, grasp_q, U.twists, DT)
    for p, q in [(grasp_p[0], grasp_q[0]), (grasp_p[0], IDENTITY), (grasp_p[0] + 1e-9, grasp_q[0])]:
        np.testing.assert_allclose(
            model.rewards(p, q), rewards(p, q, grasp_p, grasp_q, U.twists, DT), rtol=0, atol=1e-15
        )


@pytest.mark.parametrize("n", [6, SERIES_ABOVE_STATES + 3])
def test_reward_model_takes_any_action_set(n):
    """Actions that move and turn at once, or do nothing: one linear map of the values on the
    direct path, the general assembly on the series path."""
    rng = np.random.default_rng(5)
    grasp_p, grasp_q = random_grasps(rng, n)
    twists = np.vstack([rng.normal(size=(4, 6)) * 0.2, np.zeros((1, 6)), U.twists[[3, 8]]])
    model = RewardModel(grasp_p, grasp_q, twists, 0.05, w_rot=0.3)
    p, q = np.array([0.6, 0.1, 0.9]), random_grasps(rng, 1)[1][0]
    np.testing.assert_allclose(
        model.rewards(p, q), rewards(p, q, grasp_p, grasp_q, twists, 0.05, 0.3), rtol=0, atol=1e-15
    )


@pytest.mark.parametrize("n, beta", [(8, 500.0), (SERIES_ABOVE_STATES + 10, 500.0), (8, 1e6), (8, 0.0)])
def test_reward_model_likelihood_equals_the_boltzmann_of_the_reference(n, beta):
    rng = np.random.default_rng(11)
    grasp_p, grasp_q = random_grasps(rng, n)
    model = RewardModel(grasp_p, grasp_q, U.twists, DT)
    p, q = np.array([0.65, 0.0, 0.88]), IDENTITY
    ref = rewards(p, q, grasp_p, grasp_q, U.twists, DT)
    tol = 1e-12 + beta * 1e-15  # rewards agree to 1e-16 m; beta scales that up
    for chosen in (0, 5, 9):
        np.testing.assert_allclose(
            model.likelihood(p, q, chosen, beta), boltzmann_likelihood(ref, chosen, beta), rtol=tol, atol=1e-300
        )
        np.testing.assert_allclose(
            model.log_likelihood(p, q, chosen, beta), boltzmann_log_likelihood(ref, chosen, beta), rtol=0, atol=tol
        )


rewards_arrays = hnp.arrays(float, st.tuples(st.integers(1, 20), st.integers(2, 12)), elements=st.floats(-0.01, 0.01))


@settings(max_examples=100, deadline=None)
@given(rewards_arrays, st.data())
def test_adding_a_constant_to_a_states_rewards_leaves_its_likelihood_unchanged(r, data):
    shift = data.draw(hnp.arrays(float, (r.shape[0], 1), elements=st.floats(-1.0, 1.0)))
    chosen = data.draw(st.integers(0, r.shape[1] - 1))
    beta = data.draw(st.floats(0.0, 2000.0))
    np.testing.assert_allclose(
        boltzmann_likelihood(r + shift, chosen, beta), boltzmann_likelihood(r, chosen, beta), rtol=1e-9, atol=1e-300
    )


def test_likelihoods_are_a_distribution_over_actions():
    r = np.random.default_rng(2).normal(scale=0.002, size=(5, 12))
    total = sum(boltzmann_likelihood(r, u, 500.0) for u in range(12))
    np.testing.assert_allclose(total, 1.0, atol=1e-14)
    np.testing.assert_allclose(boltzmann_likelihood(r, 3, 0.0), 1 / 12)  # beta 0: uniform
    best = r.argmax(axis=1)
    assert np.all(boltzmann_likelihood(r, 0, 1e9)[best == 0] == pytest.approx(1.0))


def test_huge_beta_does_not_overflow():
    r = np.array([[0.002, -0.002, 0.0], [-0.002, 0.002, 0.001]])
    ll = boltzmann_log_likelihood(r, 0, 1e7)
    assert np.all(np.isfinite(ll))
    assert ll[0] == pytest.approx(0.0) and ll[1] == pytest.approx(-4e4)


@pytest.mark.parametrize(
    "r, chosen, beta, name",
    [
        (np.ones(12), 0, 1.0, "rewards"),
        (np.array([[0.0, np.nan]]), 0, 1.0, "rewards"),
        (np.array([[0.0, np.inf]]), 0, 1.0, "rewards"),
        (np.zeros((2, 3)), 3, 1.0, "chosen"),
        (np.zeros((2, 3)), 1.5, 1.0, "chosen"),
        (np.zeros((2, 3)), 0, -1.0, "beta"),
        (np.zeros((2, 3)), 0, float("nan"), "beta"),
    ],
)
def test_invalid_inputs_raise_naming_them(r, chosen, beta, name):
    with pytest.raises(ValueError, match=name):
        boltzmann_likelihood(r, chosen, beta)


def test_reward_model_rejects_bad_shapes():
    with pytest.raises(ValueError, match="grasp_p"):
        RewardModel(np.zeros((3, 2)), np.zeros((3, 4)), U.twists, DT)
    with pytest.raises(ValueError, match="twists"):
        RewardModel(np.zeros((3, 3)), np.tile(IDENTITY, (3, 1)), np.zeros((12, 5)), DT)


def test_reward_model_with_large_rotation_steps_and_many_states_uses_arctan2():
    rng = np.random.default_rng(9)
    grasp_p, grasp_q = random_grasps(rng, SERIES_ABOVE_STATES + 5)
    twists = ActionSet(angular_speed=8.0).twists  # 0.8 rad per 0.1 s step
    model = RewardModel(grasp_p, grasp_q, twists, 0.1)
    p, q = np.array([0.6, 0.1, 0.9]), random_grasps(rng, 1)[1][0]
    np.testing.assert_allclose(model.rewards(p, q), rewards(p, q, grasp_p, grasp_q, twists, 0.1), rtol=0, atol=1e-15)
