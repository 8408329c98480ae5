"""GoalEstimator on the default scene: straight-line approaches infer their goal before
halfway and keep it; the Belief it fills; transition-only ticks; resets; config errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common import codec
from common.geometry import to_pose
from common.messages import Belief, Pose, RobotState, UserCommand
from common.scene import grasp_ids, load_scene
from services.inference.approach import ModalOperator, noisy_approach, straight_line
from services.inference.config import DEFAULT_BETA, InferenceConfig
from services.inference.estimator import GoalEstimator

SCENE = load_scene()
GRASPS = grasp_ids(SCENE)


def command(twist, seq: int = 1, active: bool = True, **kw) -> UserCommand:
    return UserCommand(twist=tuple(float(x) for x in twist), active=active, seq=seq, **kw)


def state_at(p, q) -> RobotState:
    return RobotState(gripper_pose=to_pose(np.asarray(p), np.asarray(q)))


@pytest.mark.parametrize("orient_first", [True, False], ids=["rotate-first", "rotate-last"])
@pytest.mark.parametrize("grasp", range(len(GRASPS)), ids=GRASPS)
def test_a_straight_line_approach_infers_its_goal_before_halfway_and_keeps_it(grasp, orient_first):
    est = GoalEstimator(SCENE)
    goal = est.goal_ids.index(GRASPS[grasp].split("/")[0])
    steps = straight_line(SCENE, grasp, ModalOperator(orient_first=orient_first), est.actions, est.config.dt)
    inferred_at = None
    for k, step in enumerate(steps):
        belief = est.observe(command(step.twist, seq=k + 1), state_at(step.p, step.q))
        if inferred_at is None and belief.goal_probabilities[goal] > 0.5:
            inferred_at = step.progress
            assert belief.inferred_goal == est.goal_ids[goal]
        if inferred_at is not None:
            assert belief.goal_probabilities[goal] > 0.5, f"lost at {step.progress:.2f} of the way"
    assert inferred_at is not None and inferred_at < 0.5


def test_noisy_approaches_mostly_infer_their_goal_by_the_end():
    est = GoalEstimator(SCENE)
    rng = np.random.default_rng(0)
    right = 0
    for grasp in range(len(GRASPS)):
        est.reset()
        op = ModalOperator(orient_first=bool(grasp % 2), direction_noise=0.3, lapse=0.05)
        for step in noisy_approach(SCENE, grasp, op, est.actions, est.config.dt, rng):
            belief = est.observe(command(step.twist), state_at(step.p, step.q))
        right += belief.inferred_goal == GRASPS[grasp].split("/")[0]
    assert right == len(GRASPS)


def test_the_belief_carries_the_update_and_its_provenance():
    est = GoalEstimator(SCENE)
    est.reset(trial_id=7)
    user = command((0.0, 0.1, 0.0, 0.0, 0.0, 0.0), seq=42, state_seq=17, stamp_ns=123_456)
    belief = est.observe(user, RobotState(gripper_pose=SCENE.start_pose))
    assert belief.grasp_ids == GRASPS and belief.goal_ids == ["A", "B", "C", "D"]
    assert belief.observed_action == 2  # +y: toward the mug A
    assert (belief.user_seq, belief.state_seq, belief.trial_id, belief.stamp_ns) == (42, 17, 7, 123_456)
    assert sum(belief.grasp_probabilities) == pytest.approx(1.0, abs=1e-12)
    sums = [
        sum(belief.grasp_probabilities[i] for i, g in enumerate(GRASPS) if g.startswith(goal + "/"))
        for goal in belief.goal_ids
    ]
    np.testing.assert_allclose(belief.goal_probabilities, sums, atol=1e-15)
    assert belief.most_likely_goal == "A" and belief.goal_probabilities[0] > 0.25
    p = np.array(belief.grasp_probabilities)
    assert belief.entropy == pytest.approx(-(p * np.log(p)).sum())
    assert 0.0 < belief.latency_us < 1e5
    assert est.belief() is belief  # no update
    decoded = codec.decode(codec.encode(belief), Belief)  # valid on the wire ([0, 1], finite)
    assert decoded.goal_probabilities == belief.goal_probabilities


def test_the_prior_belief_infers_nothing():
    belief = GoalEstimator(SCENE).belief()
    np.testing.assert_allclose(belief.goal_probabilities, 0.25)
    assert belief.inferred_goal is None and belief.observed_action is None
    # uniform over 4 goals, split over 2, 2, 1, 3 grasps
    p = np.array([1 / 8, 1 / 8, 1 / 8, 1 / 8, 1 / 4, 1 / 12, 1 / 12, 1 / 12])
    assert belief.entropy == pytest.approx(-(p * np.log(p)).sum())


@pytest.mark.parametrize(
    "user",
    [
        command((0.1, 0, 0, 0, 0, 0), active=False),  # no input this tick
        command((0.0, 0, 0, 0, 0, 0), gripper="close"),  # a gripper press alone
        command((0.001, 0, 0, 0, 0, 0)),  # inside the dead band
    ],
    ids=["inactive", "gripper-only", "dead-band"],
)
def test_ticks_without_an_action_apply_the_transition_only(user):
    est = GoalEstimator(SCENE, InferenceConfig(t_grasp=0.2))
    state = RobotState(gripper_pose=SCENE.start_pose)
    est.observe(command((0.0, 0.1, 0, 0, 0, 0)), state)
    before = np.array(est.hmm.belief)
    belief = est.observe(user, state)
    assert belief.observed_action is None
    # the HMM's states (two per grasp with the "either" model) moved by the transition alone
    np.testing.assert_allclose(est.hmm.belief, before @ est.hmm.transition_matrix(), atol=1e-15)


def test_reset_returns_to_the_prior_with_the_new_trial():
    est = GoalEstimator(SCENE)
    for _ in range(50):
        est.observe(command((0.0, 0.1, 0, 0, 0, 0)), RobotState(gripper_pose=SCENE.start_pose))
    assert est.belief().inferred_goal == "A"
    est.reset(trial_id=3)
    assert est.belief().inferred_goal is None and est.belief().trial_id == 3
    np.testing.assert_allclose(est.belief().goal_probabilities, 0.25)


def test_non_unit_gripper_quaternions_are_scored_like_unit_ones():
    est = GoalEstimator(SCENE)
    twist = (0.0, 0.0, 0.0, 0.0, 0.5, 0.0)
    a = est.observe(command(twist), RobotState(gripper_pose=Pose((0.6, 0.0, 0.9), (0.0, 0.3, 0.0, 0.954))))
    est.reset()
    q = np.array([0.0, 0.3, 0.0, 0.954]) * 1.0007
    b = est.observe(command(twist), RobotState(gripper_pose=Pose((0.6, 0.0, 0.9), tuple(q))))
    np.testing.assert_allclose(a.grasp_probabilities, b.grasp_probabilities, rtol=1e-12)


@pytest.mark.parametrize(
    "field, value",
    [
        ("t_grasp", -0.1),
        ("t_goal", 1.5),
        ("beta", -1.0),
        ("beta", math.inf),
        ("w_rot", -0.1),
        ("linear_speed", 0.0),
        ("angular_speed", -1.0),
        ("dt", 0.0),
        ("dt", 2.0),
        ("belief_floor", 0.5),
        ("min_fraction", 1.5),
    ],
)
def test_bad_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        InferenceConfig(**{field: value})


def test_t_grasp_plus_t_goal_above_one_is_refused():
    with pytest.raises(ValueError, match="t_grasp \\+ t_goal"):
        InferenceConfig(t_grasp=0.7, t_goal=0.4)


def test_config_defaults_are_the_studys():
    c = InferenceConfig()
    assert (c.t_grasp, c.t_goal, c.dt) == (0.01, 0.0, 0.02)
    assert c.beta == DEFAULT_BETA > 1.0  # calibrated, not the literal 1
