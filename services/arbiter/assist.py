"""The assistive controller (paper, "Belief State Updating and Action Selection"; the brief,
"The assistance, decided"), as a core with no I/O.

When some goal's probability exceeds the threshold, the assistant targets it: u_r is the
candidate twist u that minimises the expected distance

    E(u) = sum_x p(x | goal) * dist(tau(s, u), k_x)

over the goal's grasps x, where k_x is the next unreached keypoint of grasp x's
expert-demonstrated trajectory (approach, pre-grasp, grasp). The candidates are the 12 unit
actions of U, for each grasp the straight-line twist to its next keypoint (saturated at the
speed limits, and never past the keypoint), and standing still. Each grasp's keypoint index
advances when the gripper is within tolerance of its current keypoint; the final keypoint
(the grasp) stays the target once reached. The progress resets on ``reset`` (a new trial, a
successful grasp) and when the target goal changes to another goal; a goal that drops below
the threshold and comes back keeps its progress, so a flickering belief does not drag the
gripper back to the approach keypoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.geometry import ActionSet, pose_arrays, pose_distance, quat_angle, quat_conj, quat_mul, tau
from common.messages import Belief, Pose, Scene
from services.arbiter.config import ArbiterConfig

__all__ = ["AssistDecision", "AssistiveController", "rotation_vector", "straight_line_twist"]


@dataclass(frozen=True, eq=False)
class AssistDecision:
    """What the assistant decided for one state.

    ``grasp_ids``: the target goal's grasps ("<object>/<grasp>", scene order) and
    ``grasp_distribution`` p(x | goal) over them (sums to 1). ``remaining_keypoints``: the
    most likely grasp's keypoints from its next unreached one to the grasp. ``u_r``: the
    chosen twist (6,). ``expected_distance``: E before the move (m), ``expected_distance_after``
    E(u_r), for progress displays and tests.
    """

    target_goal: str
    grasp_ids: list[str]
    grasp_distribution: list[float]
    most_likely_grasp: str
    remaining_keypoints: list[Pose]
    u_r: np.ndarray
    expected_distance: float = 0.0
    expected_distance_after: float = 0.0


@dataclass(frozen=True)
class _Trajectory:
    """One grasp's expert-demonstrated keypoints as arrays, plus the scene poses."""

    grasp_id: str
    p: np.ndarray  # (n, 3)
    q: np.ndarray  # (n, 4)
    poses: tuple[Pose, ...]


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, |angle| <= pi) of the unit quaternion ``r`` (x, y, z, w),
    taking the shorter way round (q and -q are the same rotation)."""
    r = np.asarray(r, float)
    r = r if r[3] >= 0.0 else -r
    s = float(np.linalg.norm(r[:3]))
    if s < 1e-12:
        return 2.0 * r[:3] / max(r[3], 1e-12)  # small-angle limit of angle / sin(angle / 2)
    return r[:3] * (2.0 * np.arctan2(s, r[3]) / s)


def straight_line_twist(p: np.ndarray, q: np.ndarray, pk: np.ndarray, qk: np.ndarray, dt: float,
                        linear_speed: float, angular_speed: float) -> np.ndarray:
    """The twist that moves pose (p, q) straight toward keypoint (pk, qk): the linear part
    along pk - p, the angular part about the axis of qk * q^-1. Each part reaches the keypoint
    in exactly one ``dt`` when it is closer than one step at full speed (no overshoot), and is
    otherwise saturated at its speed limit."""
    v = (np.asarray(pk, float) - p) / dt
    w = rotation_vector(quat_mul(qk, quat_conj(q))) / dt
    return np.concatenate([_saturate(v, linear_speed), _saturate(w, angular_speed)])


def _saturate(x: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(x))
    return x * (limit / n) if n > limit else x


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
        p, q = pose
        if target != self._goal:
            self._goal = target
            self._index = {t.grasp_id: 0 for t in self._goals[target]}
        trajectories = self._goals[target]
        weights = self._grasp_distribution(belief, trajectories)
        self._advance(p, q, trajectories)

        idx = [self._index[t.grasp_id] for t in trajectories]
        kp = np.array([t.p[i] for t, i in zip(trajectories, idx)])
        kq = np.array([t.q[i] for t, i in zip(trajectories, idx)])
        c = self.config
        order = np.argsort(-weights, kind="stable")
        lines = [straight_line_twist(p, q, kp[j], kq[j], c.dt, c.linear_speed, c.angular_speed) for j in order]
        candidates = np.vstack([np.array(lines), self._fixed])
        pn, qn = tau(p, q, candidates, c.dt)
        d = pose_distance(pn[:, None, :], qn[:, None, :], kp[None], kq[None], c.w_rot)  # (candidates, grasps)
        expected = d @ weights
        best = int(np.argmin(expected))

        ml = int(np.argmax(weights))
        best_traj = trajectories[ml]
        return AssistDecision(
            target_goal=target,
            grasp_ids=[t.grasp_id for t in trajectories],
            grasp_distribution=[float(w) for w in weights],
            most_likely_grasp=best_traj.grasp_id,
            remaining_keypoints=list(best_traj.poses[idx[ml]:]),
            u_r=candidates[best].copy(),
            expected_distance=float(pose_distance(p, q, kp, kq, c.w_rot) @ weights),
            expected_distance_after=float(expected[best]),
        )

    def _target(self, belief: Belief) -> str | None:
        """The most probable goal if its probability exceeds the threshold and the scene knows it.

        Judged on ``goal_probabilities`` (Eq. 1) with this controller's threshold, so the
        threshold is the arbiter's setting; at 0.5 this is the belief's ``inferred_goal``."""
        probs = np.asarray(belief.goal_probabilities, float)
        if probs.size == 0 or probs.size != len(belief.goal_ids) or not np.all(np.isfinite(probs)):
            return None
        best = int(np.argmax(probs))
        goal = belief.goal_ids[best]
        return goal if probs[best] > self.config.threshold and goal in self._goals else None

    @staticmethod
    def _grasp_distribution(belief: Belief, trajectories: list[_Trajectory]) -> np.ndarray:
        """p(x | goal): the belief's grasp probabilities of the goal's grasps, normalized within
        the goal; uniform when the belief gives them no (valid) mass."""
        by_id = dict(zip(belief.grasp_ids, belief.grasp_probabilities))
        w = np.array([by_id.get(t.grasp_id, 0.0) for t in trajectories], float)
        w = np.where(np.isfinite(w) & (w > 0.0), w, 0.0)
        total = w.sum()
        return w / total if total > 0.0 else np.full(len(trajectories), 1.0 / len(trajectories))

    def _advance(self, p: np.ndarray, q: np.ndarray, trajectories: list[_Trajectory]) -> None:
        c = self.config
        for t in trajectories:
            i = self._index[t.grasp_id]
            while i < len(t.poses) - 1 and _reached(p, q, t.p[i], t.q[i], c):
                i += 1
            self._index[t.grasp_id] = i


def _reached(p: np.ndarray, q: np.ndarray, pk: np.ndarray, qk: np.ndarray, c: ArbiterConfig) -> bool:
    return bool(np.linalg.norm(pk - p) <= c.keypoint_position_tol and quat_angle(q, qk) <= c.keypoint_angle_tol)


def _trajectory(grasp_id: str, keypoints: list) -> _Trajectory:
    arrays = [pose_arrays(k.pose) for k in keypoints]
    q = np.array([a[1] / np.linalg.norm(a[1]) for a in arrays])
    return _Trajectory(grasp_id, np.array([a[0] for a in arrays]), q, tuple(k.pose for k in keypoints))


def _pose(pose: Pose) -> tuple[np.ndarray, np.ndarray] | None:
    """(p, unit q) of a gripper pose, or None when it is not finite or q is degenerate."""
    p, q = pose_arrays(pose)
    n = float(np.linalg.norm(q))
    if not (np.all(np.isfinite(p)) and np.isfinite(n) and n > 1e-6):
        return None
    return p, q / n
