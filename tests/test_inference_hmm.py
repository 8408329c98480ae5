"""GraspHMM: the paper's transition cases, the O(N) forward step against the dense matrix,
goal probabilities, parameter errors, long-run numerical safety and the zero-likelihood rule."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.inference.hmm import DEFAULT_FLOOR, FEW_STATES, GraspHMM

STRUCTURES = [[1], [3], [1, 1], [2, 3], [1, 2, 3], [3, 3, 3, 3], [2, 2, 1, 3], [1, 1, 1, 1, 1]]


def paper_transition(counts: list[int], t_grasp: float, t_goal: float) -> np.ndarray:
    """p(x' | x) entry by entry from the paper's three cases and the brief's rule."""
    goal = np.repeat(np.arange(len(counts)), counts)
    n, n_goals = len(goal), len(counts)
    t = np.zeros((n, n))
    for x in range(n):
        size = counts[goal[x]]
        grasp_mass = t_grasp if size > 1 else 0.0  # no other grasp: stays on self
        goal_mass = t_goal if n_goals > 1 else 0.0  # no other goal: stays on self
        for y in range(n):
            if x == y:
                t[x, y] = 1.0 - (grasp_mass + goal_mass)
            elif goal[x] == goal[y]:
                t[x, y] = t_grasp / (size - 1)
            else:
                t[x, y] = t_goal / (n_goals - 1) / counts[goal[y]]
    return t


@pytest.mark.parametrize("counts", STRUCTURES)
@pytest.mark.parametrize("t_grasp, t_goal", [(0.01, 0.0), (0.1, 0.05), (0.0, 0.3), (0.5, 0.5), (1.0, 0.0)])
def test_transition_rows_sum_to_one_and_equal_the_three_cases(counts, t_grasp, t_goal):
    t = GraspHMM(counts, t_grasp, t_goal).transition_matrix()
    assert np.allclose(t.sum(axis=1), 1.0, atol=1e-15)
    assert np.all(t >= 0.0)
    np.testing.assert_allclose(t, paper_transition(counts, t_grasp, t_goal), atol=1e-16)


def test_single_grasp_goal_keeps_t_grasp_on_itself():
    t = GraspHMM([1, 2], t_grasp=0.2, t_goal=0.1).transition_matrix()
    assert t[0, 0] == pytest.approx(0.9)  # 1 - T_goal: no other grasp to switch to
    assert t[0, 1] == pytest.approx(0.05) and t[0, 2] == pytest.approx(0.05)
    assert t[1, 1] == pytest.approx(0.7) and t[1, 2] == pytest.approx(0.2) and t[1, 0] == pytest.approx(0.1)


def test_single_goal_scene_keeps_t_goal_on_itself():
    np.testing.assert_allclose(
        GraspHMM([3], 0.3, 0.4).transition_matrix(), [[0.7, 0.15, 0.15], [0.15, 0.7, 0.15], [0.15, 0.15, 0.7]]
    )
    np.testing.assert_array_equal(GraspHMM([1], 0.3, 0.4).transition_matrix(), [[1.0]])


def test_prior_is_uniform_over_goals_split_over_grasps():
    hmm = GraspHMM([1, 2, 4], 0.01, 0.0)
    np.testing.assert_allclose(hmm.belief, [1 / 3, 1 / 6, 1 / 6, 1 / 12, 1 / 12, 1 / 12, 1 / 12])
    np.testing.assert_allclose(hmm.goal_probabilities(), [1 / 3] * 3)


@st.composite
def structures(draw):
    counts = draw(st.lists(st.integers(1, 6), min_size=1, max_size=120))
    t_grasp = draw(st.floats(0.0, 1.0))
    t_goal = draw(st.floats(0.0, 1.0 - t_grasp))
    return counts, t_grasp, t_goal, draw(st.integers(0, 2**32 - 1))


@settings(max_examples=60, deadline=None)
@given(structures())
def test_the_O_N_update_equals_the_dense_forward_step(case):
    counts, t_grasp, t_goal, seed = case
    rng = np.random.default_rng(seed)
    hmm = GraspHMM(counts, t_grasp, t_goal, floor=0.0)
    dense = hmm.transition_matrix()
    for _ in range(3):
        before = hmm.belief.copy()
        lik = rng.random(hmm.n_states) ** 3
        expected = lik * (before @ dense)
        np.testing.assert_allclose(hmm.update(lik), expected / expected.sum(), rtol=0, atol=1e-12)
        before = hmm.belief.copy()
        np.testing.assert_allclose(hmm.predict(), before @ dense, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n_goals", [1, 7, 250, 500])
def test_the_O_N_forward_equals_dense_up_to_500_states_on_any_vector(n_goals):
    rng = np.random.default_rng(n_goals)
    counts = list(rng.integers(1, 4, n_goals))
    while sum(counts) > 500:
        counts.pop()
    hmm = GraspHMM(counts, 0.07, 0.2, floor=0.0)
    dense = hmm.transition_matrix()
    for _ in range(5):
        b = rng.random(hmm.n_states) * 3.0  # not normalized: linearity is exact too
        np.testing.assert_allclose(hmm._forward(b), b @ dense, rtol=0, atol=1e-12)


def test_goal_probabilities_are_sums_of_their_grasps_and_sum_to_one():
    rng = np.random.default_rng(1)
    counts = [2, 1, 3, 2]
    hmm = GraspHMM(counts, 0.01, 0.02)
    for _ in range(20):
        hmm.update(rng.random(hmm.n_states))
    b, goals = hmm.belief, hmm.goal_probabilities()
    np.testing.assert_allclose(goals, [b[0:2].sum(), b[2], b[3:6].sum(), b[6:8].sum()], atol=1e-15)
    assert goals.sum() == pytest.approx(1.0, abs=1e-14)
    assert b.sum() == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize(
    "args, name",
    [
        (([2, 2], -0.01, 0.0), "t_grasp"),
        (([2, 2], 0.0, -1e-9), "t_goal"),
        (([2, 2], float("nan"), 0.0), "t_grasp"),
        (([2, 2], 0.6, 0.5), "t_grasp \\+ t_goal"),
        (([2, 0, 1], 0.01, 0.0), "grasps_per_goal\\[1\\]"),
        (([], 0.01, 0.0), "grasps_per_goal"),
    ],
)
def test_invalid_parameters_raise_naming_the_parameter(args, name):
    with pytest.raises(ValueError, match=name):
        GraspHMM(*args)


def test_invalid_floor_raises_naming_it():
    with pytest.raises(ValueError, match="floor"):
        GraspHMM([2, 2], 0.01, 0.0, floor=0.3)


@pytest.mark.parametrize(
    "lik",
    [
        np.ones(3),
        np.ones((4, 1)),
        np.array([1.0, np.nan, 1.0, 1.0]),
        np.array([1.0, np.inf, 1.0, 1.0]),
        np.array([1.0, -0.1, 1.0, 1.0]),
    ],
)
def test_invalid_likelihoods_raise_naming_the_likelihood(lik):
    hmm = GraspHMM([2, 2], 0.01, 0.0)
    with pytest.raises(ValueError, match="likelihood"):
        hmm.update(lik)
    np.testing.assert_allclose(hmm.belief, 0.25)  # nothing changed


@pytest.mark.parametrize("ll", [np.zeros(3), np.array([0.0, np.nan, 0.0, 0.0]), np.array([0.0, np.inf, 0.0, 0.0])])
def test_invalid_log_likelihoods_raise_naming_them(ll):
    with pytest.raises(ValueError, match="log_likelihood"):
        GraspHMM([2, 2], 0.01, 0.0).update_log(ll)


def test_a_likelihood_that_would_zero_the_belief_applies_the_transition_only():
    hmm = GraspHMM([2, 1, 1], 0.1, 0.3, floor=0.0)
    hmm.update(np.array([1.0, 0.0, 0.0, 0.0]))  # all mass on state 0
    predicted = hmm.belief @ hmm.transition_matrix()
    np.testing.assert_allclose(hmm.update(np.zeros(4)), predicted, atol=1e-15)
    assert hmm.rejected == 1
    predicted = hmm.belief @ hmm.transition_matrix()
    np.testing.assert_allclose(hmm.update_log(np.full(4, -np.inf)), predicted, atol=1e-15)
    assert hmm.rejected == 2
    # impossible only where the belief has mass (T = 0 keeps it there): also rejected
    stuck = GraspHMM([1, 1], 0.0, 0.0, floor=0.0)
    stuck.update(np.array([1.0, 0.0]))
    np.testing.assert_array_equal(stuck.update(np.array([0.0, 1.0])), [1.0, 0.0])
    assert stuck.rejected == 1


def test_tiny_likelihoods_do_not_underflow():
    hmm = GraspHMM([2, 2], 0.01, 0.0)
    b = hmm.update(np.array([1e-320, 1e-321, 1e-322, 1e-323]))
    assert np.all(np.isfinite(b)) and b.sum() == pytest.approx(1.0)
    assert b[0] > b[1] > b[2]
    b = hmm.update_log(np.array([-1e5, -1e5 - 2.0, -2e5, -np.inf]))
    assert b[0] > b[1] and b.sum() == pytest.approx(1.0)


def test_100000_steps_stay_normalized_finite_and_above_the_floor():
    rng = np.random.default_rng(7)
    hmm = GraspHMM([2, 1, 3, 2], 0.01, 0.0)
    # likelihoods over 40 orders of magnitude, plus long runs that push one goal down
    liks = np.exp(-rng.uniform(0.0, 90.0, size=(100_000, hmm.n_states)))
    liks[:50_000, 2:6] *= 1e-30
    for lik in liks:
        b = hmm.update(lik)
    assert np.all(np.isfinite(b))
    assert b.sum() == pytest.approx(1.0, abs=1e-12)
    assert b.min() >= DEFAULT_FLOOR * 0.99
    assert hmm.rejected == 0


def test_the_few_states_path_in_python_floats_equals_the_numpy_path():
    counts = [2, 1, 3, 2, 4]
    assert sum(counts) <= FEW_STATES
    rng = np.random.default_rng(4)
    few, many = GraspHMM(counts, 0.05, 0.01), GraspHMM(counts, 0.05, 0.01)
    liks = np.exp(-rng.uniform(0.0, 60.0, size=(2_000, few.n_states)))  # the floor engages
    liks[:1_000, :3] *= 1e-20
    for lik in liks:
        np.testing.assert_allclose(few._observe_few(lik), many._observe_many(lik), rtol=1e-12, atol=0)
    assert few.belief.min() >= DEFAULT_FLOOR * 0.99


def test_the_floor_lets_a_ruled_out_goal_come_back():
    evidence = np.exp([2.0, 0.0, 0.0, 0.0])  # state 0 (goal 0) over the others
    for floor, comes_back in [(DEFAULT_FLOOR, True), (0.0, False)]:
        hmm = GraspHMM([1, 1, 1, 1], 0.0, 0.0, floor=floor)
        for _ in range(20_000):  # 40,000 nats against goal 3
            hmm.update(evidence)
        if floor == 0.0:
            assert hmm.belief[3] == 0.0  # underflowed: no evidence can revive it
        for _ in range(15):  # 15 steps of e^2 = 30 nats > ln(1e9)
            hmm.update(evidence[::-1])
        assert (hmm.goal_probabilities()[3] > 0.5) == comes_back


def test_reset_returns_to_the_prior():
    hmm = GraspHMM([2, 3], 0.01, 0.0)
    hmm.update(np.arange(1.0, 6.0))
    hmm.reset()
    np.testing.assert_allclose(hmm.belief, [0.25, 0.25, 1 / 6, 1 / 6, 1 / 6])
