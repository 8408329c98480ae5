"""Beliefs and plans checked against the scene, before a consumer acts on them.

The typed decoder (common.codec) guarantees types and bounds, not that a message makes sense: a
Belief from a foreign or broken inference can carry three goal ids and two probabilities, or a
grasp of an object the scene does not have, and a consumer that indexes one list by the other
raised at every message. ``SceneCheck`` says what is wrong (a short reason, for counters and a
rate-limited warning) or None:

- Belief: ``grasp_ids`` and ``goal_ids`` are grasps / objects of the scene, each once, each list
  as long as its probabilities; ``most_likely_goal`` and ``inferred_goal`` are among
  ``goal_ids``;
- AssistPlan: ``target_goal`` and ``most_likely_grasp`` are the scene's, ``grasp_ids`` are grasps
  of the target, as many as ``grasp_distribution``, and ``remaining_keypoints`` are no more
  than the most likely grasp's keypoints.

``SceneCheck(None)`` (a consumer without the scene) checks the lists against each other only.
Cheap on the normal path (the ids equal the scene's lists): a few comparisons per message.
"""

from __future__ import annotations

import logging
from collections import Counter

from common.messages import AssistPlan, Belief, Scene
from common.throttle import Throttle

__all__ = ["SceneCheck", "rejected"]


def rejected(counters: Counter[str], log: logging.Logger, warn: Throttle, what: str, reason: str | None) -> bool:
    """Count a ``what`` (belief, plan) that ``reason`` says does not fit the scene, in
    ``rejected_<what>`` and ``rejected_<what>_<reason>``, with a warning at most as often as
    ``warn`` allows; False (nothing counted) when ``reason`` is None."""
    if reason is None:
        return False
    counters[f"rejected_{what}"] += 1
    counters[f"rejected_{what}_{reason}"] += 1
    if warn.ready():
        log.warning(
            "ignored a %s that does not fit the scene: %s (%d so far)",
            what,
            reason.replace("_", " "),
            counters[f"rejected_{what}"],
        )
    return True


class SceneCheck:
    """Checks of messages against one scene."""

    def __init__(self, scene: Scene | None) -> None:
        objects = scene.objects if scene is not None else []
        self.scene = scene
        #: The scene's object ids (None without a scene: any).
        self.goal_ids: list[str] | None = [obj.id for obj in objects] if scene is not None else None
        self.grasp_ids = [f"{obj.id}/{g.id}" for obj in objects for g in obj.grasps]
        self._goals = frozenset(self.goal_ids or ())
        self._grasps = frozenset(self.grasp_ids)
        self._keypoints = {f"{obj.id}/{g.id}": len(g.keypoints) for obj in objects for g in obj.grasps}

    def belief(self, b: Belief) -> str | None:
        """Why ``b`` cannot be acted on, or None."""
        if len(b.grasp_ids) != len(b.grasp_probabilities):
            return "grasp_lists_differ"
        if len(b.goal_ids) != len(b.goal_probabilities):
            return "goal_lists_differ"
        if b.grasp_ids != self.grasp_ids and not self._known(b.grasp_ids, self._grasps):
            return "unknown_grasp"
        if b.goal_ids != self.goal_ids and not self._known(b.goal_ids, self._goals):
            return "unknown_goal"
        if any(g.split("/", 1)[0] not in b.goal_ids for g in b.grasp_ids):
            return "grasp_of_no_goal"
        if b.most_likely_goal not in b.goal_ids:
            return "most_likely_goal_not_listed"
        if b.inferred_goal is not None and b.inferred_goal not in b.goal_ids:
            return "inferred_goal_not_listed"
        return None

    def plan(self, p: AssistPlan) -> str | None:
        """Why ``p`` cannot be shown, or None."""
        if len(p.grasp_ids) != len(p.grasp_distribution):
            return "grasp_lists_differ"
        if p.target_goal is not None and self.scene is not None and p.target_goal not in self._goals:
            return "unknown_goal"
        if not self._known(p.grasp_ids, self._grasps) or (
            p.target_goal is not None and any(not g.startswith(p.target_goal + "/") for g in p.grasp_ids)
        ):
            return "unknown_grasp"
        if p.most_likely_grasp is not None:
            n = self._keypoints.get(p.most_likely_grasp, None if self.scene is not None else len(p.remaining_keypoints))
            if n is None:
                return "unknown_grasp"
            if len(p.remaining_keypoints) > n:
                return "too_many_keypoints"
        elif p.remaining_keypoints:
            return "keypoints_without_grasp"
        return None

    def _known(self, ids: list[str], known: frozenset[str]) -> bool:
        return len(set(ids)) == len(ids) and (self.scene is None or all(i in known for i in ids))
