"""The intent holograms' core: what each condition shows, and when it appears and goes."""

from __future__ import annotations

import math

import pytest

from common.messages import AssistPlan, GraspEvent, Hologram, Pose, RobotState, TrialEvent
from common.scene import load_scene
from services.viz_bridge.config import VizConfig
from services.viz_bridge.holograms import GHOSTS, GOAL, INSTRUCTION, IntentHolograms

SCENE = load_scene()
OBJECTS = {o.id: o for o in SCENE.objects}
GRASPS = {f"{o.id}/{g.id}": g for o in SCENE.objects for g in o.grasps}


def plan(
    target: str | None, grasp: str | None = None, passed: int = 0, fallback: bool = False, trial_id: int = 1
) -> AssistPlan:
    """The arbiter's plan toward ``grasp`` with its first ``passed`` keypoints behind it."""
    kps = [k.pose for k in GRASPS[grasp].keypoints][passed:] if grasp else []
    return AssistPlan(
        target_goal=None if fallback else target,
        most_likely_grasp=grasp,
        remaining_keypoints=kps,
        fallback=fallback,
        fallback_reason="inference_gone" if fallback else None,
        alpha=0.5,
        trial_id=trial_id,
    )


def start(v: IntentHolograms, obj: str = "B", condition: str = "goal+trajectory", trial_id: int = 1):
    return v.on_trial(TrialEvent(kind="trial_start", trial_id=trial_id, object=obj, condition=condition))  # type: ignore[arg-type]


def shown(v: IntentHolograms) -> dict[str, list[Hologram]]:
    out: dict[str, list[Hologram]] = {}
    for (ns, _), h in sorted(v.items.items()):
        out.setdefault(ns, []).append(h)
    return out


def replay(changes: list[list[Hologram]]) -> dict[tuple[str, int], Hologram]:
    """What a viewer holds after applying the change lists in order (Marker semantics)."""
    held: dict[tuple[str, int], Hologram] = {}
    for items in changes:
        for h in items:
            if h.action == "deleteall":
                held = {k: v for k, v in held.items() if k[0] != h.ns}
            elif h.action == "delete":
                held.pop((h.ns, h.id), None)
            else:
                held[(h.ns, h.id)] = h
    return held


@pytest.mark.parametrize("condition", ["none", "goal", "goal+trajectory"])
def test_the_instruction_letter_shows_in_every_condition_during_the_trial(condition):
    v = IntentHolograms(SCENE)
    changes = start(v, "C", condition)
    assert [(h.ns, h.kind, h.text, h.action) for h in changes] == [(INSTRUCTION, "text", "C", "add")]
    letter = changes[0]
    assert letter.pose.position[2] > SCENE.table.pose.position[2] + 0.2  # floats above the table
    v.on_plan(plan("C", "C/front"))
    assert INSTRUCTION in shown(v)
    end = v.on_trial(TrialEvent(kind="trial_end", trial_id=1, object="C", success=True))
    assert (INSTRUCTION, 0) in {(h.ns, h.id) for h in end if h.action == "delete"}
    assert v.items == {}


@pytest.mark.parametrize(
    "condition,sphere,ghosts", [("none", False, False), ("goal", True, False), ("goal+trajectory", True, True)]
)
def test_each_condition_shows_its_own_visualizations(condition, sphere, ghosts):
    v = IntentHolograms(SCENE)
    start(v, "A", condition)
    v.on_plan(plan("A", "A/front"))
    assert (GOAL in shown(v)) is sphere
    assert (GHOSTS in shown(v)) is ghosts


def test_the_sphere_appears_with_a_target_and_goes_without_one_or_on_fallback():
    v = IntentHolograms(SCENE)
    start(v, "B")
    assert v.on_plan(plan(None)) == []  # no goal above 0.5: nothing new
    added = v.on_plan(plan("B", "B/front"))
    sphere = next(h for h in added if h.ns == GOAL)
    obj = OBJECTS["B"]
    assert sphere.kind == "sphere" and sphere.action == "add"
    assert sphere.pose.position == obj.pose.position
    diagonal = math.sqrt(sum(s * s for s in obj.size))
    assert sphere.scale[0] == pytest.approx(1.15 * diagonal) and sphere.scale[0] > max(obj.size)
    assert v.on_plan(plan("B", "B/front")) == []  # unchanged: nothing sent
    gone = v.on_plan(plan(None))
    assert {(h.ns, h.action) for h in gone} >= {(GOAL, "delete"), (GHOSTS, "delete")}
    v.on_plan(plan("B", "B/front"))
    fallback = v.on_plan(plan("B", "B/front", fallback=True))
    assert (GOAL, "delete") in {(h.ns, h.action) for h in fallback}
    assert GOAL not in shown(v) and GHOSTS not in shown(v)


def test_a_target_change_moves_the_sphere_to_the_new_object():
    v = IntentHolograms(SCENE)
    start(v, "D")
    v.on_plan(plan("A", "A/top"))
    moved = [h for h in v.on_plan(plan("D", "D/top")) if h.ns == GOAL]
    assert len(moved) == 1 and moved[0].action == "add"  # replaced in place (same ns and id)
    assert moved[0].pose.position == OBJECTS["D"].pose.position
    assert moved[0].scale[0] == pytest.approx(1.15 * math.sqrt(sum(s * s for s in OBJECTS["D"].size)))
    assert moved[0].text == "D"


def test_ghosts_sit_at_the_remaining_keypoints_and_go_one_by_one():
    v = IntentHolograms(SCENE)
    start(v, "B")
    grasp = GRASPS["B/front"]
    assert len(grasp.keypoints) == 3
    v.on_plan(plan("B", "B/front"))
    ghosts = shown(v)[GHOSTS]
    assert [g.pose for g in ghosts] == [k.pose for k in grasp.keypoints]
    assert all(g.kind == "gripper" and g.scale == (1.0, 1.0, 1.0) for g in ghosts)
    first = v.on_plan(plan("B", "B/front", passed=1))
    assert first == [Hologram(ns=GHOSTS, id=0, action="delete")]  # only the passed one goes
    second = v.on_plan(plan("B", "B/front", passed=2))
    assert second == [Hologram(ns=GHOSTS, id=1, action="delete")]
    assert [g.id for g in shown(v)[GHOSTS]] == [2]


def test_a_successful_grasp_clears_the_intent_and_trial_end_clears_everything():
    v = IntentHolograms(SCENE)
    log = [start(v, "A")]
    log.append(v.on_plan(plan("A", "A/front", passed=1)))
    log.append(v.on_grasp(GraspEvent(outcome="success", object="A", grasp="front", trial_id=1)))
    assert set(shown(v)) == {INSTRUCTION}
    log.append(v.on_plan(plan("A", "A/front", passed=2)))  # the arbiter's plan after success comes back
    log.append(v.on_trial(TrialEvent(kind="trial_end", trial_id=1, object="A", success=True)))
    assert v.items == {} and replay(log) == {}
    # Between trials nothing is shown, whatever the arbiter still plans.
    assert v.on_plan(plan("A", "A/front", trial_id=1)) == []
    assert v.on_plan(plan("B", "B/front", trial_id=2)) == []


def test_keyframe_clears_every_namespace_then_holds_the_whole_set():
    v = IntentHolograms(SCENE)
    log = [start(v, "B")]
    log.append(v.on_plan(plan("B", "B/front", passed=1)))
    frame = v.keyframe()
    assert [h.action for h in frame.items[:3]] == ["deleteall"] * 3
    assert {h.ns for h in frame.items[:3]} == {GOAL, GHOSTS, INSTRUCTION}
    assert replay([frame.items]) == replay(log) == v.items
    assert frame.condition == "goal+trajectory" and frame.trial_id == 1


def test_the_sphere_follows_its_object_and_old_plans_are_ignored():
    v = IntentHolograms(SCENE)
    start(v, "C", trial_id=2)
    assert v.on_plan(plan("C", "C/front", trial_id=1)) == []  # from the trial before
    v.on_plan(plan("C", "C/front", trial_id=2))
    moved = Pose((0.9, 0.1, 0.95))
    changes = v.on_state(RobotState(object_poses={"C": moved}))
    assert [h.pose.position for h in changes if h.ns == GOAL] == [moved.position]


def test_condition_can_change_between_participants():
    v = IntentHolograms(SCENE, VizConfig(condition="none"))
    v.on_plan(plan("A", "A/front"))
    assert v.items == {}  # no study running: the configured condition (none) applies
    added = v.set_condition("goal")
    assert [h.ns for h in added] == [GOAL]
    with pytest.raises(ValueError, match="condition"):
        v.set_condition("sometimes")


def test_config_rejects_dark_colours_and_bad_values_naming_the_field():
    with pytest.raises(ValueError, match="sphere_rgba.*dark"):
        VizConfig(sphere_rgba=(0.1, 0.1, 0.2, 0.5))
    with pytest.raises(ValueError, match="keyframe_hz"):
        VizConfig(keyframe_hz=0.0)
    with pytest.raises(ValueError, match="condition"):
        VizConfig(condition="all")
