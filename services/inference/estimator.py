"""The inference core: user commands and robot states in, Beliefs out, no I/O.

The zenoh node and the in-process batch simulations both step this class. A grasp x is the
gripper pose of its final keypoint (the grasp itself), in the scene's order, goal by goal
(``common.scene.grasp_ids``). Per user command (the brief):

- active, with a twist that matches an action of U (``ActionSet.nearest``): the rewards at the
  state's gripper pose, the Boltzmann likelihood of that action, and the forward step (Eq. 5);
- inactive, or no matching action (a gripper press alone, a stick inside the dead band): the
  transition only. Gripper presses are not observations.
"""

from __future__ import annotations

import time

import numpy as np

from common.geometry import pose_arrays
from common.messages import Belief, RobotState, Scene, UserCommand
from common.scene import grasp_ids
from services.inference.config import InferenceConfig
from services.inference.hmm import GraspHMM
from services.inference.reward_model import RewardModel

__all__ = ["GoalEstimator", "INFERRED_ABOVE"]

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
        self.hmm = GraspHMM([len(obj.grasps) for obj in scene.objects], config.t_grasp, config.t_goal,
                            floor=config.belief_floor)
        self.rewards = RewardModel(grasp_p, grasp_q, self.actions.twists, config.dt, config.w_rot)
        self.trial_id = 0
        self._last: Belief = self._belief(None, None, None)

    def reset(self, trial_id: int = 0) -> None:
        """Back to the prior for a new trial (or after a grasp, keeping ``trial_id``)."""
        self.trial_id = trial_id
        self.hmm.reset()
        self._last = self._belief(None, None, None)

    def belief(self) -> Belief:
        """The current belief, without updating (the last one ``observe`` returned)."""
        return self._last

    def observe(self, user: UserCommand, state: RobotState) -> Belief:
        """One HMM step for ``user``, answering it at ``state``'s gripper pose."""
        start = time.perf_counter_ns()
        action = self.actions.nearest(user.twist, self.config.min_fraction) if user.active else None
        if action is None:
            self.hmm.predict()
        else:
            p, q = pose_arrays(state.gripper_pose)
            self.hmm.update(self.rewards.likelihood(p, q, action, self.config.beta), validate=False)
        self._last = self._belief(user, action, start)
        return self._last

    def _belief(self, user: UserCommand | None, action: int | None, start: int | None) -> Belief:
        grasps = self.hmm.belief
        goals = self.hmm.goal_probabilities()
        best = int(np.argmax(goals))
        positive = grasps[grasps > 0.0]
        entropy = float(-(positive * np.log(positive)).sum())
        # Sums of probabilities may exceed 1 by an ulp; the wire type checks [0, 1].
        grasp_list = np.clip(grasps, 0.0, 1.0).tolist()
        goal_list = np.clip(goals, 0.0, 1.0).tolist()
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
