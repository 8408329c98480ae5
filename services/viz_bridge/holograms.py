"""The intent holograms of the paper (Figs. 1 and 2), from the rig's messages; no I/O.

``IntentHolograms`` keeps the set of holograms the participant's condition calls for and, for
every message it is given, returns what changed as Marker-style items (add = create or replace,
delete, deleteall = every item of a namespace), so a viewer that applies the changes in order
holds the same set; ``keyframe()`` is the whole set, prefixed by a deleteall of each namespace,
for viewers that join late or lost a message.

Namespaces (one per visualization):
- ``goal`` (id 0): a sphere around the assistance's target object (the arbiter's target, i.e.
  a goal above 0.5), sized to the object's bounding box and centred on its current pose;
  moved when the target changes or the object moves, deleted when there is no target, on
  fallback to teleoperation, on a successful grasp and at the end of the trial. Conditions
  goal and goal+trajectory.
- ``ghosts`` (id = the keypoint's index in its grasp): a ghost gripper (the Fetch gripper shape
  of ``services.robot_sim.body.GRIPPER_SHAPE`` at scale 1) at each remaining keypoint the assistant will follow,
  deleted one by one as they are passed. Condition goal+trajectory.
- ``instruction`` (id 0): the letter of the object to grasp, during each trial, in every
  condition (the paper's reason for wearing the headset in the no-visualization condition).

Between the end of a trial and the start of the next nothing is shown, whatever the arbiter
still plans; before the first trial (a rig driven without a study) sphere and ghosts follow
the plan. A plan from an earlier trial than the current one is ignored.
"""

from __future__ import annotations

import math
from typing import cast

from common.messages import (
    AssistPlan,
    Belief,
    Condition,
    GraspEvent,
    Hologram,
    HologramScene,
    Pose,
    RobotState,
    Scene,
    TrialEvent,
)
from services.viz_bridge.config import CONDITIONS, VizConfig

__all__ = ["IntentHolograms", "NAMESPACES", "GOAL", "GHOSTS", "INSTRUCTION"]

GOAL, GHOSTS, INSTRUCTION = "goal", "ghosts", "instruction"
NAMESPACES = (GOAL, GHOSTS, INSTRUCTION)

Key = tuple[str, int]


class IntentHolograms:
    """The holograms of one participant's condition on one scene."""

    def __init__(self, scene: Scene, config: VizConfig | None = None) -> None:
        self.scene = scene
        self.config = config or VizConfig()
        self.condition = cast(Condition, self.config.condition)  # one of them (VizConfig checks it)
        self._objects = {obj.id: obj for obj in scene.objects}
        self._grasps = {f"{obj.id}/{g.id}": g for obj in scene.objects for g in obj.grasps}
        self._object_poses: dict[str, Pose] = {obj.id: obj.pose for obj in scene.objects}
        table = scene.table
        far_half_x = table.pose.position[0] + table.size[0] / 4.0
        self._letter_pose = Pose(
            (far_half_x, table.pose.position[1], table.pose.position[2] + self.config.letter_above_table)
        )
        self.items: dict[Key, Hologram] = {}
        self.trial_id = 0
        self.instructed: str | None = None
        self.in_trial = False
        self._between_trials = False
        self.plan: AssistPlan | None = None
        self.belief: Belief | None = None

    # --- inputs: each returns the changes ---
    def set_condition(self, condition: str) -> list[Hologram]:
        """Switch the visualization condition (a new participant)."""
        if condition not in CONDITIONS:
            raise ValueError(f"condition: {condition!r} is not one of {', '.join(CONDITIONS)}")
        self.condition = cast(Condition, condition)  # one of them (checked above)
        return self._update()

    def on_trial(self, event: TrialEvent) -> list[Hologram]:
        if event.kind == "trial_start":
            if self.plan is not None and self.plan.trial_id != event.trial_id:
                self.plan = None  # the new trial's plan comes with the new trial's id
            self.trial_id, self.instructed = event.trial_id, event.object
            self.in_trial, self._between_trials = True, False
            self.condition = event.condition
        elif event.kind in ("trial_end", "skip", "round_end"):
            self.in_trial, self._between_trials, self.instructed = False, True, None
            self.plan = None
        return self._update()

    def on_plan(self, plan: AssistPlan) -> list[Hologram]:
        if self.in_trial and plan.trial_id < self.trial_id:
            return []  # from the trial before: the arbiter has not caught up yet
        self.plan = plan
        return self._update()

    def on_plan_timeout(self) -> list[Hologram]:
        """The arbiter went silent: no intent to show."""
        self.plan = None
        return self._update()

    def on_belief(self, belief: Belief) -> list[Hologram]:
        """Kept for the status overlay; the holograms follow the arbiter's plan."""
        self.belief = belief
        return []

    def on_state(self, state: RobotState) -> list[Hologram]:
        """Objects move (a held one rides with the gripper): the sphere follows its object. A state
        whose object poses are unchanged (most of them, at 100 Hz) changes nothing shown."""
        if all(self._object_poses.get(k) == v for k, v in state.object_poses.items()):
            return []
        self._object_poses.update(state.object_poses)
        return self._update()

    def on_grasp(self, event: GraspEvent) -> list[Hologram]:
        if event.outcome == "success":
            self.plan = None  # the assistance is done with this goal
        return self._update()

    # --- outputs ---
    def keyframe(self) -> HologramScene:
        """Everything shown now, preceded by a deleteall of every namespace."""
        clear = [Hologram(ns=ns, id=0, action="deleteall") for ns in NAMESPACES]
        return HologramScene(condition=self.condition, items=clear + list(self.items.values()), trial_id=self.trial_id)

    def changes(self, items: list[Hologram]) -> HologramScene:
        """A HologramScene carrying ``items`` (the changes of one input)."""
        return HologramScene(condition=self.condition, items=items, trial_id=self.trial_id)

    def status(self) -> dict:
        """What a viewer's status overlay shows."""
        goal, p = None, 0.0
        if self.belief is not None:
            goal = self.belief.inferred_goal or self.belief.most_likely_goal
            i = self.belief.goal_ids.index(goal) if goal in self.belief.goal_ids else -1
            p = self.belief.goal_probabilities[i] if 0 <= i < len(self.belief.goal_probabilities) else 0.0
        plan = self.plan
        return {
            "trial_id": self.trial_id,
            "instructed": self.instructed,
            "condition": self.condition,
            "inferred_goal": self.belief.inferred_goal if self.belief else None,
            "most_likely_goal": goal,
            "goal_probability": p,
            "alpha": plan.alpha if plan else None,
            "target_goal": plan.target_goal if plan and not plan.fallback else None,
            "fallback": plan.fallback_reason if plan and plan.fallback else None,
        }

    # --- the wanted set, and the difference to what is shown ---
    def _wanted(self) -> dict[Key, Hologram]:
        wanted: dict[Key, Hologram] = {}
        if self.in_trial and self.instructed:
            wanted[(INSTRUCTION, 0)] = Hologram(
                ns=INSTRUCTION,
                id=0,
                kind="text",
                pose=self._letter_pose,
                scale=(self.config.letter_height,) * 3,
                rgba=self.config.letter_rgba,
                text=self.instructed,
            )
        plan = self.plan
        if self._between_trials or plan is None or plan.fallback or plan.target_goal not in self._objects:
            return wanted
        if self.condition in ("goal", "goal+trajectory"):
            obj = self._objects[plan.target_goal]
            d = self.config.sphere_scale * math.sqrt(sum(s * s for s in obj.size))
            centre = self._object_poses.get(obj.id, obj.pose)
            wanted[(GOAL, 0)] = Hologram(
                ns=GOAL,
                id=0,
                kind="sphere",
                pose=Pose(centre.position),
                scale=(d, d, d),
                rgba=self.config.sphere_rgba,
                text=obj.id,
            )
        if self.condition == "goal+trajectory" and plan.remaining_keypoints:
            grasp = self._grasps.get(plan.most_likely_grasp or "")
            total = len(grasp.keypoints) if grasp else len(plan.remaining_keypoints)
            first = max(0, total - len(plan.remaining_keypoints))
            for i, pose in enumerate(plan.remaining_keypoints):
                wanted[(GHOSTS, first + i)] = Hologram(
                    ns=GHOSTS,
                    id=first + i,
                    kind="gripper",
                    pose=pose,
                    scale=(1.0, 1.0, 1.0),
                    rgba=self.config.ghost_rgba,
                )
        return wanted

    def _update(self) -> list[Hologram]:
        wanted = self._wanted()
        out = [Hologram(ns=k[0], id=k[1], action="delete") for k in self.items if k not in wanted]
        out += [h for k, h in wanted.items() if self.items.get(k) != h]
        self.items = wanted
        return out
