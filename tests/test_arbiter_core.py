"""The arbiter core: blend or pass-through, fallback to teleoperation, stale user input,
gripper edges, and a finite, limited output whatever arrives."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from common import codec
from common.messages import AssistPlan, Belief, Pose, RobotCommand, RobotState, UserCommand
from common.scene import load_scene
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from tests.test_arbiter_assist import belief_for

SCENE = load_scene()
MS = 1_000_000
U_H = (0.05, -0.02, 0.0, 0.0, 0.1, 0.0)
TARGET_A = belief_for({"A/front": 0.6, "A/top": 0.2, "B/front": 0.2})
NO_GOAL = belief_for({"A/front": 0.45, "B/front": 0.3, "C/front": 0.25})


def state(stamp_ms: float, seq: int = 1, **kw) -> RobotState:
    return RobotState(seq=seq, stamp_ns=int(stamp_ms * MS), gripper_pose=kw.pop("pose", SCENE.start_pose), **kw)


def user(stamp_ms: float, seq: int = 1, twist=U_H, gripper="none") -> UserCommand:
    return UserCommand(seq=seq, stamp_ns=int(stamp_ms * MS), twist=twist, gripper=gripper, active=True)


def stamped(b: Belief, stamp_ms: float, seq: int = 1) -> Belief:
    return msgspec.structs.replace(b, stamp_ns=int(stamp_ms * MS), seq=seq)


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, 0.99])
def test_with_a_target_the_command_is_the_blend(alpha):
    arb = Arbiter(SCENE, ArbiterConfig(alpha=alpha))
    cmd, plan = arb.step(state(1000, seq=42), user(995, seq=7), stamped(TARGET_A, 995))
    assert plan.target_goal == "A" and not plan.fallback and plan.fallback_reason is None
    u_r = np.array(plan.u_r)
    assert np.linalg.norm(u_r) > 0.05
    assert np.array(cmd.twist) == pytest.approx(alpha * u_r + (1 - alpha) * np.array(U_H), abs=1e-12)
    assert plan.u_star == cmd.twist and plan.u_h == U_H and plan.alpha == cmd.alpha == alpha
    assert (cmd.state_seq, cmd.stamp_ns, cmd.user_seq) == (42, 1000 * MS, 7)
    assert plan.stamp_ns == 1000 * MS
    assert plan.grasp_ids == ["A/front", "A/top"] and plan.grasp_distribution == pytest.approx([0.75, 0.25])
    assert plan.most_likely_grasp == "A/front"
    assert len(plan.remaining_keypoints) == 3


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, 0.99])
def test_below_the_threshold_the_user_passes_through_or_is_scaled_literally(alpha):
    cmd, plan = Arbiter(SCENE, ArbiterConfig(alpha=alpha)).step(state(1000), user(995), stamped(NO_GOAL, 995))
    assert cmd.twist == U_H and plan.u_r is None and plan.target_goal is None and not plan.fallback
    assert plan.grasp_ids == [] and plan.remaining_keypoints == [] and plan.most_likely_grasp is None
    literal = Arbiter(SCENE, ArbiterConfig(alpha=alpha, literal_blend=True))
    cmd, plan = literal.step(state(1000), user(995), stamped(NO_GOAL, 995))
    assert np.array(cmd.twist) == pytest.approx((1 - alpha) * np.array(U_H), abs=1e-15)
    assert plan.u_r is None


@pytest.mark.parametrize(
    "belief, alive, reason",
    [
        (stamped(TARGET_A, 1000 - 201), True, "belief_stale"),
        (stamped(TARGET_A, 995), False, "inference_gone"),
        (None, True, "no_belief"),
    ],
)
def test_fallback_is_pure_teleoperation_and_says_why(belief, alive, reason):
    arb = Arbiter(SCENE, ArbiterConfig(alpha=0.99, literal_blend=True))
    cmd, plan = arb.step(state(1000), user(995), belief, inference_alive=alive)
    assert plan.fallback and plan.fallback_reason == reason
    assert cmd.twist == U_H and plan.u_star == U_H  # not scaled by (1 - alpha) either
    assert plan.u_r is None and plan.target_goal is None


def test_a_belief_exactly_at_the_timeout_is_still_used():
    _, plan = Arbiter(SCENE).step(state(1000), user(995), stamped(TARGET_A, 800))
    assert not plan.fallback and plan.target_goal == "A"


def test_a_stale_user_command_means_no_input_and_no_gripper_request():
    arb = Arbiter(SCENE, ArbiterConfig(alpha=0.5))
    cmd, plan = arb.step(state(1000), user(1000 - 201, gripper="close"), stamped(NO_GOAL, 995))
    assert cmd.twist == (0.0,) * 6 and cmd.gripper == "none" and plan.u_h == (0.0,) * 6
    cmd, plan = arb.step(state(1000), None, stamped(TARGET_A, 995))
    assert plan.u_h == (0.0,) * 6 and cmd.user_seq == 0
    assert np.array(cmd.twist) == pytest.approx(0.5 * np.array(plan.u_r))  # alpha u_r + 0


def test_a_user_stamp_from_another_clock_ages_from_when_it_was_first_seen():
    arb = Arbiter(SCENE)
    wall = user(1.7e12)  # a live source stamping wall time, far ahead of the sim clock
    assert arb.step(state(1000), wall, stamped(NO_GOAL, 1000))[0].twist == U_H
    assert arb.step(state(1200), wall, stamped(NO_GOAL, 1200))[0].twist == U_H
    assert arb.step(state(1201), wall, stamped(NO_GOAL, 1201))[0].twist == (0.0,) * 6
    newer = user(1.7e12 + 10, seq=2)
    assert arb.step(state(1202), newer, stamped(NO_GOAL, 1202))[0].twist == U_H


def test_a_gripper_request_is_forwarded_once_per_user_command():
    arb = Arbiter(SCENE)
    press = user(995, seq=3, gripper="close")
    sent = [arb.step(state(1000 + t, seq=10 + t), press, stamped(NO_GOAL, 995))[0].gripper for t in range(5)]
    assert sent == ["close", "none", "none", "none", "none"]
    # A new command with the same request is a new press; a fallback does not stop it.
    again = user(1005, seq=4, gripper="close")
    assert arb.step(state(1006, seq=16), again, None)[0].gripper == "close"
    assert arb.step(state(1007, seq=17), again, None)[0].gripper == "none"
    opened = user(1008, seq=5, gripper="open")
    assert arb.step(state(1009, seq=18), opened, stamped(TARGET_A, 1008))[0].gripper == "open"


def test_while_an_object_is_held_there_is_no_target():
    cmd, plan = Arbiter(SCENE, ArbiterConfig(alpha=0.99)).step(
        state(1000, held_object="A"), user(995), stamped(TARGET_A, 995)
    )
    assert plan.target_goal is None and plan.u_r is None and cmd.twist == U_H


def test_alpha_is_settable_and_checked():
    arb = Arbiter(SCENE, ArbiterConfig(alpha=0.25))
    assert arb.alpha == 0.25
    arb.set_alpha(0.99)
    cmd, plan = arb.step(state(1000), user(995), stamped(TARGET_A, 995))
    assert cmd.alpha == plan.alpha == 0.99
    assert np.array(cmd.twist) == pytest.approx(0.99 * np.array(plan.u_r) + 0.01 * np.array(U_H))
    for bad in (-0.1, 1.1, math.nan, None):
        with pytest.raises(ValueError, match=r"alpha.*\[0, 1\]"):
            arb.set_alpha(bad)  # type: ignore[arg-type]
    assert arb.alpha == 0.99


def test_reset_starts_a_new_trial_and_forgets_the_plan():
    arb = Arbiter(SCENE)
    approach = SCENE.objects[0].grasps[0].keypoints[0].pose
    _, plan = arb.step(state(1000, pose=approach), user(995), stamped(TARGET_A, 995))
    assert len(plan.remaining_keypoints) == 2  # the approach keypoint is reached
    arb.reset(trial_id=7)
    _, plan = arb.step(state(2000), user(1995), stamped(TARGET_A, 1995))
    assert plan.trial_id == 7 and len(plan.remaining_keypoints) == 3
    arb.step(state(2001, pose=approach), user(1996, seq=2), stamped(TARGET_A, 1996))
    arb.reset_plan()
    assert arb.controller.target_goal is None and arb.trial_id == 7


NAN, BIG = float("nan"), 1e9
HOSTILE_TWISTS = [
    (NAN,) * 6,
    (BIG, -BIG, BIG, BIG, 0.0, -BIG),
    (0.0, 0.0, float("inf"), 0.0, 0.0, 0.0),
    (1e308, 1e308, 1e308, 1e308, 1e308, 1e308),
    (0.3, 0.0, 0.0, 0.0, 0.0, 2.0),
]
HOSTILE_POSES = [
    Pose((NAN, 0.0, 1.0)),
    Pose((BIG, BIG, -BIG), (0.0, 0.0, 0.0, 1.0)),
    Pose((0.5, 0.0, 1.0), (1e-300, 0.0, 0.0, 0.0)),
    Pose((0.5, 0.0, 1.0), (BIG, 0.0, 0.0, BIG)),
    SCENE.start_pose,
]
HOSTILE_BELIEFS = [
    stamped(TARGET_A, 995),
    stamped(
        Belief(
            grasp_ids=["A/front", "A/top"],
            grasp_probabilities=[NAN, BIG],
            goal_ids=["A"],
            goal_probabilities=[BIG],
            most_likely_goal="A",
        ),
        995,
    ),
    stamped(
        Belief(
            grasp_ids=[], grasp_probabilities=[], goal_ids=["A", "B"], goal_probabilities=[0.9], most_likely_goal="A"
        ),
        995,
    ),
]


@pytest.mark.parametrize("twist", HOSTILE_TWISTS)
@pytest.mark.parametrize("pose", HOSTILE_POSES)
@pytest.mark.parametrize("belief", HOSTILE_BELIEFS)
@pytest.mark.parametrize("alpha", [0.0, 0.5, 0.99])
def test_the_output_is_finite_and_within_the_limits_whatever_arrives(twist, pose, belief, alpha):
    arb = Arbiter(SCENE, ArbiterConfig(alpha=alpha))
    cmd, plan = arb.step(state(1000, pose=pose), user(995, twist=twist), belief)
    for u in (cmd.twist, plan.u_h, plan.u_star) + ((plan.u_r,) if plan.u_r is not None else ()):
        u = np.array(u)
        assert np.all(np.isfinite(u))
        assert np.linalg.norm(u[:3]) <= 0.10 * (1 + 1e-12)
        assert np.linalg.norm(u[3:]) <= 0.50 * (1 + 1e-12)
    # What leaves passes the rig's own decoders (finite floats, probabilities in [0, 1]).
    assert codec.decode(codec.encode(cmd), RobotCommand) == cmd
    assert codec.decode(codec.encode(plan), AssistPlan) == plan


def test_an_oversized_user_twist_keeps_its_direction():
    cmd, _ = Arbiter(SCENE).step(state(1000), user(995, twist=(0.3, 0.4, 0.0, 0.0, 0.0, -2.0)), stamped(NO_GOAL, 995))
    assert cmd.twist == pytest.approx((0.06, 0.08, 0.0, 0.0, 0.0, -0.5))


def test_a_simulator_reset_into_another_trial_restarts_the_plan():
    arb = Arbiter(SCENE)
    approach = SCENE.objects[0].grasps[0].keypoints[0].pose
    _, plan = arb.step(state(1000, pose=approach, trial_id=3), user(995), stamped(TARGET_A, 995))
    assert len(plan.remaining_keypoints) == 2
    _, plan = arb.step(state(1010, trial_id=3), user(1005), stamped(TARGET_A, 1005))
    assert len(plan.remaining_keypoints) == 2  # same trial: progress kept
    _, plan = arb.step(state(10, trial_id=4), user(5), stamped(TARGET_A, 5))
    assert len(plan.remaining_keypoints) == 3 and plan.trial_id == 4


def test_prepare_computes_u_r_once_so_the_next_user_command_only_blends():
    arb = Arbiter(SCENE, ArbiterConfig(alpha=0.5))
    s, b = state(1000), stamped(TARGET_A, 995)
    arb.prepare(s, b)
    calls = []
    original = arb.controller.plan
    arb.controller.plan = lambda *a: calls.append(a) or original(*a)  # count, do not change
    cmd, plan = arb.step(s, user(1000), b)
    assert calls == [] and plan.u_r is not None  # answered with the prepared u_r
    arb.step(state(1010, seq=2), user(1010), b)  # a new state: plan again
    assert len(calls) == 1
