"""The keypoint observation models (config.OBSERVATIONS): each grasp's next unreached keypoint
follows common.keypoints' rule, the likelihoods are the Boltzmann of the reference rewards
toward those keypoints, "either" folds its two states per grasp, and the new settings are
validated naming the field."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from common.geometry import ActionSet, to_pose
from common.keypoints import advance
from common.messages import RobotState, UserCommand
from common.scene import load_scene
from services.inference.config import OBSERVATIONS, PRESETS, InferenceConfig, preset
from services.inference.estimator import GoalEstimator
from services.inference.observation import boltzmann_likelihood, rewards
from services.inference.progress import KeypointProgress, keypoint_poses

SCENE = load_scene()
KP, KQ, COUNTS = keypoint_poses(SCENE)


def trajectories():
    first = np.cumsum([0] + COUNTS[:-1])
    return [(KP[f : f + c], KQ[f : f + c]) for f, c in zip(first, COUNTS)]


def random_walk(rng: np.random.Generator, n: int = 400):
    """Poses wandering from the start pose toward random keypoints (so many get reached)."""
    p = np.array(SCENE.start_pose.position, float)
    q = np.array(SCENE.start_pose.orientation, float)
    target = KP[rng.integers(len(KP))]
    for _ in range(n):
        if rng.random() < 0.02:
            target = KP[rng.integers(len(KP))]
        p = p + 0.004 * (target - p) / max(np.linalg.norm(target - p), 1e-9) + rng.normal(0, 0.002, 3)
        q = q + rng.normal(0, 0.01, 4)
        q /= np.linalg.norm(q)
        yield p, q


@pytest.mark.parametrize("seed", range(5))
def test_progress_follows_the_shared_keypoint_rule_for_every_grasp(seed):
    tol_m, tol_rad, bypass = 0.02, math.radians(10.0), 0.03
    progress = KeypointProgress(KP, KQ, COUNTS, tol_m, tol_rad, bypass)
    index = [0] * len(COUNTS)
    advanced = 0
    for p, q in random_walk(np.random.default_rng(seed)):
        flat = progress.advance(p, q)
        for x, (kp, kq) in enumerate(trajectories()):
            index[x] = advance(p, q, kp, kq, index[x], tol_m, tol_rad, bypass)
        np.testing.assert_array_equal(flat - progress.first, index)
        advanced += sum(index)
    assert advanced > 0  # the walk did reach keypoints
    progress.reset()
    np.testing.assert_array_equal(progress.index, progress.first)


@pytest.mark.parametrize("observation", ["keypoint", "mixture", "either"])
def test_the_likelihoods_are_the_boltzmann_of_rewards_toward_each_next_keypoint(observation):
    cfg = InferenceConfig(
        observation=observation, keypoint_weight=0.6, keypoint_lag_s=0.0, beta=300.0, relative_rewards=False, lapse=0.0
    )
    est = GoalEstimator(SCENE, cfg)
    reference = KeypointProgress(
        KP, KQ, COUNTS, cfg.keypoint_position_tol, cfg.keypoint_angle_tol, cfg.keypoint_bypass_radius
    )
    rng = np.random.default_rng(1)
    for k, (p, q) in enumerate(random_walk(rng, 150)):
        action = int(rng.integers(len(ActionSet())))
        lik = est.likelihood(p, q, action, 1.0)
        index = reference.advance(p, q)
        full = boltzmann_likelihood(rewards(p, q, KP, KQ, est.actions.twists, cfg.dt, cfg.w_rot), action, cfg.beta)
        toward_kp, toward_grasp = full[index], full[reference.last]
        if observation == "keypoint":
            expected = toward_kp
        elif observation == "mixture":
            expected = 0.6 * toward_kp + 0.4 * toward_grasp
        else:  # states goal by goal: [keypoint styles, grasp styles]
            expected = np.zeros(2 * len(index))
            expected[est._styles[0]], expected[est._styles[1]] = toward_kp, toward_grasp
        np.testing.assert_allclose(lik, expected, rtol=1e-9, atol=1e-300)


def test_either_folds_its_two_states_per_grasp_into_the_belief():
    est = GoalEstimator(SCENE, InferenceConfig(observation="either"))
    assert est.hmm.n_states == 2 * len(est.grasp_ids)
    p, q = np.array([0.65, 0.05, 0.85]), np.array([0.0, 0.0, 0.0, 1.0])
    state = RobotState(gripper_pose=to_pose(p, q))
    for k in range(30):
        belief = est.observe(UserCommand(twist=(0.0, 0.1, -0.05, 0.0, 0.0, 0.0), active=True, seq=k + 1), state)
    assert len(belief.grasp_probabilities) == len(est.grasp_ids)
    assert math.isclose(sum(belief.grasp_probabilities), 1.0, rel_tol=1e-9)
    for goal, prob in zip(belief.goal_ids, belief.goal_probabilities):
        mine = [g for gid, g in zip(belief.grasp_ids, belief.grasp_probabilities) if gid.startswith(goal + "/")]
        assert math.isclose(sum(mine), prob, rel_tol=1e-9, abs_tol=1e-12)


def test_a_held_action_counts_for_less_than_new_choices():
    """hold_weight < 1: the same action pressed again moves the belief less than at 1."""
    p, q = np.array([0.65, 0.0, 0.88]), np.array([0.0, 0.0, 0.0, 1.0])
    state = RobotState(gripper_pose=to_pose(p, q))
    entropies = []
    for hold in (1.0, 0.1):
        est = GoalEstimator(SCENE, InferenceConfig(hold_weight=hold))
        for k in range(10):
            belief = est.observe(UserCommand(twist=(0.0, -0.1, 0.0, 0.0, 0.0, 0.0), active=True, seq=k + 1), state)
        entropies.append(belief.entropy)
    assert entropies[1] > entropies[0] + 0.1


def test_the_lag_scores_against_the_keypoint_seen_a_reaction_time_ago():
    est = GoalEstimator(SCENE, InferenceConfig(observation="keypoint", keypoint_lag_s=0.2))
    p0, q0 = np.array([0.65, 0.0, 0.88]), np.array([0.0, 0.0, 0.0, 1.0])
    assert est.lagged_pose(p0, q0, 1_000_000_000)[0] is p0
    p1 = p0 + 0.01
    assert est.lagged_pose(p1, q0, 1_100_000_000)[0] is p0  # 0.1 s later: still the first
    assert est.lagged_pose(p1 + 0.01, q0, 1_200_000_000)[0] is p0  # exactly 0.2 s after it
    assert est.lagged_pose(p1 + 0.02, q0, 1_300_000_000)[0] is p1
    assert est.lagged_pose(p0, q0, 0)[0] is p0  # unstamped: the pose itself


@pytest.mark.parametrize(
    "field, value",
    [
        ("observation", "nearest"),
        ("keypoint_weight", 1.5),
        ("keypoint_weight", -0.1),
        ("keypoint_position_tol", -0.01),
        ("keypoint_angle_tol", 4.0),
        ("keypoint_bypass_radius", math.nan),
        ("keypoint_lag_s", -0.1),
        ("keypoint_lag_s", 3.0),
        ("hold_weight", 1.5),
        ("hold_weight", -0.5),
    ],
)
def test_bad_new_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        InferenceConfig(**{field: value})


def test_presets_keep_the_paper_literal_model_available():
    paper = preset("paper")
    assert (paper.beta, paper.observation, paper.t_grasp, paper.t_goal, paper.hold_weight) == (
        1.0,
        "grasp",
        0.01,
        0.0,
        1.0,
    )
    assert preset("default") == InferenceConfig()
    assert preset("paper", beta=2.0).beta == 2.0
    assert set(PRESETS) >= {"default", "paper", "v1"} and InferenceConfig().observation in OBSERVATIONS
    with pytest.raises(ValueError, match="preset"):
        preset("nonsense")
    # the grasp model ignores every keypoint setting: the paper's estimator is unchanged by them
    a = GoalEstimator(SCENE, paper)
    b = GoalEstimator(SCENE, dataclasses.replace(paper, keypoint_weight=0.1, keypoint_lag_s=1.0))
    assert a.progress is None and b.progress is None


def test_service_flags_override_the_preset_and_bad_values_name_the_field():
    import argparse

    from services.inference.node import add_args, config_from_args

    parser = argparse.ArgumentParser()
    add_args(parser)
    assert config_from_args(parser.parse_args([])) == InferenceConfig()
    paper = config_from_args(parser.parse_args(["--preset", "paper"]))
    assert paper == preset("paper")
    mixed = config_from_args(
        parser.parse_args(["--preset", "paper", "--observation", "keypoint", "--hold-weight", "0.5"])
    )
    assert (mixed.beta, mixed.observation, mixed.hold_weight) == (1.0, "keypoint", 0.5)
    with pytest.raises(ValueError, match="keypoint_lag_s"):
        config_from_args(parser.parse_args(["--keypoint-lag", "-1"]))
    absolute = config_from_args(parser.parse_args(["--no-relative-rewards", "--lapse", "0.2"]))
    assert absolute.relative_rewards is False and absolute.lapse == 0.2


@pytest.mark.parametrize("observation", ["grasp", "keypoint"])
def test_relative_rewards_are_the_boltzmann_of_rewards_over_the_best_actions(observation):
    cfg = InferenceConfig(observation=observation, relative_rewards=True, beta=8.0, keypoint_lag_s=0.0, lapse=0.0)
    est = GoalEstimator(SCENE, cfg)
    reference = KeypointProgress(
        KP, KQ, COUNTS, cfg.keypoint_position_tol, cfg.keypoint_angle_tol, cfg.keypoint_bypass_radius
    )
    rng = np.random.default_rng(2)
    for p, q in random_walk(rng, 100):
        action = int(rng.integers(len(ActionSet())))
        r = rewards(p, q, KP, KQ, est.actions.twists, cfg.dt, cfg.w_rot)  # (M, U)
        index = reference.advance(p, q) if observation == "keypoint" else reference.last
        r = r[index]
        scaled = r / np.maximum(r.max(axis=1, keepdims=True), cfg.relative_least_m)
        expected = np.exp(cfg.beta * scaled[:, action]) / np.exp(cfg.beta * scaled).sum(axis=1)
        np.testing.assert_allclose(est.likelihood(p, q, action), expected, rtol=1e-9)
    # far from and close to the target, the best action toward it is almost sure at beta 8
    model = est.rewards
    grasp_p = KP[reference.last[0]]
    far, near = (
        model.relative_likelihood(grasp_p - np.array([d, 0.0, 0.0]), KQ[reference.last[0]], 0, 8.0)[0]
        for d in (0.3, 0.01)
    )
    assert far > 0.99 and near > 0.99


def test_relative_rewards_must_be_a_bool():
    with pytest.raises(ValueError, match="relative_rewards"):
        InferenceConfig(relative_rewards=1)


def test_a_lapse_bounds_what_one_wrong_press_costs():
    """At a grasp pose with rotation left, a press away from it is the worst action there: without
    a lapse it costs the grasp ~3 beta nats; with lapse e its likelihood stays >= e / |U|."""
    grasp = KeypointProgress(KP, KQ, COUNTS, 0.02, 0.17, 0.03).last[0]
    p, q = KP[grasp], np.array([0.0, 0.0, 0.3, 0.954])
    for lapse in (0.0, 0.1):
        est = GoalEstimator(SCENE, InferenceConfig(observation="grasp", lapse=lapse))
        liks = [est.likelihood(p, q, a)[0] for a in range(len(ActionSet()))]
        worst = min(liks)
        if lapse:
            assert worst >= lapse / len(liks)
            assert math.isclose(sum(liks), 1.0, rel_tol=1e-9)  # still a distribution over U
        else:
            assert worst < 1e-3
