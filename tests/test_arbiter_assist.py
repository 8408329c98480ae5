"""The assistive controller core: u_r lowers the expected distance to the next keypoints,
straight-line candidates never overshoot, keypoints advance in order to the grasp, and no
goal above the threshold means no u_r."""

from __future__ import annotations

import numpy as np
import pytest

from common.keypoints import bypassed
from hypothesis import given, settings
from hypothesis import strategies as st

from common.geometry import ActionSet, pose_arrays, pose_distance, quat_angle, quat_exp, tau, to_pose
from common.messages import Belief, Pose
from common.scene import grasp_ids, load_scene
from services.arbiter.assist import AssistiveController, straight_line_twist
from services.arbiter.config import ArbiterConfig

SCENE = load_scene()
IDS = grasp_ids(SCENE)
GOALS = [o.id for o in SCENE.objects]
KEYPOINTS = {f"{o.id}/{g.id}": g.keypoints for o in SCENE.objects for g in o.grasps}


def belief_for(grasp_probs: dict[str, float]) -> Belief:
    """A belief with the given grasp probabilities (the rest 0) and Eq. 1 goal sums."""
    p = np.array([grasp_probs.get(i, 0.0) for i in IDS])
    goal_p = [float(sum(p[k] for k, i in enumerate(IDS) if i.split("/")[0] == g)) for g in GOALS]
    return Belief(
        grasp_ids=IDS,
        grasp_probabilities=[float(x) for x in p],
        goal_ids=GOALS,
        goal_probabilities=goal_p,
        most_likely_goal=GOALS[int(np.argmax(goal_p))],
    )


def random_belief(rng: np.random.Generator, goal: str, goal_p: float) -> Belief:
    """goal gets goal_p split by a Dirichlet over its grasps; the rest spread over the others."""
    own = [i for i in IDS if i.startswith(goal + "/")]
    others = [i for i in IDS if i not in own]
    probs = dict(zip(own, goal_p * rng.dirichlet(np.ones(len(own)))))
    probs.update(zip(others, (1.0 - goal_p) * rng.dirichlet(np.ones(len(others)))))
    return belief_for(probs)


def expected_distance(ctrl: AssistiveController, goal: str, weights: list[float], p, q) -> float:
    """E = sum_x p(x|goal) dist((p, q), k_x), recomputed from the scene and the controller's
    keypoint indices (independently of the controller's own arithmetic)."""
    total = 0.0
    for w, gid in zip(weights, [i for i in IDS if i.startswith(goal + "/")]):
        kp, kq = pose_arrays(KEYPOINTS[gid][ctrl.keypoint_index(gid)].pose)
        total += w * float(pose_distance(p, q, kp, kq))
    return total


positions = st.tuples(st.floats(0.3, 1.0), st.floats(-0.6, 0.6), st.floats(0.6, 1.3))
quaternions = st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=300, deadline=None)
@given(
    position=positions,
    quat=quaternions,
    goal=st.sampled_from(GOALS),
    goal_p=st.floats(0.51, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_u_r_decreases_the_expected_distance(position, quat, goal, goal_p, seed):
    ctrl = AssistiveController(SCENE)
    p = np.array(position)
    q = np.array(quat) / np.linalg.norm(quat)
    decision = ctrl.plan(random_belief(np.random.default_rng(seed), goal, goal_p), to_pose(p, q))
    assert decision is not None and decision.target_goal == goal
    w = decision.grasp_distribution
    before = expected_distance(ctrl, goal, w, p, q)
    p1, q1 = tau(p, q, decision.u_r, ArbiterConfig().dt)
    after = expected_distance(ctrl, goal, w, p1, q1)
    assert before == pytest.approx(decision.expected_distance, abs=1e-9)
    assert after == pytest.approx(decision.expected_distance_after, abs=1e-9)
    assert after < before - 1e-5  # a real step of progress (full speed gives ~1e-3 m)
    # No unit action of U does better than the chosen u_r.
    for u in ActionSet().twists:
        pu, qu = tau(p, q, u, ArbiterConfig().dt)
        assert after <= expected_distance(ctrl, goal, w, pu, qu) + 1e-12


def test_u_r_respects_the_speed_limits_and_candidates():
    rng = np.random.default_rng(0)
    ctrl = AssistiveController(SCENE)
    for _ in range(200):
        ctrl.reset()
        p = rng.uniform([0.3, -0.6, 0.6], [1.0, 0.6, 1.3])
        q = rng.normal(size=4)
        d = ctrl.plan(random_belief(rng, str(rng.choice(GOALS)), 0.8), to_pose(p, q / np.linalg.norm(q)))
        assert np.linalg.norm(d.u_r[:3]) <= 0.10 + 1e-12
        assert np.linalg.norm(d.u_r[3:]) <= 0.50 + 1e-12
        assert sum(d.grasp_distribution) == pytest.approx(1.0)


def test_straight_line_twist_saturates_far_away_and_lands_exactly_when_close():
    p, q = np.array([0.5, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0])
    far_q = quat_exp(np.array([0.0, 0.0, 1.0]))  # 1 rad of yaw
    u = straight_line_twist(p, q, p + [0.3, 0.4, 0.0], far_q, 0.01, 0.1, 0.5)
    assert np.linalg.norm(u[:3]) == pytest.approx(0.1)
    assert u[:3] / 0.1 == pytest.approx([0.6, 0.8, 0.0])
    assert u[3:] == pytest.approx([0.0, 0.0, 0.5])
    # Closer than one step (1 mm, 0.005 rad at full speed): one dt lands on the keypoint.
    near_p, near_q = p + [0.0003, -0.0004, 0.0002], quat_exp(np.array([0.001, 0.002, -0.003]))
    u = straight_line_twist(p, q, near_p, near_q, 0.01, 0.1, 0.5)
    p1, q1 = tau(p, q, u, 0.01)
    assert p1 == pytest.approx(near_p, abs=1e-12)
    assert float(quat_angle(q1, near_q)) < 1e-9


@pytest.mark.parametrize("grasp", IDS)
def test_u_r_alone_passes_every_keypoint_in_order_and_reaches_the_grasp(grasp):
    cfg = ArbiterConfig()
    ctrl = AssistiveController(SCENE, cfg)
    belief = belief_for({grasp: 0.9, IDS[(IDS.index(grasp) + 3) % len(IDS)]: 0.1})
    keypoints = KEYPOINTS[grasp]
    p, q = pose_arrays(SCENE.start_pose)
    # Bound: the polyline length at full speed plus the rotation at full angular speed, x1.5.
    points = [p] + [pose_arrays(k.pose)[0] for k in keypoints]
    length = sum(np.linalg.norm(b - a) for a, b in zip(points, points[1:]))
    turn = float(quat_angle(q, pose_arrays(keypoints[-1].pose)[1]))
    bound = int(1.5 * (length / (cfg.linear_speed * cfg.dt) + turn / (cfg.angular_speed * cfg.dt))) + 10
    seen = [0]
    for step in range(bound):
        decision = ctrl.plan(belief, to_pose(p, q))
        i = ctrl.keypoint_index(grasp)
        if i != seen[-1]:
            # It advanced one keypoint, and only once that keypoint was within tolerance or
            # behind the gripper on the demonstrated line (common.keypoints).
            assert i == seen[-1] + 1
            kp, kq = pose_arrays(keypoints[seen[-1]].pose)
            within = (
                np.linalg.norm(p - kp) <= cfg.keypoint_position_tol
                and float(quat_angle(q, kq)) <= cfg.keypoint_angle_tol
            )
            line = np.array([pose_arrays(k.pose)[0] for k in keypoints])
            assert within or bypassed(p, line, seen[-1], cfg.keypoint_bypass_radius)
            seen.append(i)
        assert decision.remaining_keypoints == list(k.pose for k in keypoints[i:])
        gp, gq = pose_arrays(keypoints[-1].pose)
        if np.linalg.norm(p - gp) < 1e-3 and float(quat_angle(q, gq)) < np.radians(1.0):
            break
        p, q = tau(p, q, decision.u_r, cfg.dt)
    else:
        pytest.fail(f"{grasp}: not at the grasp after {bound} steps (at {p}, index {seen})")
    assert seen == list(range(len(keypoints)))
    assert decision.most_likely_grasp == grasp


@pytest.mark.parametrize("goal_p", [0.5, 0.49, 0.4])
def test_no_goal_above_the_threshold_means_no_u_r(goal_p):
    ctrl = AssistiveController(SCENE)
    rest = (1.0 - goal_p) / 3
    belief = belief_for({"A/front": goal_p, "B/front": rest, "C/front": rest, "D/front": rest})
    assert ctrl.plan(belief, SCENE.start_pose) is None
    low = AssistiveController(SCENE, ArbiterConfig(threshold=goal_p - 0.01))
    assert low.plan(belief, SCENE.start_pose).target_goal == "A"


def test_progress_resets_on_goal_change_but_survives_a_gap():
    ctrl = AssistiveController(SCENE)
    a = belief_for({"A/front": 0.9, "B/front": 0.1})
    b = belief_for({"B/front": 0.9, "A/front": 0.1})
    none = belief_for({"A/front": 0.4, "B/front": 0.3, "C/front": 0.3})
    approach = KEYPOINTS["A/front"][0].pose
    ctrl.plan(a, approach)
    assert ctrl.keypoint_index("A/front") == 1
    assert ctrl.plan(none, SCENE.start_pose) is None
    assert ctrl.plan(a, SCENE.start_pose).remaining_keypoints == [k.pose for k in KEYPOINTS["A/front"][1:]]
    assert ctrl.plan(b, SCENE.start_pose).target_goal == "B"
    assert ctrl.plan(a, SCENE.start_pose).remaining_keypoints == [k.pose for k in KEYPOINTS["A/front"]]
    ctrl.plan(a, approach)
    ctrl.reset()
    assert ctrl.target_goal is None and ctrl.keypoint_index("A/front") == 0


def test_grasp_distribution_is_normalized_within_the_goal():
    ctrl = AssistiveController(SCENE)
    d = ctrl.plan(belief_for({"D/front": 0.3, "D/top": 0.2, "D/right": 0.1, "A/front": 0.4}), SCENE.start_pose)
    assert d.grasp_ids == ["D/front", "D/top", "D/right"]
    assert d.grasp_distribution == pytest.approx([0.5, 1 / 3, 1 / 6])
    assert d.most_likely_grasp == "D/front"


def test_unplannable_inputs_give_no_decision():
    ctrl = AssistiveController(SCENE)
    a = belief_for({"A/front": 0.9, "B/front": 0.1})
    assert ctrl.plan(a, Pose((float("nan"), 0.0, 1.0))) is None
    assert ctrl.plan(a, Pose((0.5, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0))) is None
    unknown = Belief(
        grasp_ids=["Z/top"], grasp_probabilities=[1.0], goal_ids=["Z"], goal_probabilities=[1.0], most_likely_goal="Z"
    )
    assert ctrl.plan(unknown, SCENE.start_pose) is None
    nan_goal = Belief(
        grasp_ids=IDS,
        grasp_probabilities=[0.0] * 8,
        goal_ids=GOALS,
        goal_probabilities=[float("nan"), 0.9, 0.0, 0.0],
        most_likely_goal="B",
    )
    assert ctrl.plan(nan_goal, SCENE.start_pose) is None
    # No valid mass on the goal's grasps: the goal's grasps are weighed alike.
    flat = Belief(
        grasp_ids=IDS,
        grasp_probabilities=[0.0] * 8,
        goal_ids=GOALS,
        goal_probabilities=[0.0, 0.9, 0.0, 0.0],
        most_likely_goal="B",
    )
    assert ctrl.plan(flat, SCENE.start_pose).grasp_distribution == [0.5, 0.5]
