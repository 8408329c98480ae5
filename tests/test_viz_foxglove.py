"""The live Foxglove view: the conversions from the rig's messages to foxglove schemas (pure, no
server), the view's server (own port, never blocking the rig's threads, snapshots), and an
independent client (@foxglove/ws-protocol in Node, subprotocol foxglove.sdk.v1) joining a
scripted episode late and finding the sphere at the goal object and the ghosts at the keypoints."""

from __future__ import annotations

import json
import logging
import math
import shutil
import socket
import subprocess
import threading
import time

import numpy as np
import pytest

from common.keys import Topic
from common.messages import AssistPlan, Hologram, LinkPose, Pose, RobotState, TrialEvent
from common.scene import load_scene
from services.robot_sim.body import GRIPPER_SHAPE, gripper_boxes, quat_to_matrix
from services.viz_bridge.config import VizConfig
from services.viz_bridge.foxglove_view import (
    ANCHOR_FRAME,
    BASE_FRAME,
    TOPIC_ARM,
    TOPIC_HOLOGRAMS,
    TOPIC_SCENE,
    TOPIC_STATUS,
    TOPIC_TF,
    WORLD_FRAME,
    FoxgloveView,
    arm_entity,
    frame_transforms,
    hologram_entity,
    hologram_update,
    holograms_snapshot,
    scene_update,
    sdk_frame_transforms,
    sdk_scene_update,
    segment_cylinder,
)
from services.viz_bridge.holograms import GHOSTS, GOAL, INSTRUCTION, IntentHolograms
from services.viz_bridge.node import VizNode
from tests.conftest import ROOT, wait_for

SCENE = load_scene()
B = next(o for o in SCENE.objects if o.id == "B")
B_FRONT = next(g for g in B.grasps if g.id == "front")
CLIENT = ROOT / "tests" / "js" / "foxglove_client.mjs"
T = 1_700_000_000_123_456_789
TILTED = (0.0, 0.5, 0.0, 0.866025)  # 60 degrees of pitch, as the scene's top grasps


def vec(d: dict) -> tuple[float, ...]:
    return tuple(d[k] for k in ("x", "y", "z"))


def rgba(d: dict) -> tuple[float, ...]:
    return tuple(d[k] for k in ("r", "g", "b", "a"))


def position(prim: dict) -> np.ndarray:
    return np.array(vec(prim["pose"]["position"]))


def apply(held: dict[str, dict], update: dict) -> None:
    """What the Foxglove app does with a SceneUpdate: deletions first, then add or replace."""
    for d in update["deletions"]:
        if d["type"] == "ALL":
            held.clear()
        else:
            held.pop(d["id"], None)
    for e in update["entities"]:
        held[e["id"]] = e


# --- conversions ------------------------------------------------------------------------------


def test_a_sphere_hologram_is_a_sphere_at_its_pose_with_its_size_and_colour():
    h = Hologram(
        ns=GOAL,
        id=0,
        kind="sphere",
        pose=Pose((0.84, 0.08, 0.87)),
        scale=(0.4, 0.4, 0.4),
        rgba=(0.25, 0.9, 1.0, 0.35),
        text="B",
    )
    e = hologram_entity(h, T)
    assert (e["id"], e["frame_id"], e["timestamp"]) == (
        "goal/0",
        "base_link",
        {"sec": 1_700_000_000, "nsec": 123_456_789},
    )
    assert e["cubes"] == [] and e["texts"] == [] and len(e["spheres"]) == 1
    sphere = e["spheres"][0]
    assert vec(sphere["pose"]["position"]) == (0.84, 0.08, 0.87)
    assert vec(sphere["size"]) == (0.4, 0.4, 0.4)
    assert rgba(sphere["color"]) == (0.25, 0.9, 1.0, 0.35)
    assert {"key": "text", "value": "B"} in e["metadata"]
    assert e["lifetime"] is None
    assert hologram_entity(Hologram(ns=GOAL, id=0, lifetime_s=1.5), T)["lifetime"] == {"sec": 1, "nsec": 500_000_000}


@pytest.mark.parametrize("orientation", [(0.0, 0.0, 0.0, 1.0), TILTED])
def test_a_ghost_is_the_gripper_shape_at_the_keypoint(orientation):
    kp = Pose((0.75, 0.3, 0.85), orientation)
    e = hologram_entity(
        Hologram(ns=GHOSTS, id=2, kind="gripper", pose=kp, scale=(1.0, 1.0, 1.0), rgba=(0.45, 1.0, 0.45, 0.55)), T
    )
    assert e["id"] == "ghosts/2" and len(e["cubes"]) == len(GRIPPER_SHAPE) == 3
    rot = quat_to_matrix(orientation)
    for cube, box in zip(e["cubes"], GRIPPER_SHAPE):
        np.testing.assert_allclose(position(cube), np.array(kp.position) + rot @ np.array(box.center), atol=1e-9)
        np.testing.assert_allclose(vec(cube["size"]), box.size)
        assert tuple(cube["pose"]["orientation"][k] for k in "xyzw") == orientation
        assert rgba(cube["color"]) == (0.45, 1.0, 0.45, 0.55)


def test_the_instruction_letter_is_text():
    e = hologram_entity(
        Hologram(
            ns=INSTRUCTION,
            id=0,
            kind="text",
            pose=Pose((1.0, 0.0, 1.2)),
            scale=(0.12,) * 3,
            rgba=(1.0, 0.95, 0.6, 0.95),
            text="C",
        ),
        T,
    )
    [text] = e["texts"]
    assert (text["text"], text["font_size"], text["billboard"]) == ("C", 0.12, True)
    assert vec(text["pose"]["position"]) == (1.0, 0.0, 1.2)
    assert rgba(text["color"]) == (1.0, 0.95, 0.6, 0.95)


def test_deletes_become_entity_deletions():
    a = Hologram(ns=GHOSTS, id=0, kind="gripper")
    b = Hologram(ns=GHOSTS, id=1, kind="gripper")
    g = Hologram(ns=GOAL, id=0)
    update, shown = hologram_update([a, b, g], {}, T)
    assert update["deletions"] == [] and [e["id"] for e in update["entities"]] == ["ghosts/0", "ghosts/1", "goal/0"]

    update, shown = hologram_update([Hologram(ns=GHOSTS, id=0, action="delete")], shown, T + 1)
    assert update == {
        "deletions": [
            {"timestamp": {"sec": 1_700_000_000, "nsec": 123_456_790}, "type": "MATCHING_ID", "id": "ghosts/0"}
        ],
        "entities": [],
    }
    assert set(shown) == {(GHOSTS, 1), (GOAL, 0)}

    # a namespace's deleteall deletes exactly that namespace's entities
    update, shown = hologram_update([Hologram(ns=GHOSTS, id=0, action="deleteall")], shown, T + 2)
    assert [(d["type"], d["id"]) for d in update["deletions"]] == [("MATCHING_ID", "ghosts/1")]
    assert set(shown) == {(GOAL, 0)}

    # deleted and added again in one message: only the replacement
    update, _ = hologram_update([Hologram(ns=GOAL, id=0, action="delete"), g], shown, T + 3)
    assert update["deletions"] == [] and [e["id"] for e in update["entities"]] == ["goal/0"]


def test_a_keyframe_deletes_everything_then_sends_the_whole_set():
    shown = {(GHOSTS, 5): Hologram(ns=GHOSTS, id=5, kind="gripper")}
    items = [Hologram(ns=ns, id=0, action="deleteall") for ns in (GOAL, GHOSTS, INSTRUCTION)]
    items.append(Hologram(ns=GOAL, id=0))
    update, held = hologram_update(items, shown, T, keyframe=True)
    assert [d["type"] for d in update["deletions"]] == ["ALL"]
    assert [e["id"] for e in update["entities"]] == ["goal/0"] and set(held) == {(GOAL, 0)}
    assert holograms_snapshot(held, T) == update


def test_an_episode_converted_and_applied_holds_what_the_core_shows():
    core = IntentHolograms(SCENE)
    held: dict[str, dict] = {}
    shown: dict = {}
    kps = [k.pose for k in B_FRONT.keypoints]
    steps = [lambda: core.on_trial(TrialEvent(kind="trial_start", trial_id=1, object="B", condition="goal+trajectory"))]
    steps += [
        lambda p=passed: core.on_plan(
            AssistPlan(target_goal="B", most_likely_grasp="B/front", remaining_keypoints=kps[p:], trial_id=1)
        )
        for passed in range(4)
    ]
    for i, step in enumerate(steps):
        update, shown = hologram_update(step(), shown, T + i)
        apply(held, update)
        assert set(held) == {f"{ns}/{i}" for ns, i in core.items}
    apply(held, hologram_update(core.keyframe().items, shown, T + 9, keyframe=True)[0])
    assert set(held) == {f"{ns}/{i}" for ns, i in core.items}
    update, shown = hologram_update(core.on_trial(TrialEvent(kind="trial_end", trial_id=1, object="B")), shown, T + 10)
    apply(held, update)
    assert held == {} and shown == {}


def test_the_scene_is_the_table_and_the_objects_with_their_letters():
    moved = Pose((0.7, 0.1, 1.0))
    update = scene_update(SCENE, {"B": moved}, T)
    by_id = {e["id"]: e for e in update["entities"]}
    assert set(by_id) == {"table"} | {f"object/{o.id}" for o in SCENE.objects}
    [table] = by_id["table"]["cubes"]
    top = SCENE.table.pose.position
    np.testing.assert_allclose(position(table), (top[0], top[1], top[2] - SCENE.table.size[2] / 2))
    assert vec(table["size"]) == SCENE.table.size
    for obj in SCENE.objects:
        e = by_id[f"object/{obj.id}"]
        at = moved if obj.id == "B" else obj.pose
        assert vec(e["cubes"][0]["pose"]["position"]) == at.position and vec(e["cubes"][0]["size"]) == obj.size
        assert e["texts"][0]["text"] == obj.id
        assert position(e["texts"][0])[2] > at.position[2] + obj.size[2] / 2  # above the object
    only = scene_update(SCENE, {}, T, table=False, only=["A"])
    assert [e["id"] for e in only["entities"]] == ["object/A"]


@pytest.mark.parametrize("b", [(0.3, 0.0, 0.0), (0.0, 0.0, -0.4), (0.0, 0.0, 0.5), (0.1, -0.2, 0.3)])
def test_a_link_is_a_cylinder_from_one_origin_to_the_next(b):
    a = np.array((0.2, 0.1, 1.0))
    end = a + np.array(b)
    cyl = segment_cylinder(a, end, 0.06, (1.0, 1.0, 1.0, 1.0))
    q = cyl["pose"]["orientation"]
    axis = quat_to_matrix([q[k] for k in "xyzw"]) @ np.array((0.0, 0.0, 1.0))  # a foxglove cylinder's length is z
    half = 0.5 * cyl["size"]["z"] * axis
    np.testing.assert_allclose(position(cyl) - half, a, atol=1e-9)
    np.testing.assert_allclose(position(cyl) + half, end, atol=1e-9)
    assert (cyl["size"]["x"], cyl["size"]["y"]) == (0.06, 0.06)
    assert segment_cylinder(a, a, 0.06, (1.0, 1.0, 1.0, 1.0)) is None


def test_the_arm_links_every_origin_and_draws_the_gripper_at_its_pose_and_aperture():
    from services.robot_sim.sim import ArmSim

    state = ArmSim(SCENE).step(None).state
    e = arm_entity(state, T)
    origins = [np.zeros(3)] + [np.array(lp.pose.position) for lp in state.link_poses]
    segments = [(a, b) for a, b in zip(origins, origins[1:]) if np.linalg.norm(b - a) > 1e-6]
    assert len(e["cylinders"]) == len(segments)
    for cyl, (a, b) in zip(e["cylinders"], segments):
        np.testing.assert_allclose(position(cyl), (a + b) / 2, atol=1e-9)
        assert math.isclose(cyl["size"]["z"], float(np.linalg.norm(b - a)))
    rot = quat_to_matrix(state.gripper_pose.orientation)
    for cube, box in zip(e["cubes"], gripper_boxes(state.gripper_aperture)):
        np.testing.assert_allclose(
            position(cube), np.array(state.gripper_pose.position) + rot @ np.array(box.center), atol=1e-9
        )


def test_transforms_put_base_link_in_world_and_the_anchor_under_base_link():
    [base] = frame_transforms(None, T)["transforms"]
    assert (base["parent_frame_id"], base["child_frame_id"]) == (WORLD_FRAME, BASE_FRAME)
    anchor = Pose((1.0, 2.0, 0.5), (0.0, 0.0, math.sin(0.4), math.cos(0.4)))  # base_link in headset_anchor
    _, inv = frame_transforms(anchor, T)["transforms"]
    assert (inv["parent_frame_id"], inv["child_frame_id"]) == (BASE_FRAME, ANCHOR_FRAME)
    # composing base_link-in-anchor with anchor-in-base_link is the identity
    r_ab, t_ab = quat_to_matrix(anchor.orientation), np.array(anchor.position)
    r_ba, t_ba = quat_to_matrix([inv["rotation"][k] for k in "xyzw"]), np.array(vec(inv["translation"]))
    np.testing.assert_allclose(r_ab @ r_ba, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r_ab @ t_ba + t_ab, 0.0, atol=1e-12)


def test_the_dicts_build_sdk_messages_that_encode():
    core = IntentHolograms(SCENE)
    core.on_trial(TrialEvent(kind="trial_start", trial_id=1, object="B", condition="goal+trajectory"))
    core.on_plan(
        AssistPlan(
            target_goal="B",
            most_likely_grasp="B/front",
            remaining_keypoints=[k.pose for k in B_FRONT.keypoints],
            trial_id=1,
        )
    )
    update, _ = hologram_update(core.keyframe().items, {}, T, keyframe=True)
    for d in (
        update,
        scene_update(SCENE, {}, T),
        hologram_update([Hologram(ns=GOAL, id=0, action="delete")], {(GOAL, 0): Hologram(ns=GOAL, id=0)}, T)[0],
    ):
        assert len(sdk_scene_update(d).encode()) > 0
    assert len(sdk_frame_transforms(frame_transforms(Pose((1.0, 0.0, 0.0)), T)).encode()) > 0


# --- the view's server ---------------------------------------------------------------------------


def _connectable(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_the_view_binds_a_free_port_and_close_releases_it():
    view = FoxgloveView(port=0)
    try:
        assert view.port > 0 and view.url == f"ws://127.0.0.1:{view.port}"
        assert _connectable(view.port)
    finally:
        view.close()
    assert wait_for(lambda: not _connectable(view.port), timeout=3.0)
    view.close()  # twice is fine


class Recorder:
    """Stands in for a channel with a subscriber: keeps what is logged."""

    def __init__(self) -> None:
        self.logged: list = []

    def has_sinks(self) -> bool:
        return True

    def log(self, msg) -> None:
        self.logged.append(msg)

    def close(self) -> None:
        pass


def test_viewer_calls_never_wait_for_the_sender():
    view = FoxgloveView(port=0)
    real_channels, view._channels = view._channels, {t: Recorder() for t in view._channels}
    gate = threading.Event()
    real_send = view._send
    view._send = lambda *a: (gate.wait(10.0), real_send(*a))  # a sender stuck on a slow network
    try:
        view.on_scene(SCENE)
        time.sleep(0.05)
        t0 = time.perf_counter()
        for i in range(500):
            view.on_robot_state(RobotState(tick=i, gripper_pose=SCENE.start_pose))
            view.on_holograms(IntentHolograms(SCENE).changes([Hologram(ns=GOAL, id=0)]), keyframe=False)
            view.on_status({"trial_id": i})
        assert time.perf_counter() - t0 < 0.5
        assert len(view._pending) == 500  # kept for the sender...
        gate.set()
        assert wait_for(lambda: view.sent[TOPIC_HOLOGRAMS] == 1)  # ...which sends one snapshot instead
        assert wait_for(lambda: view.sent[TOPIC_ARM] == 1)  # and the newest state only
        assert view._shown.keys() == {(GOAL, 0)}
    finally:
        gate.set()
        view.close()
        view._channels = real_channels
        for channel in real_channels.values():
            channel.close()


def test_nothing_is_converted_for_topics_nobody_subscribes_to():
    view = FoxgloveView(port=0)
    try:
        view.on_scene(SCENE)
        view.on_holograms(IntentHolograms(SCENE).changes([Hologram(ns=GOAL, id=0)]), keyframe=False)
        view.on_robot_state(RobotState(gripper_pose=SCENE.start_pose, object_poses={"B": Pose((0.7, 0.0, 1.0))}))
        assert wait_for(lambda: not view._dirty() and view._shown.keys() == {(GOAL, 0)})
        time.sleep(0.05)
        assert sum(view.sent.values()) == 0  # but the state is kept for the snapshots
        assert view._object_poses["B"] == Pose((0.7, 0.0, 1.0))
    finally:
        view.close()


def test_close_with_a_client_connected_returns_and_disconnects_it(sdk_log):
    _need_node()
    view = FoxgloveView(port=0)
    client = NodeClient(view.url, [TOPIC_HOLOGRAMS, TOPIC_STATUS])
    try:
        assert wait_for(lambda: len(client.events("subscribed")) == 2, timeout=10.0), client.lines
        closer = threading.Thread(target=view.close)
        closer.start()
        closer.join(5.0)
        assert not closer.is_alive()
        assert wait_for(lambda: client.events("close"), timeout=5.0)
    finally:
        view.close()
        client.close()
    assert sdk_log() == []


# --- an independent client during a scripted episode -----------------------------------------------


class NodeClient:
    """tests/js/foxglove_client.mjs as a subprocess; its JSON lines collected by a thread."""

    def __init__(self, url: str, topics: list[str]) -> None:
        self.lines: list[dict] = []
        self.held: dict[str, dict[str, dict]] = {}  # topic -> entity id -> entity, as the app holds them
        self.deleted: list[tuple[str, str, str]] = []  # (topic, type, id)
        self.status: list[dict] = []
        self._lock = threading.Lock()
        self.proc = subprocess.Popen(
            ["node", str(CLIENT), url, ",".join(topics), "60"],
            cwd=ROOT,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            msg = json.loads(line)
            with self._lock:
                self.lines.append(msg)
                if msg["event"] != "message":
                    continue
                if msg["topic"] == TOPIC_STATUS:
                    self.status.append(msg["data"])
                elif msg["schemaName"] == "foxglove.SceneUpdate":
                    self.deleted += [(msg["topic"], d["type"], d["id"]) for d in msg["data"]["deletions"]]
                    apply(self.held.setdefault(msg["topic"], {}), msg["data"])

    def entities(self, topic: str) -> dict[str, dict]:
        with self._lock:
            return dict(self.held.get(topic, {}))

    def events(self, kind: str) -> list[dict]:
        with self._lock:
            return [m for m in self.lines if m["event"] == kind]

    def close(self) -> str:
        """Stop the client; return its standard error."""
        if self.proc.poll() is None:
            self.proc.stdin.close()  # the client exits when its stdin closes
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(5.0)
        err = self.proc.stderr.read()
        self.proc.stdout.close()
        self.proc.stderr.close()
        return err


@pytest.fixture
def sdk_log(caplog):
    """The SDK's own complaints (its Rust server logs through Python logging, e.g. a listener
    callback that failed); a test asserts there were none."""
    caplog.set_level(logging.INFO, logger="foxglove_py")

    def problems() -> list[str]:
        return [
            r.getMessage() for r in caplog.records if r.name.startswith("foxglove") and r.levelno >= logging.WARNING
        ]

    return problems


def _need_node() -> None:
    if shutil.which("node") is None:
        pytest.skip("node is not installed: the independent Foxglove client is a Node.js script")
    missing = [p for p in ("@foxglove/ws-protocol", "ws", "protobufjs") if not (ROOT / "node_modules" / p).is_dir()]
    assert not missing, f"node_modules lacks {', '.join(missing)}: run `npm ci` in {ROOT}"


@pytest.fixture
def rig_with_view(make_node):
    """A VizNode with a FoxgloveView on a free port; keyframes and re-sends rare enough that a
    late client can only catch up from the snapshot sent when it subscribes."""
    _need_node()
    view = FoxgloveView(port=0, resend_s=60.0)
    node = make_node("viz_bridge", announce=False)
    viz = VizNode(node, IntentHolograms(SCENE, VizConfig(keyframe_hz=0.02, plan_timeout_s=30.0)), viewers=[view])
    stop = threading.Event()
    thread = threading.Thread(target=viz.run, args=(stop,), daemon=True)
    thread.start()
    yield viz, view
    stop.set()
    thread.join(5.0)  # run() closes its viewers on the way out
    view.close()


def _state(t_ms: int, gripper: Pose, held: str | None = None, at: Pose | None = None) -> RobotState:
    links = [
        LinkPose(name, Pose(p))
        for name, p in (
            ("torso_lift_link", (-0.09, 0.0, 1.08)),
            ("shoulder_pan_link", (0.03, 0.0, 1.08)),
            ("elbow_flex_link", (0.3, 0.05, 1.0)),
            ("wrist_flex_link", (0.45, 0.08, 0.85)),
        )
    ]
    links.append(LinkPose("gripper_link", gripper))
    return RobotState(
        stamp_ns=t_ms * 1_000_000,
        tick=t_ms,
        gripper_pose=gripper,
        gripper_aperture=0.1,
        held_object=held,
        object_poses={"B": at} if at else {},
        link_poses=links,
        trial_id=1,
    )


def test_a_late_foxglove_client_finds_the_sphere_at_the_goal_and_the_ghosts_at_the_keypoints(
    rig_with_view, make_node, sdk_log
):
    viz, view = rig_with_view
    study, arbiter, sim = make_node("study"), make_node("arbiter"), make_node("robot_sim")
    events, plans, states = (
        study.publisher(Topic.TRIAL_EVENT),
        arbiter.publisher(Topic.ASSIST_PLAN),
        sim.publisher(Topic.ROBOT_STATE),
    )
    assert events.wait_matched() and plans.wait_matched() and states.wait_matched()
    keypoints = [k.pose for k in B_FRONT.keypoints]

    def plan(passed: int) -> AssistPlan:
        return AssistPlan(
            target_goal="B", most_likely_grasp="B/front", remaining_keypoints=keypoints[passed:], alpha=0.5, trial_id=1
        )

    # the episode starts before any client is there
    events.put(TrialEvent(kind="trial_start", trial_id=1, object="B", condition="goal+trajectory"))
    assert wait_for(lambda: viz.trials.trial_id == 1)
    plans.put(plan(0))
    gripper = SCENE.start_pose
    states.put(_state(10, gripper))
    assert wait_for(lambda: len(viz.core.items) == 5)  # letter, sphere, three ghosts
    assert wait_for(lambda: view._state is not None and not view._state_dirty and not view._pending)
    time.sleep(0.2)  # all of it sent already: a late client gets nothing of it but the snapshots

    client = NodeClient(view.url, [TOPIC_HOLOGRAMS, TOPIC_SCENE, TOPIC_ARM, TOPIC_TF, TOPIC_STATUS])
    try:
        assert wait_for(
            lambda: (
                len(client.entities(TOPIC_HOLOGRAMS)) == 5
                and client.entities(TOPIC_ARM)
                and len(client.entities(TOPIC_SCENE)) == 1 + len(SCENE.objects)
                and client.status
            ),
            timeout=15.0,
        ), (client.lines[-5:], client.close())
        [opened] = client.events("open")
        assert opened["protocol"] == "foxglove.sdk.v1"
        [advertised] = client.events("advertise")
        schemas = {c["topic"]: (c["encoding"], c["schemaName"]) for c in advertised["channels"]}
        assert schemas[TOPIC_HOLOGRAMS] == ("protobuf", "foxglove.SceneUpdate")
        assert schemas[TOPIC_TF] == ("protobuf", "foxglove.FrameTransforms")
        assert schemas[TOPIC_STATUS][0] == "json"

        holo = client.entities(TOPIC_HOLOGRAMS)
        [sphere] = holo["goal/0"]["spheres"]
        assert vec(sphere["pose"]["position"]) == pytest.approx(B.pose.position)  # at the goal object
        assert rgba(sphere["color"]) == pytest.approx(VizConfig().sphere_rgba, abs=1e-6)
        for i, kp in enumerate(keypoints):  # a ghost gripper at every keypoint
            cubes = holo[f"ghosts/{i}"]["cubes"]
            assert len(cubes) == 3
            for cube, box in zip(cubes, GRIPPER_SHAPE):
                expected = np.array(kp.position) + quat_to_matrix(kp.orientation) @ np.array(box.center)
                np.testing.assert_allclose(position(cube), expected, atol=1e-5)
        assert holo["instruction/0"]["texts"][0]["text"] == "B"
        scene = client.entities(TOPIC_SCENE)
        assert vec(scene["object/B"]["cubes"][0]["pose"]["position"]) == pytest.approx(B.pose.position)
        arm = client.entities(TOPIC_ARM)["arm"]
        np.testing.assert_allclose(
            position(arm["cubes"][0]), np.array(gripper.position) + np.array(GRIPPER_SHAPE[0].center), atol=1e-5
        )
        assert client.status[-1]["instructed"] == "B" and client.status[-1]["target_goal"] == "B"

        # the assistant passes the first keypoint: its ghost goes
        plans.put(plan(1))
        assert wait_for(lambda: "ghosts/0" not in client.entities(TOPIC_HOLOGRAMS), timeout=5.0)
        assert (TOPIC_HOLOGRAMS, "MATCHING_ID", "ghosts/0") in client.deleted
        assert {"ghosts/1", "ghosts/2", "goal/0"} <= set(client.entities(TOPIC_HOLOGRAMS))
        # the arm moves and carries B: arm and object follow
        carried = Pose((0.7, 0.0, 1.0))
        states.put(_state(20, Pose((0.62, 0.0, 1.0)), held="B", at=carried))
        assert wait_for(
            lambda: (
                vec(client.entities(TOPIC_SCENE)["object/B"]["cubes"][0]["pose"]["position"])
                == pytest.approx(carried.position)
            ),
            timeout=5.0,
        )
        # the episode ends: everything goes
        events.put(TrialEvent(kind="trial_end", trial_id=1, object="B", success=True))
        assert wait_for(lambda: client.entities(TOPIC_HOLOGRAMS) == {}, timeout=5.0)
        assert {(t, i) for t, _, i in client.deleted} >= {
            (TOPIC_HOLOGRAMS, i) for i in ("goal/0", "ghosts/1", "ghosts/2", "instruction/0")
        }
        assert client.events("error") == []
    finally:
        err = client.close()
    assert "Error" not in err, err
    time.sleep(0.1)  # the server notices the client leave
    assert sdk_log() == []
