"""The paper's objective measures of one grasp trial, computed from the messages of the trial.

- completion effort: user actions per successful grasp. A *user action* is one discrete input:
  an active input tick whose nearest unit action in U differs from the previous tick's (a new
  press or a change of direction), a mode switch, or a gripper press. Holding a direction is one
  action, as a person pushing a stick once is. (The paper counts "user actions" without saying
  how; counting raw 50 Hz ticks would make the number depend on the input rate.)
- acceptance of assistance: percentage of the trial's input ticks with no active user input.
- time to grasp (s of message time), failed grasp attempts, and the time until inference first
  named the instructed object as the goal (None if it never did).

The log is fed in message order by either the in-process batch simulation or the zenoh
orchestrator, so both report identical numbers for identical streams.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from common.geometry import ActionSet, pose_arrays, pose_distance
from common.messages import Belief, GraspEvent, RobotState, Scene, UserCommand

__all__ = ["MAX_FAILURES", "TrialMeasures", "TrialLog", "distance_to_object"]

#: The protocol's limit: four failed grasps on an object and it is skipped.
MAX_FAILURES = 4


@dataclass(frozen=True)
class TrialMeasures:
    object: str
    alpha: float
    seed: int
    success: bool
    failures: int
    time_to_grasp_s: float | None
    completion_effort: int
    acceptance_pct: float
    time_to_correct_goal_s: float | None
    input_ticks: int
    active_ticks: int
    mode_switches: int
    grasp: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class TrialLog:
    """Accumulates one trial's messages and turns them into TrialMeasures."""

    object: str
    alpha: float
    seed: int = 0
    actions: ActionSet = field(default_factory=ActionSet)
    start_ns: int | None = None
    input_ticks: int = 0
    active_ticks: int = 0
    effort: int = 0
    failures: int = 0
    success_ns: int | None = None
    grasp: str | None = None
    correct_goal_ns: int | None = None
    _last_action: int | None = None
    _last_mode: str | None = None
    _first_switches: int | None = None
    _last_switches: int = 0

    def on_state(self, state: RobotState) -> None:
        if self.start_ns is None:
            self.start_ns = state.stamp_ns

    def on_user(self, cmd: UserCommand) -> None:
        if self.start_ns is None or self.success_ns is not None:
            return
        self.input_ticks += 1
        if self._first_switches is None:
            self._first_switches = cmd.mode_switches
        self._last_switches = cmd.mode_switches
        action = self.actions.nearest(np.asarray(cmd.twist)) if cmd.active else None
        if cmd.active:
            self.active_ticks += 1
        if action is not None and action != self._last_action:
            self.effort += 1
        if self._last_mode is not None and cmd.mode != self._last_mode:
            self.effort += 1
        if cmd.gripper != "none":
            self.effort += 1
        self._last_action, self._last_mode = action, cmd.mode

    def on_belief(self, belief: Belief) -> None:
        if self.correct_goal_ns is None and self.start_ns is not None and belief.inferred_goal == self.object:
            self.correct_goal_ns = belief.stamp_ns

    def on_grasp(self, event: GraspEvent) -> None:
        if self.success_ns is not None:
            return
        if event.outcome == "success" and event.object == self.object:
            self.success_ns, self.grasp = event.stamp_ns, event.grasp
        elif event.outcome in ("success", "failure"):
            self.failures += 1  # closing on the wrong object is a failed grasp of this one

    @property
    def done(self) -> bool:
        return self.success_ns is not None

    def measures(self) -> TrialMeasures:
        start = self.start_ns or 0
        secs = lambda t: None if t is None else round((t - start) * 1e-9, 3)  # noqa: E731
        acceptance = 100.0 * (1.0 - self.active_ticks / self.input_ticks) if self.input_ticks else 0.0
        return TrialMeasures(
            object=self.object, alpha=self.alpha, seed=self.seed, success=self.done, failures=self.failures,
            time_to_grasp_s=secs(self.success_ns), completion_effort=self.effort,
            acceptance_pct=round(acceptance, 2), time_to_correct_goal_s=secs(self.correct_goal_ns),
            input_ticks=self.input_ticks, active_ticks=self.active_ticks,
            mode_switches=self._last_switches - (self._first_switches or 0), grasp=self.grasp)


def distance_to_object(scene: Scene, state: RobotState, object_id: str) -> float:
    """Distance (m, pose distance of the brief) from the gripper to the nearest grasp pose of
    ``object_id``: the progress figure of the live display."""
    p, q = pose_arrays(state.gripper_pose)
    obj = next(o for o in scene.objects if o.id == object_id)
    return min(float(pose_distance(p, q, *pose_arrays(g.keypoints[-1].pose))) for g in obj.grasps)
