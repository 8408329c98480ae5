"""A simulated operator: a model of a person grasping the instructed object.

It answers every RobotState with a UserCommand (the lockstep protocol), but like a person it
changes its mind only every ``decision_period_s`` of message time, and each decision sees
the arm as it was ``reaction_delay_s`` earlier. A decision:

1. advances along the chosen grasp's keypoints (approach, pre-grasp, grasp) when the arm is
   within tolerance of the current one or a later one;
2. at the grasp pose, closes the gripper (and, if the object is not held ``confirm_s``
   later, reopens and tries again);
3. may hand over control: if the arm's own motion (``applied_twist``, not explained by the
   operator's own command) heads toward the target, it withholds input with the
   probability of the visualization condition it sees; when the display shows the goal, it
   only trusts assistance aimed at its own object;
4. otherwise picks an action of the modal action set U by a noisy Boltzmann-rational rule
   toward the keypoint (``OperatorConfig`` documents the rule), switching modes first when
   the action belongs to the other mode (one active tick, counted in ``mode_switches``).

All randomness comes from one seeded numpy Generator, so the same seed and the same states
give the same command stream.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np

from common.geometry import ActionSet, pose_arrays, pose_distance, quat_angle, quat_conj, quat_log, quat_mul, tau
from common.keypoints import advance
from common.messages import ZERO_TWIST, AssistPlan, RobotState, Scene, UserCommand
from services.input.operator_config import OperatorConfig
from services.input.source import Modal

__all__ = ["SimulatedOperator", "OperatorConfig"]


class _Seen(NamedTuple):
    """What the operator remembers of one state: when, where the gripper was, how the arm
    moved, and what the operator itself had commanded for the tick that produced it."""

    stamp_ns: int
    pose: object  # common.messages.Pose, converted to arrays only when a decision needs it
    applied: tuple
    own: tuple


def _rotation_error(q: np.ndarray, q_target: np.ndarray) -> np.ndarray:
    """Rotation vector (base_link) taking q to q_target: tau turns by exp(w dt) * q."""
    return quat_log(quat_mul(q_target, quat_conj(q)))


class SimulatedOperator:
    """See the module docstring. ``scene`` gives the objects' grasps; ``seed`` the Generator."""

    name = "simulated"

    def __init__(self, scene: Scene, config: OperatorConfig | None = None, seed: int = 0) -> None:
        self.scene = scene
        self.config = c = config or OperatorConfig()
        self.rng = np.random.default_rng(seed)
        self.modal = Modal(linear_speed=c.linear_speed, angular_speed=c.angular_speed)
        self.actions = ActionSet(c.linear_speed, c.angular_speed)
        self._unit = self.actions.twists
        self._speed = np.array([c.linear_speed] * 3 + [c.angular_speed] * 3)
        self._objects = {obj.id: obj for obj in scene.objects}
        self._seen: deque[_Seen] = deque()
        self._last_stamp = -1
        self._last_trial = 0
        self._own = ZERO_TWIST
        self.object: str | None = None
        self.condition = "none"
        self.grasp: str | None = None
        self._keypoints: list[tuple[np.ndarray, np.ndarray]] = []
        self.keypoint_index = 0
        self.phase = "idle"  # idle | reaching | closing | done
        self.attempts = 0
        self.handovers = 0
        self._handing_over = False  # hand-over is sustained while the assistance keeps working
        self._next_decision: int | None = None
        self._action: int | None = None
        self._deflection: list[float] = [0.0] * 6
        self._quiet_until = 0
        self._closed_at = 0

    # --- trials ---
    def instruct(self, object_id: str, condition: str = "none") -> None:
        """Start a trial: grasp ``object_id`` under visualization ``condition``. Picks one of
        the object's grasps at random and starts from its first keypoint."""
        if object_id not in self._objects:
            raise ValueError(f"object_id: {object_id!r} is not in the scene (objects: {', '.join(self._objects)})")
        grasps = self._objects[object_id].grasps
        grasp = grasps[int(self.rng.integers(len(grasps)))]
        self.object, self.condition, self.grasp = object_id, condition, f"{object_id}/{grasp.id}"
        self._keypoints = [pose_arrays(kp.pose) for kp in grasp.keypoints]
        self._kp = np.array([k[0] for k in self._keypoints])
        self._kq = np.array([k[1] for k in self._keypoints])
        self.keypoint_index, self.attempts, self.handovers = 0, 0, 0
        self._handing_over = False
        self.phase, self._action, self._next_decision = "reaching", None, None

    def stop(self) -> None:
        """End the trial: no more input until the next ``instruct``."""
        self.object, self.phase, self._action = None, "idle", None

    @property
    def target(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(position, quaternion) of the keypoint the operator is heading for, if any."""
        if self.object is None or self.phase != "reaching":
            return None
        return self._keypoints[self.keypoint_index]

    @property
    def done(self) -> bool:
        """True once the gripper closed at the grasp pose and the object is held."""
        return self.phase == "done"

    # --- the per-state answer ---
    def command(self, state: RobotState, plan: AssistPlan | None = None) -> UserCommand:
        """The command answering ``state`` (state_seq and stamp_ns copied from it)."""
        t = state.stamp_ns
        if t < self._last_stamp or state.trial_id != self._last_trial:
            # The simulator was reset (a new trial, or its clock restarted): what was seen
            # before is void, and the person reacts to the new scene after the delay again.
            self._seen.clear()
            self._next_decision, self._action = None, None
        self._last_stamp, self._last_trial = t, state.trial_id
        self._remember(state)
        deflection = self._tick(state, plan, t)
        cmd = self.modal.command(deflection, self.name, state_seq=state.seq, stamp_ns=t)
        self._own = cmd.twist
        return cmd

    def _remember(self, state: RobotState) -> None:
        self._seen.append(_Seen(state.stamp_ns, state.gripper_pose, state.applied_twist, self._own))
        horizon = state.stamp_ns - int(self.config.reaction_delay_s * 1e9)
        while len(self._seen) >= 2 and self._seen[1].stamp_ns <= horizon:
            self._seen.popleft()

    def _tick(self, state: RobotState, plan: AssistPlan | None, t: int) -> list[float] | None:
        """Deflection for this tick (None: no motion)."""
        c = self.config
        if self.phase in ("idle", "done"):
            return None
        if self.phase == "closing":
            if t - self._closed_at >= int(c.confirm_s * 1e9):
                if state.held_object == self.object:
                    self.phase = "done"
                else:  # missed: open again and keep adjusting
                    self.modal.request_gripper("open")
                    self.phase, self._next_decision = "reaching", t + int(c.reaction_delay_s * 1e9)
            return None
        if self._next_decision is None:  # first state of the trial: react after the delay
            self._next_decision = t + int(c.reaction_delay_s * 1e9)
        if t >= self._next_decision:
            self._next_decision += int(c.decision_period_s * 1e9)
            self._next_decision = max(self._next_decision, t + 1)
            self._decide(plan, t)
            if self.phase != "reaching":
                return None
        if t < self._quiet_until or self._action is None:
            return None
        return self._deflection

    # --- decisions ---
    def _decide(self, plan: AssistPlan | None, t: int) -> None:
        c = self.config
        seen = self._seen[0]
        p, q = pose_arrays(seen.pose)
        last = len(self._keypoints) - 1
        # Past every keypoint the arm is at (the assistant may have carried it past several,
        # or it started there): a person heads for what comes next, never back.
        for j in range(last, self.keypoint_index - 1, -1):
            if self._within(p, q, self._keypoints[j], c.waypoint_tolerance_m, c.waypoint_tolerance_rad):
                self.keypoint_index = min(j + 1, last)
                break
        self.keypoint_index = advance(p, q, self._kp, self._kq, self.keypoint_index, c.waypoint_tolerance_m,
                                      c.waypoint_tolerance_rad, c.bypass_radius_m)
        target = self._keypoints[self.keypoint_index]
        if self.keypoint_index == last and self._within(p, q, target, c.grasp_tolerance_m, c.grasp_tolerance_rad):
            self.modal.request_gripper("close")
            self.phase, self._closed_at, self._action = "closing", t, None
            self.attempts += 1
            return
        if self._hands_over(seen, p, q, target, plan):
            self.handovers += 1
            self._action = None
            return
        self._choose(p, q, target, t)

    @staticmethod
    def _within(p: np.ndarray, q: np.ndarray, target: tuple[np.ndarray, np.ndarray], tol_m: float,
                tol_rad: float) -> bool:
        return bool(np.linalg.norm(target[0] - p) <= tol_m and quat_angle(q, target[1]) <= tol_rad)

    def _fractions(self, p: np.ndarray, q: np.ndarray, target: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """Fine speed of each of the 12 actions: slower along axes with little error left."""
        c = self.config
        error = np.abs(np.concatenate([target[0] - p, _rotation_error(q, target[1])]))
        per_axis = np.clip(error / (self._speed * c.fine_horizon_s), c.fine_min_fraction, 1.0)
        return np.repeat(per_axis, 2)

    def _choose(self, p: np.ndarray, q: np.ndarray, target: tuple[np.ndarray, np.ndarray], t: int) -> None:
        c = self.config
        fractions = self._fractions(p, q, target)
        twists = self._unit * fractions[:, None]
        d0 = pose_distance(p, q, target[0], target[1], c.w_rot)
        p1, q1 = tau(p, q, twists, c.decision_period_s)
        reward = d0 - pose_distance(p1, q1, target[0], target[1], c.w_rot)
        best = float(np.max(reward))
        scale = best if best > 1e-12 else float(np.max(np.abs(reward))) or 1.0
        utility = reward / scale
        other = 6 if self.modal.mode == "position" else 0
        utility[other:other + 6] -= c.switch_cost
        z = c.beta * (utility - np.max(utility))
        prob = np.exp(z)
        prob /= prob.sum()
        action = int(self.rng.choice(12, p=prob))
        if ActionSet.mode_of(action) != self.modal.mode:
            self.modal.toggle_mode()
            self._quiet_until = t + max(int(c.mode_switch_s * 1e9), 1)
        self._action = action
        self._deflection = [0.0] * 6
        self._deflection[action // 2] = (1.0 if action % 2 == 0 else -1.0) * float(fractions[action])

    def _hands_over(self, seen: _Seen, p: np.ndarray, q: np.ndarray, target: tuple[np.ndarray, np.ndarray],
                    plan: AssistPlan | None) -> bool:
        """Withhold input this decision? Only while the arm moves toward the target by itself.

        Letting go happens with the condition's probability; once let go, the operator stays
        hands-off with ``handover_persistence`` per decision while the arm keeps making progress
        on its own: a person who relinquishes control leaves the stick alone for a while rather
        than flicking it every decision (which would also count as many new user actions)."""
        c = self.config
        if not self._assistance_works(seen, p, q, target, plan):
            self._handing_over = False
        else:
            keep = c.handover_persistence if self._handing_over else c.handover(self.condition)
            self._handing_over = bool(self.rng.random() < keep)
        return self._handing_over

    def _assistance_works(self, seen: _Seen, p: np.ndarray, q: np.ndarray, target: tuple[np.ndarray, np.ndarray],
                          plan: AssistPlan | None) -> bool:
        """Is the arm moving toward the target by itself, under assistance the operator may trust?"""
        c = self.config
        if c.handover(self.condition) <= 0.0:
            return False
        if plan is None or plan.u_r is None or plan.alpha <= 0.0:
            # Nothing assists: the arm cannot be moving by itself, whatever IK near a joint
            # limit makes of the operator's own command. (The plan stands in for what a person
            # feels through the stick: whether something else is steering.)
            return False
        if self.condition != "none" and plan.target_goal not in (None, self.object):
            return False  # the display shows the assistant going for another object
        applied = np.asarray(seen.applied, float)
        if np.max(np.abs(applied - np.asarray(seen.own, float)) / self._speed) <= c.assist_threshold:
            return False  # the arm only does what the operator itself asked for
        d0 = pose_distance(p, q, target[0], target[1], c.w_rot)
        p1, q1 = tau(p, q, applied, c.decision_period_s)
        progress = (d0 - pose_distance(p1, q1, target[0], target[1], c.w_rot)) / (c.linear_speed * c.decision_period_s)
        return bool(progress >= c.handover_min_progress)
