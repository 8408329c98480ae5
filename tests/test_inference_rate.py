"""Evidence per second, not per message: the same approach sampled at 25, 50 and 100 Hz gives
the same goal probabilities; the covered-time rules (first command, gaps, repeated and earlier
stamps, inactive commands); transitions and likelihoods over steps of any length."""

from __future__ import annotations

import numpy as np
import pytest

from common.geometry import to_pose
from common.messages import RobotState, UserCommand
from common.scene import grasp_ids, load_scene
from services.inference.approach import grasp_poses
from services.inference.config import DEFAULT_BETA, InferenceConfig
from services.inference.estimator import GoalEstimator
from services.inference.hmm import GraspHMM
from services.inference.reward_model import FEW_STATES, RewardModel

SCENE = load_scene()
GRASPS = grasp_ids(SCENE)
P0 = np.array(SCENE.start_pose.position, float)
Q0 = np.array(SCENE.start_pose.orientation, float)
T0_NS = 5_000_000_000  # the approach starts at 5 s of message time
CHECK_AT = (0.5, 1.0, 2.0)  # s into the approach


def approach(grasp: str, rate_hz: float, seconds: float = 2.0, stamped: bool = True):
    """The same 2 s straight approach toward ``grasp``'s position at the action speed,
    sampled at ``rate_hz``: (time into the approach, command, state) at t = k / rate."""
    gp = grasp_poses(SCENE)[0][GRASPS.index(grasp)]
    speed = InferenceConfig().linear_speed
    v = (gp - P0) / np.linalg.norm(gp - P0) * speed
    twist = tuple(float(x) for x in np.concatenate([v, np.zeros(3)]))
    for k in range(round(seconds * rate_hz) + 1):
        t = k / rate_hz
        stamp = T0_NS + round(t * 1e9) if stamped else 0
        yield (
            t,
            UserCommand(twist=twist, active=True, seq=k + 1, stamp_ns=stamp),
            RobotState(gripper_pose=to_pose(P0 + v * t, Q0)),
        )


def goals_at(grasp: str, rate_hz: float, stamped: bool = True) -> dict[float, np.ndarray]:
    """Goal probabilities after each of CHECK_AT: the newest belief at that time (at 25 Hz
    the 0.5 s one is that of the command at 0.48 s, as a display would show it)."""
    est = GoalEstimator(SCENE)
    out = {}
    for t, user, state in approach(grasp, rate_hz, stamped=stamped):
        belief = est.observe(user, state)
        for at in CHECK_AT:
            if t <= at + 1e-9:
                out[at] = np.array(belief.goal_probabilities)
    return out


def spread(by_rate: dict[float, dict[float, np.ndarray]], at: float) -> float:
    """Largest difference between two rates' probabilities of one goal after ``at`` s."""
    probs = np.array([by_rate[rate][at] for rate in by_rate])  # (rates, goals)
    return float((probs.max(axis=0) - probs.min(axis=0)).max())


def test_the_same_approach_at_25_50_and_100_hz_gives_the_same_goal_probabilities():
    """The issue's check, on the straight approach to B/front: B and C lie close together,
    so the belief takes about a second to settle and passes through the undecided range."""
    assert InferenceConfig().beta == DEFAULT_BETA
    by_rate = {rate: goals_at("B/front", rate) for rate in (25.0, 50.0, 100.0)}
    for at in CHECK_AT:
        assert spread(by_rate, at) < 0.05, f"at {at} s: {[by_rate[r][at].round(3).tolist() for r in by_rate]}"
    # the belief really moves toward B (so the agreement is not that of the prior or of a
    # saturated belief)
    b = [by_rate[50.0][at][1] for at in CHECK_AT]
    # (the calibrated defaults count a held action at hold_weight: a constant stick gains
    # confidence more slowly than the v1 defaults' 0.8 at 1 s and 0.99 at 2 s)
    assert 0.3 < b[0] < 0.6 and b[0] + 0.1 < b[1] and b[1] + 0.1 < b[2] and b[2] > 0.8
    assert by_rate[50.0][1.0][2] > 0.01  # C not ruled out yet at 1 s


@pytest.mark.parametrize("grasp", GRASPS)
def test_every_straight_approach_agrees_across_rates(grasp):
    by_rate = {rate: goals_at(grasp, rate) for rate in (25.0, 50.0, 100.0)}
    assert max(spread(by_rate, at) for at in CHECK_AT) < 0.05


def test_counted_per_message_the_rates_would_disagree():
    """The check above can fail: without stamps every command counts as one nominal period,
    and 100 Hz sees four times the evidence of 25 Hz."""
    by_rate = {rate: goals_at("B/front", rate, stamped=False) for rate in (25.0, 100.0)}
    assert spread(by_rate, 1.0) > 0.1


def test_50_hz_stamps_are_the_per_step_hmm_of_the_paper():
    # keypoint_lag_s 0: with a lag, stamped commands look up an older pose for the keypoints
    # and unstamped ones cannot
    config = InferenceConfig(keypoint_lag_s=0.0)
    stamped, unstamped = GoalEstimator(SCENE, config), GoalEstimator(SCENE, config)
    for (_, user, state), (_, bare, _) in zip(approach("D/front", 50.0), approach("D/front", 50.0, stamped=False)):
        a, b = stamped.observe(user, state), unstamped.observe(bare, state)
        assert stamped.covered == pytest.approx(0.02, abs=1e-12)
        np.testing.assert_allclose(a.grasp_probabilities, b.grasp_probabilities, rtol=1e-9, atol=1e-15)


# --- the covered-time rules ---


def cmd(stamp_ns: int, active: bool = True, twist=(0.0, 0.1, 0.0, 0.0, 0.0, 0.0)) -> UserCommand:
    return UserCommand(twist=twist, active=active, stamp_ns=stamp_ns)


STATE = RobotState(gripper_pose=SCENE.start_pose)


def test_the_first_command_covers_the_nominal_period_after_construction_and_after_reset():
    est, bare = GoalEstimator(SCENE), GoalEstimator(SCENE)
    ref = bare.observe(cmd(0), STATE)  # unstamped: the nominal dt
    first = est.observe(cmd(T0_NS), STATE)
    assert est.covered == bare.covered == 0.02
    assert first.grasp_probabilities == ref.grasp_probabilities
    est.observe(cmd(T0_NS + 20_000_000), STATE)
    est.reset(trial_id=2)
    again = est.observe(cmd(T0_NS + 900_000_000), STATE)  # 0.88 s later, but a new trial
    assert est.covered == 0.02 and again.grasp_probabilities == ref.grasp_probabilities


def test_unstamped_commands_cover_the_nominal_period_and_do_not_move_the_clock():
    est = GoalEstimator(SCENE)
    est.observe(cmd(T0_NS), STATE)
    est.observe(cmd(0), STATE)
    assert est.covered == 0.02
    est.observe(cmd(T0_NS + 40_000_000), STATE)
    assert est.covered == pytest.approx(0.04)


@pytest.mark.parametrize("gap_s", [0.1, 0.25, 3.0])
def test_a_gap_counts_at_most_max_gap(gap_s):
    est, ref = GoalEstimator(SCENE), GoalEstimator(SCENE)
    for e in (est, ref):
        e.observe(cmd(T0_NS), STATE)
    a = est.observe(cmd(T0_NS + round(gap_s * 1e9)), STATE)
    b = ref.observe(cmd(T0_NS + 100_000_000), STATE)  # exactly max_gap
    assert est.covered == pytest.approx(0.1) and InferenceConfig().max_gap == 0.1
    np.testing.assert_allclose(a.grasp_probabilities, b.grasp_probabilities, rtol=1e-12)


def test_a_gap_below_max_gap_counts_in_full():
    est = GoalEstimator(SCENE, InferenceConfig(max_gap=0.5))
    est.observe(cmd(T0_NS), STATE)
    est.observe(cmd(T0_NS + 300_000_000), STATE)
    assert est.covered == pytest.approx(0.3)


def test_a_repeated_stamp_covers_no_time_and_changes_nothing():
    est = GoalEstimator(SCENE, InferenceConfig(t_grasp=0.2))
    est.observe(cmd(T0_NS), STATE)
    before = est.observe(cmd(T0_NS + 20_000_000), STATE)
    again = est.observe(cmd(T0_NS + 20_000_000, twist=(0.1, 0, 0, 0, 0, 0)), STATE)
    assert est.covered == 0.0
    assert again.grasp_probabilities == before.grasp_probabilities
    assert again.observed_action == 0  # still reported


def test_an_earlier_stamp_restarts_the_clock_with_the_nominal_period():
    est = GoalEstimator(SCENE)
    est.observe(cmd(T0_NS), STATE)
    est.observe(cmd(T0_NS - 3_000_000_000), STATE)  # the clock went back
    assert est.covered == 0.02
    est.observe(cmd(T0_NS - 3_000_000_000 + 10_000_000), STATE)
    assert est.covered == pytest.approx(0.01)  # timed from the earlier stamp


def test_inactive_commands_advance_the_clock_with_the_transition_over_their_time():
    est = GoalEstimator(SCENE, InferenceConfig(t_grasp=0.2))
    est.observe(cmd(T0_NS), STATE)
    before = np.array(est.hmm.belief)
    belief = est.observe(cmd(T0_NS + 50_000_000, active=False), STATE)  # 2.5 nominal steps
    assert est.covered == pytest.approx(0.05) and belief.observed_action is None
    np.testing.assert_allclose(est.hmm.belief, before @ est.hmm.transition_matrix(2.5), atol=1e-15)
    est.observe(cmd(T0_NS + 60_000_000), STATE)
    assert est.covered == pytest.approx(0.01)  # timed from the inactive command


def test_max_gap_below_dt_is_refused_naming_it():
    with pytest.raises(ValueError, match="max_gap"):
        InferenceConfig(max_gap=0.01)
    with pytest.raises(ValueError, match="max_gap"):
        InferenceConfig(max_gap=2.0)
    assert InferenceConfig(dt=0.01, max_gap=0.01).max_gap == 0.01


# --- the HMM over steps of any length ---


@pytest.mark.parametrize("counts", [[2, 1, 3, 2], [3], [1, 1], [2] * 20])
@pytest.mark.parametrize("t_grasp, t_goal", [(0.01, 0.0), (0.1, 0.05), (0.0, 0.3), (0.5, 0.5)])
def test_half_steps_compose_to_a_whole_step_and_rows_sum_to_one(counts, t_grasp, t_goal):
    hmm = GraspHMM(counts, t_grasp, t_goal)
    one = hmm.transition_matrix(1.0)
    half = hmm.transition_matrix(0.5)
    for steps in (0.0, 0.3, 0.5, 2.0, 5.0):
        t = hmm.transition_matrix(steps)
        np.testing.assert_allclose(t.sum(axis=1), 1.0, atol=1e-14)
        assert np.all(t >= 0.0)
    np.testing.assert_array_equal(hmm.transition_matrix(0.0), np.eye(hmm.n_states))
    # a switch and a switch back within one step count as no switch: O(T^2) apart
    tolerance = 2.0 * (t_grasp + t_goal) ** 2 + 1e-15
    np.testing.assert_allclose(half @ half, one, atol=tolerance)
    assert hmm.switch_probabilities(1.0) == (t_grasp, t_goal)


def test_the_per_second_hazard_is_kept():
    hmm = GraspHMM([2, 3], 0.01, 0.0)
    t_grasp, t_goal = hmm.switch_probabilities(0.5)
    assert (1.0 - t_grasp) ** 2 == pytest.approx(0.99, abs=1e-15) and t_goal == 0.0
    assert hmm.switch_probabilities(5.0)[0] == pytest.approx(1.0 - 0.99**5)
    always = GraspHMM([2, 2], 0.6, 0.4)
    assert always.switch_probabilities(0.5) == pytest.approx((0.6, 0.4))  # leaves every step


def test_steps_are_checked_and_the_numpy_and_python_paths_agree():
    with pytest.raises(ValueError, match="steps"):
        GraspHMM([2, 2], 0.01, 0.0).predict(-1.0)
    with pytest.raises(ValueError, match="steps"):
        GraspHMM([2, 2], 0.01, 0.0).update(np.ones(4), steps=float("nan"))
    rng = np.random.default_rng(3)
    counts = [2, 1, 3, 2]
    few, many = GraspHMM(counts, 0.05, 0.02), GraspHMM(counts, 0.05, 0.02)
    for _ in range(200):
        lik, steps = rng.random(few.n_states), float(rng.choice([0.5, 1.0, 2.5, rng.uniform(0, 5)]))
        few._use_steps(steps)
        many._use_steps(steps)
        expected = lik * (many.belief @ many.transition_matrix(steps))
        np.testing.assert_allclose(few._observe_few(lik), many._observe_many(lik), rtol=1e-12, atol=0)
        np.testing.assert_allclose(many.belief, expected / expected.sum(), rtol=1e-9, atol=1e-15)


# --- tempered likelihoods ---


@pytest.mark.parametrize("n", [8, FEW_STATES + 40])
@pytest.mark.parametrize("beta", [DEFAULT_BETA, 2e5])
def test_a_weighted_likelihood_is_the_likelihood_to_that_power(n, beta):
    rng = np.random.default_rng(n)
    gp = rng.uniform([0.4, -0.5, 0.7], [1.0, 0.5, 1.1], (n, 3))
    gq = rng.normal(size=(n, 4))
    cfg = InferenceConfig()
    model = RewardModel(gp, gq, cfg.actions.twists, cfg.dt, cfg.w_rot)
    p, q = np.array([0.7, 0.0, 0.9]), np.array([0.0, 0.1, 0.0, 1.0])
    for chosen in (0, 7):
        ll = model.log_likelihood(p, q, chosen, beta)
        for weight in (0.0, 0.5, 1.0, 2.5, 5.0):
            np.testing.assert_allclose(
                model.log_likelihood(p, q, chosen, beta, weight), weight * ll, rtol=1e-12, atol=1e-12
            )
            np.testing.assert_allclose(
                model.likelihood(p, q, chosen, beta, weight), np.exp(weight * ll), rtol=1e-9, atol=1e-300
            )
    with pytest.raises(ValueError, match="weight"):
        model.likelihood(p, q, 0, beta, -1.0)


def test_a_noisy_operator_with_an_aim_period_holds_the_stick_between_aims():
    """What calibrate_beta.py uses to sample one operator at several rates."""
    from services.inference.approach import ModalOperator, noisy_approach

    op = ModalOperator(direction_noise=0.3, lapse=0.05)
    actions = InferenceConfig().actions
    every = noisy_approach(SCENE, 2, op, actions, 0.02, np.random.default_rng(1))
    same = noisy_approach(SCENE, 2, op, actions, 0.02, np.random.default_rng(1), aim_period=0.02)
    assert all(np.array_equal(a.twist, b.twist) for a, b in zip(every, same)) and len(every) == len(same)
    held = noisy_approach(SCENE, 2, op, actions, 0.01, np.random.default_rng(1), aim_period=0.02)
    twists = [s.twist for s in held]
    changes = sum(not np.array_equal(a, b) for a, b in zip(twists, twists[1:]))
    assert changes <= len(twists) // 2 + 2  # re-aimed every other command at most
    assert 1.6 < len(held) / len(every) < 2.4  # the same approach, sampled twice as often
