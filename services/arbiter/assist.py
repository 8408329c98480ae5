"""The assistive controller (paper, "Belief State Updating and Action Selection"; the brief,
"The assistance, decided"), as a core with no I/O.

When some goal's probability exceeds the threshold, the assistant targets it: u_r is the
candidate twist u that minimises the expected distance

    E(u) = sum_x p(x | goal) * dist(tau(s, u), k_x)

over the goal's grasps x, where k_x is the next unreached keypoint of grasp x's
expert-demonstrated trajectory (approach, pre-grasp, grasp). The candidates are the 12 unit
actions of U, for each grasp the straight-line twist to its next keypoint (saturated at the
speed limits, and never past the keypoint), and standing still. Each grasp's keypoint index
advances when the gripper is within tolerance of its current keypoint, or has bypassed it: it
lies past the keypoint along the demonstrated segment to the next one, within
``keypoint_bypass_radius`` of that segment's line (common.keypoints, the rule the simulated
operator follows too). The final keypoint
(the grasp) stays the target once reached. The progress resets on ``reset`` (a new trial, a
successful grasp) and when the target goal changes to another goal; a goal that drops below
the threshold and comes back keeps its progress, so a flickering belief does not drag the
gripper back to the approach keypoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import ActionSet, pose_arrays, quat_conj, quat_exp, quat_log, quat_mul
from common import quat_math as qm
from common.keypoints import advance
from common.messages import Belief, Pose, Scene
from services.arbiter.config import ArbiterConfig

__all__ = ["AssistDecision", "AssistiveController", "straight_line_twist"]


@dataclass(frozen=True, eq=False)
class AssistDecision:
    """What the assistant decided for one state.

    ``grasp_ids``: the target goal's grasps ("<object>/<grasp>", scene order) and
    ``grasp_distribution`` p(x | goal) over them (sums to 1). ``remaining_keypoints``: the
    most likely grasp's keypoints from its next unreached one to the grasp. ``u_r``: the
    chosen twist, six floats. ``expected_distance``: E before the move (m), ``expected_distance_after``
    E(u_r), for progress displays and tests.
    """

    target_goal: str
    grasp_ids: list[str]
    grasp_distribution: list[float]
    most_likely_grasp: str
    remaining_keypoints: list[Pose]
    u_r: tuple[float, ...]
    expected_distance: float = 0.0
    expected_distance_after: float = 0.0


@dataclass(frozen=True)
class _Trajectory:
    """One grasp's expert-demonstrated keypoints as arrays, plus the scene poses."""

    grasp_id: str
    p: np.ndarray  # (n, 3)
    q: np.ndarray  # (n, 4)
    poses: tuple[Pose, ...]
    p_list: tuple[tuple[float, float, float], ...]  # p and q as float tuples, for the scalar path
    q_list: tuple[tuple[float, float, float, float], ...]


def straight_line_twist(
    p: np.ndarray, q: np.ndarray, pk: np.ndarray, qk: np.ndarray, dt: float, linear_speed: float, angular_speed: float
) -> np.ndarray:
    """The twist that moves pose (p, q) straight toward keypoint (pk, qk): the linear part
    along pk - p, the angular part about the axis of qk * q^-1. Each part reaches the keypoint
    in exactly one ``dt`` when it is closer than one step at full speed (no overshoot), and is
    otherwise saturated at its speed limit. Broadcasts over keypoints (pk (m, 3), qk (m, 4))."""
    return _straight_lines(p, np.asarray(pk, float), quat_mul(qk, quat_conj(q)), dt, linear_speed, angular_speed)


def _straight_lines(
    p: np.ndarray, pk: np.ndarray, r: np.ndarray, dt: float, linear_speed: float, angular_speed: float
) -> np.ndarray:
    """straight_line_twist given r = qk * q^-1, the rotation still to go."""
    v = (pk - p) / dt
    w = quat_log(r) / dt
    return np.concatenate([_saturate(v, linear_speed), _saturate(w, angular_speed)], axis=-1)


def _saturate(x: np.ndarray, limit: float) -> np.ndarray:
    n = np.sqrt(np.sum(x * x, axis=-1, keepdims=True))
    return x * np.where(n > limit, limit / np.where(n > limit, n, 1.0), 1.0)


class AssistiveController:
    """Chooses u_r toward the expert keypoints of the inferred goal's grasps."""

    def __init__(self, scene: Scene, config: ArbiterConfig | None = None) -> None:
        self.config = config or ArbiterConfig()
        c = self.config
        self._goals: dict[str, list[_Trajectory]] = {}
        for obj in scene.objects:
            self._goals[obj.id] = [_trajectory(f"{obj.id}/{g.id}", g.keypoints) for g in obj.grasps]
        # Standing still comes last: on a tie the moving candidates win (argmin takes the first).
        self._fixed = np.vstack([ActionSet(c.linear_speed, c.angular_speed).twists, np.zeros((1, 6))])
        self._fixed_turn = quat_exp(self._fixed[:, 3:] * c.dt)  # their rotation over one dt, fixed
        self._fixed_list = [tuple(u) for u in self._fixed.tolist()]
        self._fixed_turn_list = [tuple(r) for r in self._fixed_turn.tolist()]
        self._fixed_reach = [qm.reach(u, c.dt, c.w_rot) for u in self._fixed_list]
        self._goal: str | None = None
        self._index: dict[str, int] = {}

    # --- progress ---
    def reset(self) -> None:
        """Forget the target and every keypoint reached (a new trial or a completed grasp)."""
        self._goal = None
        self._index = {}

    @property
    def target_goal(self) -> str | None:
        """The goal whose keypoint progress is being tracked (the last one targeted)."""
        return self._goal

    def keypoint_index(self, grasp_id: str) -> int:
        """Index of grasp ``grasp_id``'s next unreached keypoint (0 when not tracked)."""
        return self._index.get(grasp_id, 0)

    # --- the decision ---
    def plan(self, belief: Belief, gripper_pose: Pose) -> AssistDecision | None:
        """u_r for the gripper at ``gripper_pose`` under ``belief``, or None when no goal
        exceeds the threshold (or the inputs cannot be planned on: unknown goal, a pose that
        is not finite)."""
        target = self._target(belief)
        pose = _pose(gripper_pose)
        if target is None or pose is None:
            return None
        pt, qt = pose
        if target != self._goal:
            self._goal = target
            self._index = {t.grasp_id: 0 for t in self._goals[target]}
        trajectories = self._goals[target]
        w = self._grasp_distribution(belief, trajectories)
        self._advance(pt, qt, trajectories)

        c = self.config
        idx = [self._index[t.grasp_id] for t in trajectories]
        # Scalar arithmetic (common.quat_math): with ~16 candidates and 2-3 grasps, numpy's
        # per-call overhead cost more than the numbers (this runs on every state).
        kps = [t.p_list[i] for t, i in zip(trajectories, idx)]
        kqs = [t.q_list[i] for t, i in zip(trajectories, idx)]
        q_inv = qm.conj(qt)
        rs = [qm.mul(kq, q_inv) for kq in kqs]  # the rotation still to go, per grasp
        order = sorted(range(len(w)), key=lambda k: -w[k])  # stable: the likeliest grasp's line first on ties
        lines = [qm.straight_line(pt, kps[k], rs[k], c.dt, c.linear_speed, c.angular_speed) for k in order]
        candidates = lines + self._fixed_list
        turns = [qm.exp_rotvec(u[3:], c.dt) for u in lines] + self._fixed_turn_list
        reaches = [qm.reach(u, c.dt, c.w_rot) for u in lines] + self._fixed_reach
        kq_conjs = [qm.conj(kq) for kq in kqs]
        before = sum(wk * (qm.dist3(kp, pt) + c.w_rot * qm.angle(r)) for wk, kp, r in zip(w, kps, rs))
        # the first of equal minima of E over the candidates
        best, after = qm.best_candidate(pt, qt, candidates, turns, reaches, kps, kq_conjs, w, c.dt, c.w_rot, before)

        ml = max(range(len(w)), key=w.__getitem__)  # the first of equal maxima, as np.argmax
        best_traj = trajectories[ml]
        return AssistDecision(
            target_goal=target,
            grasp_ids=[t.grasp_id for t in trajectories],
            grasp_distribution=w,
            most_likely_grasp=best_traj.grasp_id,
            remaining_keypoints=list(best_traj.poses[idx[ml] :]),
            u_r=candidates[best],
            expected_distance=float(before),
            expected_distance_after=after,
        )

    def _target(self, belief: Belief) -> str | None:
        """The most probable goal if its probability exceeds the threshold and the scene knows it.

        Judged on ``goal_probabilities`` (Eq. 1) with this controller's threshold, so the
        threshold is the arbiter's setting; at 0.5 this is the belief's ``inferred_goal``."""
        probs = [float(x) for x in belief.goal_probabilities]
        if not probs or len(probs) != len(belief.goal_ids) or not all(map(math.isfinite, probs)):
            return None
        best = max(range(len(probs)), key=probs.__getitem__)  # the first of equal maxima, as np.argmax
        goal = belief.goal_ids[best]
        return goal if probs[best] > self.config.threshold and goal in self._goals else None

    @staticmethod
    def _grasp_distribution(belief: Belief, trajectories: list[_Trajectory]) -> list[float]:
        """p(x | goal): the belief's grasp probabilities of the goal's grasps, normalized within
        the goal; uniform when the belief gives them no (valid) mass."""
        by_id = dict(zip(belief.grasp_ids, belief.grasp_probabilities))
        w = [float(by_id.get(t.grasp_id, 0.0)) for t in trajectories]
        w = [x if math.isfinite(x) and x > 0.0 else 0.0 for x in w]
        total = sum(w)
        return [x / total for x in w] if total > 0.0 else [1.0 / len(trajectories)] * len(trajectories)

    def _advance(self, p: qm.Vec3, q: qm.Quat, trajectories: list[_Trajectory]) -> None:
        c = self.config
        for t in trajectories:
            self._index[t.grasp_id] = advance(
                p,
                q,
                t.p_list,
                t.q_list,
                self._index[t.grasp_id],
                c.keypoint_position_tol,
                c.keypoint_angle_tol,
                c.keypoint_bypass_radius,
            )


def _trajectory(grasp_id: str, keypoints: list) -> _Trajectory:
    arrays = [pose_arrays(k.pose) for k in keypoints]
    q = np.array([a[1] / np.linalg.norm(a[1]) for a in arrays])
    p = np.array([a[0] for a in arrays])
    return _Trajectory(
        grasp_id,
        p,
        q,
        tuple(k.pose for k in keypoints),
        tuple(tuple(v) for v in p.tolist()),
        tuple(tuple(v) for v in q.tolist()),
    )


def _pose(pose: Pose) -> tuple[qm.Vec3, qm.Quat] | None:
    """(p, unit q) of a gripper pose as float tuples, or None when it is not finite or q is
    degenerate (|q| as np.linalg.norm computes it, to the bit)."""
    p = tuple(map(float, pose.position))
    x, y, z, w = map(float, pose.orientation)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (all(map(math.isfinite, p)) and math.isfinite(n) and n > 1e-6):
        return None
    return p, (x / n, y / n, z / n, w / n)  # type: ignore[return-value]
