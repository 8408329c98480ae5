"""The viz bridge over in-process zenoh: from AssistPlan and trial events to hologram messages, a
late joiner catching up from the keyframe, the intent cleared when the arbiter goes silent, and
the headset registration published and kept."""

from __future__ import annotations

import threading
import time

import pytest

from common.keys import Topic
from common.messages import AnchorTransform, AssistPlan, HologramScene, Pose, TrialAck, TrialEvent
from common.scene import load_scene
from services.viz_bridge.config import VizConfig
from services.viz_bridge.holograms import GHOSTS, GOAL, INSTRUCTION, IntentHolograms
from services.viz_bridge.node import VizNode, load_anchor
from tests.conftest import wait_for

SCENE = load_scene()
B = next(o for o in SCENE.objects if o.id == "B")
B_FRONT = next(g for g in B.grasps if g.id == "front")


class Headset:
    """A subscriber that holds what a viewer applying the messages in order would hold."""

    def __init__(self, node) -> None:
        self.held: dict[tuple[str, int], object] = {}
        self.messages: list[HologramScene] = []
        self.keyframes = 0
        self._lock = threading.Lock()
        node.subscribe(Topic.HOLOGRAMS, self._on)

    def _on(self, msg: HologramScene) -> None:
        with self._lock:
            self.messages.append(msg)
            for h in msg.items:
                if h.action == "deleteall":
                    self.keyframes += h.ns == GOAL
                    self.held = {k: v for k, v in self.held.items() if k[0] != h.ns}
                elif h.action == "delete":
                    self.held.pop((h.ns, h.id), None)
                else:
                    self.held[(h.ns, h.id)] = h

    def ns(self, ns: str) -> dict:
        with self._lock:
            return {k[1]: v for k, v in self.held.items() if k[0] == ns}


@pytest.fixture
def bridge(make_node, tmp_path):
    node = make_node("viz_bridge", announce=False)
    viz = VizNode(
        node,
        IntentHolograms(SCENE, VizConfig(keyframe_hz=5.0, plan_timeout_s=0.3)),
        anchor_file=tmp_path / "anchor.json",
    )
    stop = threading.Event()
    thread = threading.Thread(target=viz.run, args=(stop,), daemon=True)
    thread.start()
    yield viz
    stop.set()
    thread.join(5.0)


def _plan(passed: int = 0, trial_id: int = 1) -> AssistPlan:
    return AssistPlan(
        target_goal="B",
        most_likely_grasp="B/front",
        alpha=0.5,
        trial_id=trial_id,
        remaining_keypoints=[k.pose for k in B_FRONT.keypoints][passed:],
    )


def test_plans_become_holograms_and_a_late_joiner_catches_up_from_the_keyframe(bridge, make_node):
    study, arbiter = make_node("study"), make_node("arbiter")
    acks: list[TrialAck] = []
    study.subscribe(Topic.TRIAL_ACK, acks.append)
    early = Headset(make_node("headset"))
    events, plans = study.publisher(Topic.TRIAL_EVENT), arbiter.publisher(Topic.ASSIST_PLAN)
    assert events.wait_matched() and plans.wait_matched()
    events.put(TrialEvent(kind="trial_start", trial_id=1, object="B", condition="goal+trajectory"))
    assert wait_for(lambda: any(a.service == "viz_bridge" and a.trial_id == 1 for a in acks))  # it follows trials
    assert wait_for(lambda: INSTRUCTION in {k[0] for k in early.held})
    assert early.ns(INSTRUCTION)[0].text == "B"

    plans.put(_plan())
    assert wait_for(lambda: len(early.ns(GHOSTS)) == 3)
    sphere = early.ns(GOAL)[0]
    assert sphere.pose.position == B.pose.position
    assert [g.pose for _, g in sorted(early.ns(GHOSTS).items())] == [k.pose for k in B_FRONT.keypoints]

    late = Headset(make_node("late"))  # joins mid-episode: nothing is replayed to it...
    assert wait_for(lambda: late.keyframes >= 1, timeout=2.0)  # ...but a keyframe comes within 1/5 s
    assert late.held == early.held

    for passed in (1, 2):
        time.sleep(0.05)
        plans.put(_plan(passed))
    assert wait_for(lambda: sorted(early.ns(GHOSTS)) == [2] and sorted(late.ns(GHOSTS)) == [2])
    events.put(TrialEvent(kind="trial_end", trial_id=1, object="B", success=True))
    assert wait_for(lambda: early.held == {} and late.held == {})


def test_a_silent_arbiter_clears_the_intent_but_not_the_instruction(bridge, make_node):
    study, arbiter = make_node("study"), make_node("arbiter")
    headset = Headset(make_node("headset"))
    events, plans = study.publisher(Topic.TRIAL_EVENT), arbiter.publisher(Topic.ASSIST_PLAN)
    assert events.wait_matched() and plans.wait_matched()
    events.put(TrialEvent(kind="trial_start", trial_id=1, object="B", condition="goal"))
    # The bridge's timeout runs from the plan's arrival, which comes after this put: so the
    # clear, seen after it happened, comes at least plan_timeout_s (0.3 s) after the put. (Timed
    # from the sphere's first sighting instead, a slow delivery of that sighting ate into it.)
    put_at = time.monotonic()
    plans.put(_plan())
    assert wait_for(lambda: GOAL in {k[0] for k in headset.held})
    assert GHOSTS not in {k[0] for k in headset.held}  # condition goal: no ghosts
    assert wait_for(lambda: GOAL not in {k[0] for k in headset.held}, timeout=3.0)
    assert time.monotonic() - put_at >= 0.3  # after plan_timeout_s, not before
    assert INSTRUCTION in {k[0] for k in headset.held}


def test_the_registration_is_published_kept_and_loaded_again(bridge, make_node, tmp_path):
    listener = make_node("headset")
    anchors: list[AnchorTransform] = []
    listener.subscribe(Topic.ANCHOR, anchors.append)
    time.sleep(0.3)
    assert anchors == []  # not registered yet: nothing to publish
    pose = Pose((1.5, -0.2, 0.0), (0.0, 0.0, 0.3826834, 0.9238795))
    bridge.set_anchor(pose)
    assert wait_for(lambda: any(a.pose == pose for a in anchors))
    n = len(anchors)
    assert wait_for(lambda: len(anchors) >= n + 2, timeout=2.0)  # repeated with keyframes for late joiners
    assert load_anchor(tmp_path / "anchor.json") == pose
    assert anchors[-1].parent == "headset_anchor" and anchors[-1].child == "base_link"
