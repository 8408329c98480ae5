"""The inference core: user commands and robot states in, Beliefs out, no I/O.

The zenoh node and the in-process batch simulations both step this class. A grasp x is the
gripper pose of its final keypoint (the grasp itself), in the scene's order, goal by goal
(``common.scene.grasp_ids``). Per user command (the brief):

- active, with a twist that matches an action of U (``ActionSet.nearest``): the rewards at the
  state's gripper pose, the Boltzmann likelihood of that action, and the forward step (Eq. 5);
- inactive, or no matching action (a gripper press alone, a stick inside the dead band): the
  transition only. Gripper presses are not observations.

Time, not messages: each command counts for the time it covers, so the evidence per second of
the same motion does not depend on the rate commands arrive at (a simulated operator answers
every 10 ms state, a gamepad publishes every 20 ms). The Boltzmann model and T_grasp, T_goal
are defined for one nominal control period ``dt`` (InferenceConfig); a command covering
``covered`` seconds counts as k = covered / dt such periods of the same action: its likelihood
is raised to k (log-likelihood times k) and the transition before it runs over k nominal steps
(GraspHMM, a per-second hazard). ``covered`` comes from ``UserCommand.stamp_ns`` (message
time: the simulated operator copies the state's sim-time stamp, the publisher stamps live and
replayed commands with wall time), by these rules (``covered_s``):

- the first command after construction or ``reset`` (no previous stamp): the nominal dt;
- an unstamped command (stamp 0, a core stepped by hand): dt, and the clock is not moved;
- otherwise the time since the previous stamp, at most ``max_gap`` (0.1 s): a longer gap
  counts as max_gap (robot_sim stops the arm 0.1 s after the last command, so no command
  drove it for longer; the time in between was not seen);
- the same stamp again (a re-delivered or repeated command): 0 s, the belief is unchanged;
- an earlier stamp (the clock restarted: robot_sim restarted, a wall clock stepped back): dt,
  and timing restarts from it.

Commands without an observation (inactive, no matching action) advance the clock too: their
transition covers their time. With stamps exactly dt apart (a 50 Hz source) every k is 1 and
the estimator is the per-step HMM of the paper.

Observation models (``InferenceConfig.observation``): "grasp" scores the action by the paper's
reward toward each grasp's pose; "keypoint" toward each grasp's next unreached keypoint
(services/inference/progress.py, advanced at the pose of every observed command, back to the
first on ``reset``); "mixture" mixes the two likelihoods (before raising to k). The keypoint
models run one RewardModel over every keypoint of the scene (M states) and pick each grasp's
columns, so they cost little more than the grasp model.

Beyond the paper (each a setting, off in the "paper" preset): ``relative_rewards`` divides
each state's rewards by its best action's before the Boltzmann; ``lapse`` mixes in a uniform
slip; ``hold_weight`` weighs a command repeating the previous command's action (a held stick)
less than a new choice: its likelihood is raised to hold_weight * k instead of k (the
transition still covers its whole time); ``evidence_ramp_s`` (off by default) spreads a new
choice's weight over its first seconds instead of its first command
(``observation.evidence_weight``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence

import numpy as np

from common.quat_math import pairwise_sum
from common.messages import Belief, RobotState, Scene, UserCommand
from common.scene import grasp_ids
from services.inference.config import InferenceConfig
from services.inference.hmm import GraspHMM
from services.inference.observation import evidence_weight
from services.inference.progress import KeypointProgress, keypoint_poses
from services.inference.reward_model import RewardModel

__all__ = ["GoalEstimator", "INFERRED_ABOVE"]

#: A position or quaternion: an array or plain floats (the estimator passes float tuples).
Vector = np.ndarray | Sequence[float]


#: A goal is inferred (and assisted toward) when its probability exceeds this (the paper).
INFERRED_ABOVE = 0.5


class GoalEstimator:
    """HMM goal inference over the grasps of ``scene`` (paper Eqs. 1-5)."""

    def __init__(self, scene: Scene, config: InferenceConfig | None = None) -> None:
        self.config = config = config or InferenceConfig()
        self.scene = scene
        self.actions = config.actions
        self.grasp_ids = grasp_ids(scene)
        self.goal_ids = [obj.id for obj in scene.objects]
        grasps = [g for obj in scene.objects for g in obj.grasps]
        grasp_p = np.array([g.keypoints[-1].pose.position for g in grasps], dtype=float)
        grasp_q = np.array([g.keypoints[-1].pose.orientation for g in grasps], dtype=float)
        counts = [len(obj.grasps) for obj in scene.objects]
        either = config.observation == "either"
        self.hmm = GraspHMM(
            [2 * c for c in counts] if either else counts, config.t_grasp, config.t_goal, floor=config.belief_floor
        )
        #: "either": the HMM states of grasp x are (_styles[0][x], keypoint) and (_styles[1][x], grasp);
        #: _order puts [keypoint likelihoods, grasp likelihoods] into the HMM's state order.
        self._styles: tuple[np.ndarray, np.ndarray] | None = None
        if either:
            first = np.cumsum([0] + counts[:-1])
            within = np.concatenate([np.arange(c) for c in counts])
            goal = np.repeat(np.arange(len(counts)), counts)
            self._styles = (2 * first[goal] + within, 2 * first[goal] + np.asarray(counts)[goal] + within)
            self._order = np.argsort(np.concatenate(self._styles))
            self._style_pairs = list(zip(self._styles[0].tolist(), self._styles[1].tolist()))
            self._order_list = self._order.tolist()
        self.rewards = RewardModel(grasp_p, grasp_q, self.actions.twists, config.dt, config.w_rot)
        #: The keypoint models' rewards over every keypoint and each grasp's progress (else None).
        self.keypoint_rewards: RewardModel | None = None
        self.progress: KeypointProgress | None = None
        if config.observation != "grasp":
            kp, kq, counts = keypoint_poses(scene)
            self.keypoint_rewards = RewardModel(kp, kq, self.actions.twists, config.dt, config.w_rot)
            self.progress = KeypointProgress(
                kp, kq, counts, config.keypoint_position_tol, config.keypoint_angle_tol, config.keypoint_bypass_radius
            )
            self._weight = 1.0 if config.observation == "keypoint" else config.keypoint_weight
            self._last_keypoints = self.progress.last.tolist()
        self.trial_id = 0
        self._state_trial: int | None = None  # trial_id of the last state observed at
        self._previous_action: int | None = None  # the previous command's action (hold_weight)
        self._held = 0.0  # nominal steps it has been held (evidence_ramp_s)
        self._ramp_steps = config.evidence_ramp_s / config.dt
        self._lag_ns = round(config.keypoint_lag_s * 1e9)
        self._poses: deque[tuple[int, Vector, Vector]] = deque()  # (stamp, p, q) for the lag
        self._max_gap_ns = round(config.max_gap * 1e9)
        self._last_stamp_ns = 0  # stamp of the previous command, 0: none
        #: seconds the last observed command covered (see the module docstring)
        self.covered = 0.0
        self._last: Belief = self._belief(None, None, None)

    def reset(self, trial_id: int = 0) -> None:
        """Back to the prior for a new trial (or after a grasp, keeping ``trial_id``); the
        next command covers the nominal dt."""
        self.trial_id = trial_id
        self.hmm.reset()
        if self.progress is not None:
            self.progress.reset()
        self._previous_action, self._held = None, 0.0
        self._poses.clear()
        self._last_stamp_ns = 0
        self._last = self._belief(None, None, None)

    def covered_s(self, stamp_ns: int) -> float:
        """The time (s) a command stamped ``stamp_ns`` covers, by the module docstring's rules;
        remembers the stamp for the next one."""
        last, dt = self._last_stamp_ns, self.config.dt
        if stamp_ns <= 0:
            return dt
        self._last_stamp_ns = stamp_ns
        if last == 0 or stamp_ns < last:
            return dt
        gap = stamp_ns - last
        return gap / 1e9 if gap < self._max_gap_ns else self.config.max_gap

    def belief(self) -> Belief:
        """The current belief, without updating (the last one ``observe`` returned)."""
        return self._last

    def observe(self, user: UserCommand, state: RobotState) -> Belief:
        """One HMM step for ``user``, answering it at ``state``'s gripper pose. The first state of
        the trial it was reset for (the simulator's reset into it) starts from the prior again:
        commands answering the states between a trial's announcement and the reset (a rig that
        ticks between trials) leave nothing behind."""
        start = time.perf_counter_ns()
        if state.trial_id != self._state_trial:
            if self._state_trial is not None and state.trial_id == self.trial_id:
                self.reset(self.trial_id)
            self._state_trial = state.trial_id
        cfg = self.config
        self.covered = covered = self.covered_s(user.stamp_ns)
        steps = 1.0 if covered == cfg.dt else covered / cfg.dt
        action = self.actions.nearest(user.twist, cfg.min_fraction) if user.active else None
        if covered == 0.0:
            pass  # no time: nothing to weigh, nothing moves
        elif action is None:
            self.hmm.predict(steps)
        else:
            pose = state.gripper_pose  # float tuples: RewardModel and the progress take sequences
            p, q = tuple(map(float, pose.position)), tuple(map(float, pose.orientation))
            new = action != self._previous_action
            self._held = 0.0 if new else self._held
            weight = evidence_weight(steps, self._held, self._ramp_steps, cfg.hold_weight, new)
            self._held += steps
            self.hmm.update(self._likelihood(p, q, action, weight, user.stamp_ns), validate=False, steps=steps)
        if covered != 0.0:
            self._previous_action = action
        self._last = self._belief(user, action, start)
        return self._last

    def likelihood(self, p: Vector, q: Vector, action: int, steps: float = 1.0, stamp_ns: int = 0) -> np.ndarray:
        """p(action | x) ** steps for every grasp x at the gripper pose (p, q), by the
        configured observation model; the keypoint models first advance each grasp's progress
        at the pose of ``keypoint_lag_s`` before ``stamp_ns`` (the current one when unstamped)."""
        return np.asarray(self._likelihood(p, q, action, steps, stamp_ns), dtype=float)

    def _likelihood(self, p: Vector, q: Vector, action: int, steps: float, stamp_ns: int) -> np.ndarray | list[float]:
        """``likelihood``, as an array or (the keypoint models) a list of floats."""
        beta, relative, lapse = self.config.beta, self.config.relative_rewards, self.config.lapse
        if self.progress is None:
            if not (relative or lapse):
                return self.rewards.likelihood(p, q, action, beta, steps)
            if relative:
                lik = self.rewards.relative_likelihood(p, q, action, beta, self.config.relative_least_m)
            else:
                lik = self.rewards.likelihood(p, q, action, beta)
            if lapse:
                lik = (1.0 - lapse) * lik + lapse / self.rewards.n_actions
            return lik if steps == 1.0 else np.power(lik, steps, out=lik)
        index = self.progress.advance(*self.lagged_pose(p, q, stamp_ns)).tolist()
        model = self.keypoint_rewards  # (M,), every keypoint
        assert model is not None  # set with self.progress
        lik = (
            model.relative_likelihood(p, q, action, beta, self.config.relative_least_m)
            if relative
            else model.likelihood(p, q, action, beta)
        ).tolist()
        # Picking and mixing a dozen numbers: plain floats, the same operations as numpy's.
        last, w = self._last_keypoints, self._weight
        if self._styles is not None:
            flat = index + last  # each HMM state's keypoint, before _order
            mixed = [lik[flat[k]] for k in self._order_list]
        elif w == 1.0:
            mixed = [lik[i] for i in index]
        else:
            rest = 1.0 - w
            mixed = [w * lik[i] + rest * lik[j] for i, j in zip(index, last)]
        if lapse:
            keep, slip = 1.0 - lapse, lapse / model.n_actions
            mixed = [keep * m + slip for m in mixed]
        # numpy's power (it takes some exponents, 0.5 among them, by other routes than pow)
        return mixed if steps == 1.0 else np.power(np.array(mixed), steps).tolist()

    def grasp_probabilities(self) -> np.ndarray:
        """p(grasp | xi) for every grasp, shape (N,): the HMM's belief, or for "either" the
        sum of each grasp's two states."""
        belief = self.hmm.belief
        if self._styles is None:
            return belief
        return belief[self._styles[0]] + belief[self._styles[1]]

    def lagged_pose(self, p: Vector, q: Vector, stamp_ns: int) -> tuple[Vector, Vector]:
        """The newest observed pose at least keypoint_lag_s older than ``stamp_ns``, or the
        oldest kept (the trial's first); (p, q) itself when unstamped or without lag."""
        if stamp_ns <= 0 or self._lag_ns == 0:
            return p, q
        poses = self._poses
        if poses and stamp_ns < poses[-1][0]:
            poses.clear()  # the clock restarted
        poses.append((stamp_ns, p, q))
        horizon = stamp_ns - self._lag_ns
        while len(poses) >= 2 and poses[1][0] <= horizon:
            poses.popleft()
        return poses[0][1], poses[0][2]

    def _belief(self, user: UserCommand | None, action: int | None, start: int | None) -> Belief:
        # Plain floats for a few dozen numbers: the same operations as numpy's (elementwise sums,
        # bincount's order, the entropy summed in numpy's pairwise order).
        belief = self.hmm.belief.tolist()
        grasps = belief if self._styles is None else [belief[i] + belief[j] for i, j in self._style_pairs]
        goals = self.hmm.goal_sums(belief)
        best = max(range(len(goals)), key=goals.__getitem__)  # the first of equal maxima, as np.argmax
        entropy = -pairwise_sum([p * math.log(p) for p in grasps if p > 0.0])
        # Sums of probabilities may exceed 1 by an ulp; the wire type checks [0, 1].
        grasp_list = [_unit_clip(p) for p in grasps]
        goal_list = [_unit_clip(p) for p in goals]
        latency_us = 0.0 if start is None else (time.perf_counter_ns() - start) / 1e3
        return Belief(
            grasp_ids=list(self.grasp_ids),
            grasp_probabilities=grasp_list,
            goal_ids=list(self.goal_ids),
            goal_probabilities=goal_list,
            most_likely_goal=self.goal_ids[best],
            inferred_goal=self.goal_ids[best] if goals[best] > INFERRED_ABOVE else None,
            entropy=max(entropy, 0.0),
            observed_action=action,
            latency_us=latency_us,
            user_seq=user.seq if user else 0,
            state_seq=user.state_seq if user else 0,
            trial_id=self.trial_id,
            stamp_ns=user.stamp_ns if user else 0,
        )


def _unit_clip(p: float) -> float:
    """np.clip(p, 0, 1) of one float."""
    return 0.0 if p < 0.0 else 1.0 if p > 1.0 else p
