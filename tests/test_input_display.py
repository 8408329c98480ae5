"""What the simulated operator sees: HeadsetView applies HologramScenes like a viewer (Marker
semantics) and reads the sphere's object and the ghosts' order off them."""

from __future__ import annotations

import random

from common.messages import AssistPlan, Hologram, HologramScene, Pose, RobotState, TrialEvent
from common.scene import load_scene
from services.input.display import GHOSTS, GOAL, INSTRUCTION, HeadsetView
from services.viz_bridge.config import VizConfig
from services.viz_bridge.holograms import IntentHolograms

SCENE = load_scene()
OBJECTS = {o.id: o for o in SCENE.objects}
POSITIONS = {o.id: o.pose for o in SCENE.objects}


def scene(*items: Hologram, trial_id: int = 1) -> HologramScene:
    return HologramScene(condition="goal+trajectory", items=list(items), trial_id=trial_id)


def sphere(obj: str, **kw) -> Hologram:
    o = OBJECTS[obj]
    return Hologram(ns=GOAL, id=0, kind="sphere", pose=Pose(o.pose.position), scale=(0.2, 0.2, 0.2), text=obj, **kw)


def ghost(i: int, pose: Pose) -> Hologram:
    return Hologram(ns=GHOSTS, id=i, kind="gripper", pose=pose, scale=(1.0, 1.0, 1.0))


def test_add_replaces_delete_removes_and_deleteall_clears_only_its_namespace():
    v = HeadsetView()
    kps = [k.pose for k in OBJECTS["B"].grasps[0].keypoints]
    v.apply(
        scene(
            sphere("A"),
            *(ghost(i, p) for i, p in enumerate(kps)),
            Hologram(ns=INSTRUCTION, id=0, kind="text", text="B"),
        )
    )
    assert v.sphere_object(POSITIONS) == "A" and v.ghosts() == kps and v.instruction() == "B"
    v.apply(scene(sphere("B")))  # add on an existing (ns, id) replaces it
    assert v.sphere_object(POSITIONS) == "B" and len(v.shown(GOAL)) == 1
    v.apply(scene(Hologram(ns=GHOSTS, id=0, action="delete")))  # the first keypoint was passed
    assert v.ghosts() == kps[1:] and v.ghost_ids() == list(range(1, len(kps)))
    v.apply(scene(Hologram(ns=GHOSTS, id=0, action="deleteall")))
    assert v.ghosts() == [] and v.sphere_object(POSITIONS) == "B" and v.instruction() == "B"
    v.apply(scene(Hologram(ns=GOAL, id=7, action="delete")))  # deleting what is not shown is harmless
    assert v.sphere() is not None


def test_ghosts_come_out_in_keypoint_order_whatever_the_arrival_order():
    kps = [k.pose for k in OBJECTS["C"].grasps[0].keypoints]
    items = [ghost(i, p) for i, p in enumerate(kps)]
    random.Random(3).shuffle(items)
    v = HeadsetView()
    for h in items:
        v.apply(scene(h))
    assert v.ghosts() == kps


def test_the_sphere_is_read_by_position_not_by_its_label():
    v = HeadsetView()
    v.apply(scene(Hologram(ns=GOAL, id=0, kind="sphere", pose=OBJECTS["D"].pose, scale=(0.2,) * 3, text="A")))
    assert v.sphere_object(POSITIONS) == "D"
    v.apply(scene(Hologram(ns=GOAL, id=0, kind="sphere", pose=Pose((5.0, 5.0, 5.0)), scale=(0.2,) * 3)))
    assert v.sphere() is not None and v.sphere_object(POSITIONS) is None  # around nothing
    moved = dict(POSITIONS, D=Pose((5.0, 5.0, 5.05)))  # the object was carried there
    assert v.sphere_object(moved) == "D"


def test_a_keyframe_gives_the_same_view_whatever_was_held_and_lifetimes_expire():
    core = IntentHolograms(SCENE, VizConfig(condition="goal+trajectory"))
    v, fresh = HeadsetView(), HeadsetView()
    v.apply(scene(sphere("A"), ghost(5, OBJECTS["A"].pose)))  # stale items from before
    core.on_trial(TrialEvent(kind="trial_start", trial_id=2, object="C", condition="goal+trajectory"))
    g = OBJECTS["C"].grasps[0]
    core.on_plan(
        AssistPlan(
            target_goal="C",
            most_likely_grasp=f"C/{g.id}",
            remaining_keypoints=[k.pose for k in g.keypoints],
            alpha=0.5,
            trial_id=2,
        )
    )
    v.apply(core.keyframe())
    fresh.apply(core.keyframe())
    assert v.items == fresh.items == core.items and v.trial_id == 2
    v.apply(scene(sphere("B", lifetime_s=0.5)), now_ns=1_000_000_000)
    v.expire(1_400_000_000)
    assert v.sphere_object(POSITIONS) == "B"
    v.expire(1_500_000_000)
    assert v.sphere() is None


def test_applying_the_viz_cores_changes_in_order_holds_exactly_its_set():
    """The view a HologramScene stream builds is the bridge's own set, through a whole trial."""
    core, v = IntentHolograms(SCENE, VizConfig(condition="goal+trajectory")), HeadsetView()
    g = OBJECTS["B"].grasps[-1]
    kps = [k.pose for k in g.keypoints]
    steps = [lambda: core.on_trial(TrialEvent(kind="trial_start", trial_id=1, object="B", condition="goal+trajectory"))]
    steps += [
        lambda n=n: core.on_plan(
            AssistPlan(
                target_goal="B", most_likely_grasp=f"B/{g.id}", remaining_keypoints=kps[n:], alpha=0.5, trial_id=1
            )
        )
        for n in range(len(kps))
    ]
    steps += [
        lambda: core.on_state(RobotState(object_poses={"B": Pose((0.7, 0.1, 0.8))})),
        lambda: core.on_plan(AssistPlan(target_goal="A", alpha=0.5, trial_id=1)),
        lambda: core.on_trial(TrialEvent(kind="trial_end", trial_id=1, object="B", success=True)),
    ]
    for step in steps:
        v.apply(core.changes(step()))
        assert v.items == core.items
    assert v.items == {} and v.empty
