"""The live Foxglove view: the rig in 3-D in the Foxglove app, over foxglove-sdk's WebSocket server.

``FoxgloveView`` is a ``Viewer`` (services.viz_bridge.viewer). Open the Foxglove app, "Open
connection", Foxglove WebSocket, ``ws://HOST:8765`` (the server speaks the ``foxglove.sdk.v1``
subprotocol), and add a 3-D panel. Topics:

- ``/scene`` (foxglove.SceneUpdate): the table and the objects as cubes, each object's letter as
  text above it; an object that moves (a held one rides with the gripper) is re-sent.
- ``/arm`` (foxglove.SceneUpdate): one entity ``arm``: a cylinder between consecutive link
  origins of ``RobotState.link_poses`` (from base_link's origin up), a sphere at each joint, and
  the gripper as the boxes of ``services.robot_sim.body`` at its current pose and aperture.
- ``/holograms`` (foxglove.SceneUpdate): the intent holograms, one entity ``<ns>/<id>`` per
  Hologram: the goal sphere, ghost grippers (the open gripper's boxes at the keypoint, at the
  hologram's scale) and the instruction letter, in the Hologram's colours. A delete becomes a
  SceneEntityDeletion of that id; a deleteall of a namespace one for each of its entities; a
  keyframe one deletion of every entity, then the whole set.
- ``/tf`` (foxglove.FrameTransforms): ``base_link`` in ``world`` (identity: the robot's base is
  the world) and, once the headset is registered, ``headset_anchor`` in ``base_link`` (the
  inverse of AnchorTransform, which gives base_link in headset_anchor: a frame has one parent
  in a transform tree, and base_link's is world).
- ``/status`` (JSON): the status overlay dict (IntentHolograms.status()).

The SDK's server replays nothing to a late subscriber, so the view keeps the current state (the
holograms shown, the last robot state, the scene, the registration, the status) and sends a
topic's full snapshot when a client subscribes to it (``ServerListener.on_subscribe``); it also
re-sends the scene, arm, transforms and status every ``resend_s``. The SDK cannot address one
client, so a snapshot goes to every subscriber of the topic: snapshots are idempotent.

Never blocking: every Viewer call only stores what it got under a lock and wakes the view's
sender thread, which converts and logs (``Channel.log`` queues per client and drops the oldest
message for a slow one). The sender sends the newest robot state only, and hologram changes in
order, unless more than ``max_pending`` piled up, when it sends one snapshot instead.

The conversions from the rig's messages are pure functions returning plain dicts shaped like
the foxglove schemas (their field names, enums by name, times as ``{"sec", "nsec"}`` as in
foxglove's JSON encoding), so they are tested without a server and read like what a client
decodes; ``sdk_scene_update`` / ``sdk_frame_transforms`` build the SDK's objects from them
(foxglove.messages; the SDK encodes them as protobuf, the schema a FileDescriptorSet).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Iterable, Sequence

import foxglove
from foxglove import Channel
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.websocket import ServerListener
from foxglove import messages as fm

from common.messages import Hologram, HologramScene, Pose, RobotState, Scene, SceneObject, Table
from common.throttle import Throttle
from services.robot_sim.body import GRIPPER_SHAPE, Box, gripper_boxes

__all__ = [
    "FoxgloveView",
    "TOPIC_SCENE",
    "TOPIC_ARM",
    "TOPIC_HOLOGRAMS",
    "TOPIC_TF",
    "TOPIC_STATUS",
    "TOPICS",
    "WORLD_FRAME",
    "BASE_FRAME",
    "ANCHOR_FRAME",
    "vec3",
    "quat",
    "pose",
    "color",
    "stamp",
    "rotate",
    "compose",
    "entity",
    "deletion",
    "hologram_id",
    "hologram_entity",
    "gripper_cubes",
    "hologram_update",
    "holograms_snapshot",
    "table_entity",
    "object_entity",
    "scene_update",
    "segment_cylinder",
    "arm_entity",
    "arm_update",
    "frame_transforms",
    "sdk_scene_update",
    "sdk_frame_transforms",
]

log = logging.getLogger("sc.viz_bridge.foxglove")

TOPIC_SCENE, TOPIC_ARM, TOPIC_HOLOGRAMS, TOPIC_TF, TOPIC_STATUS = "/scene", "/arm", "/holograms", "/tf", "/status"
TOPICS = (TOPIC_SCENE, TOPIC_ARM, TOPIC_HOLOGRAMS, TOPIC_TF, TOPIC_STATUS)
WORLD_FRAME, BASE_FRAME, ANCHOR_FRAME = "world", "base_link", "headset_anchor"

#: What the arm and the scene look like (opaque: the Foxglove app is not an additive display).
TABLE_RGBA = (0.55, 0.42, 0.3, 1.0)
OBJECT_RGBA = (0.85, 0.55, 0.25, 0.9)
LABEL_RGBA = (1.0, 1.0, 1.0, 1.0)
LINK_RGBA = (0.82, 0.82, 0.85, 1.0)
JOINT_RGBA = (0.35, 0.45, 0.6, 1.0)
GRIPPER_RGBA = (0.6, 0.62, 0.68, 1.0)
#: Fetch's links are 6-7 cm across; the joints are drawn a little wider.
LINK_DIAMETER = 0.065
JOINT_DIAMETER = 0.08
LABEL_SIZE = 0.05

STATUS_SCHEMA = {
    "title": "sc.VizStatus",
    "type": "object",
    "properties": {
        "trial_id": {"type": "integer"},
        "instructed": {"type": ["string", "null"]},
        "condition": {"type": "string"},
        "inferred_goal": {"type": ["string", "null"]},
        "most_likely_goal": {"type": ["string", "null"]},
        "goal_probability": {"type": "number"},
        "alpha": {"type": ["number", "null"]},
        "target_goal": {"type": ["string", "null"]},
        "fallback": {"type": ["string", "null"]},
    },
}

Key = tuple[str, int]
Dict = dict


# --- pure conversions: the rig's messages -> foxglove schema dicts ----------------------------


def vec3(v: Sequence[float]) -> Dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def quat(q: Sequence[float]) -> Dict:
    """A quaternion (x, y, z, w), as ours and foxglove's are."""
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def pose(p: Pose) -> Dict:
    return {"position": vec3(p.position), "orientation": quat(p.orientation)}


def color(rgba: Sequence[float]) -> Dict:
    return {"r": float(rgba[0]), "g": float(rgba[1]), "b": float(rgba[2]), "a": float(rgba[3])}


def stamp(ns: int) -> Dict:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``v`` rotated by the unit quaternion ``q`` (x, y, z, w)."""
    x, y, z, w = q
    # t = 2 (u x v); v' = v + w t + u x t
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + (y * tz - z * ty), v[1] + w * ty + (z * tx - x * tz), v[2] + w * tz + (x * ty - y * tx))


def _qmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def compose(parent: Pose, offset: Sequence[float]) -> tuple[float, float, float]:
    """The point ``offset`` of ``parent``'s frame, in the frame ``parent`` is given in."""
    r = rotate(parent.orientation, offset)
    p = parent.position
    return (p[0] + r[0], p[1] + r[1], p[2] + r[2])


def entity(
    id: str,
    stamp_ns: int,
    frame_id: str = BASE_FRAME,
    *,
    cubes: Iterable[Dict] = (),
    spheres: Iterable[Dict] = (),
    cylinders: Iterable[Dict] = (),
    texts: Iterable[Dict] = (),
    metadata: dict[str, str] | None = None,
    lifetime_s: float = 0.0,
) -> Dict:
    """A SceneEntity. ``frame_locked``: it follows its frame as that moves in the display frame."""
    return {
        "timestamp": stamp(stamp_ns),
        "frame_id": frame_id,
        "id": id,
        "lifetime": stamp(int(round(lifetime_s * 1e9))) if lifetime_s > 0 else None,
        "frame_locked": True,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
        "cubes": list(cubes),
        "spheres": list(spheres),
        "cylinders": list(cylinders),
        "texts": list(texts),
    }


def deletion(stamp_ns: int, id: str | None = None) -> Dict:
    """A SceneEntityDeletion of entity ``id``, or of every entity of the topic (``id`` None)."""
    if id is None:
        return {"timestamp": stamp(stamp_ns), "type": "ALL", "id": ""}
    return {"timestamp": stamp(stamp_ns), "type": "MATCHING_ID", "id": id}


def hologram_id(ns: str, id: int) -> str:
    return f"{ns}/{id}"


def gripper_cubes(
    at: Pose, rgba: Sequence[float], boxes: Sequence[Box] = GRIPPER_SHAPE, scale: Sequence[float] = (1.0, 1.0, 1.0)
) -> list[Dict]:
    """The gripper's boxes (in gripper_link's frame) as cubes, gripper_link at ``at``."""
    out = []
    for box in boxes:
        centre = compose(at, [c * s for c, s in zip(box.center, scale)])
        out.append(
            {
                "pose": pose(Pose(centre, at.orientation)),
                "size": vec3([d * s for d, s in zip(box.size, scale)]),
                "color": color(rgba),
            }
        )
    return out


def hologram_entity(h: Hologram, stamp_ns: int) -> Dict:
    """One added Hologram as a SceneEntity ``<ns>/<id>`` in its frame."""
    meta: dict[str, str] = {"kind": h.kind}
    if h.text:
        meta["text"] = h.text
    common: dict[str, Any] = {"metadata": meta, "lifetime_s": h.lifetime_s}
    eid = hologram_id(h.ns, h.id)
    if h.kind == "sphere":
        return entity(
            eid,
            stamp_ns,
            h.frame,
            spheres=[{"pose": pose(h.pose), "size": vec3(h.scale), "color": color(h.rgba)}],
            **common,
        )
    if h.kind == "gripper":
        return entity(eid, stamp_ns, h.frame, cubes=gripper_cubes(h.pose, h.rgba, scale=h.scale), **common)
    return entity(
        eid,
        stamp_ns,
        h.frame,
        texts=[
            {
                "pose": pose(h.pose),
                "billboard": True,
                "font_size": float(h.scale[2]),
                "scale_invariant": False,
                "color": color(h.rgba),
                "text": h.text,
            }
        ],
        **common,
    )


def hologram_update(
    items: Iterable[Hologram], shown: dict[Key, Hologram], stamp_ns: int, keyframe: bool = False
) -> tuple[Dict, dict[Key, Hologram]]:
    """The SceneUpdate for one HologramScene's items applied in order to ``shown`` (what the
    client holds), and what it holds afterwards (``shown`` itself is not changed). A keyframe
    becomes the deletion of every entity and then the whole new set."""
    held = dict(shown)
    deleted: dict[str, None] = {}  # ordered set of entity ids to delete
    added: dict[str, Dict] = {}
    for h in items:
        if h.action == "deleteall":
            for key in [k for k in held if k[0] == h.ns]:
                del held[key]
                deleted[hologram_id(*key)] = None
                added.pop(hologram_id(*key), None)
        elif h.action == "delete":
            held.pop((h.ns, h.id), None)
            deleted[hologram_id(h.ns, h.id)] = None
            added.pop(hologram_id(h.ns, h.id), None)
        else:
            held[(h.ns, h.id)] = h
            added[hologram_id(h.ns, h.id)] = hologram_entity(h, stamp_ns)
    if keyframe:
        return holograms_snapshot(held, stamp_ns), held
    # Deletions are applied before entities: an id deleted and then re-added in one message is
    # only an addition (replacing it).
    dels = [deletion(stamp_ns, i) for i in deleted if i not in added]
    return {"deletions": dels, "entities": list(added.values())}, held


def holograms_snapshot(shown: dict[Key, Hologram], stamp_ns: int) -> Dict:
    """Everything shown, after deleting every entity the client may hold."""
    return {"deletions": [deletion(stamp_ns)], "entities": [hologram_entity(h, stamp_ns) for h in shown.values()]}


def table_entity(table: Table, stamp_ns: int) -> Dict:
    """The table as a cube: its pose is the centre of the top surface."""
    centre = compose(table.pose, (0.0, 0.0, -0.5 * table.size[2]))
    return entity(
        "table",
        stamp_ns,
        cubes=[
            {"pose": pose(Pose(centre, table.pose.orientation)), "size": vec3(table.size), "color": color(TABLE_RGBA)}
        ],
    )


def object_entity(obj: SceneObject, at: Pose, stamp_ns: int) -> Dict:
    """An object as a cube of its bounding box at ``at``, its letter floating above it."""
    label = (at.position[0], at.position[1], at.position[2] + 0.5 * obj.size[2] + 0.6 * LABEL_SIZE)
    return entity(
        f"object/{obj.id}",
        stamp_ns,
        metadata={"object": obj.id, "name": obj.name},
        cubes=[{"pose": pose(at), "size": vec3(obj.size), "color": color(OBJECT_RGBA)}],
        texts=[
            {
                "pose": pose(Pose(label)),
                "billboard": True,
                "font_size": LABEL_SIZE,
                "scale_invariant": False,
                "color": color(LABEL_RGBA),
                "text": obj.id,
            }
        ],
    )


def scene_update(
    scene: Scene, object_poses: dict[str, Pose], stamp_ns: int, *, table: bool = True, only: Iterable[str] | None = None
) -> Dict:
    """The table (unless ``table`` is False) and the objects (those in ``only``, else all) at
    their current poses (``object_poses``, else the scene's)."""
    wanted = None if only is None else set(only)
    entities = [table_entity(scene.table, stamp_ns)] if table else []
    entities += [
        object_entity(o, object_poses.get(o.id, o.pose), stamp_ns)
        for o in scene.objects
        if wanted is None or o.id in wanted
    ]
    return {"deletions": [], "entities": entities}


def segment_cylinder(a: Sequence[float], b: Sequence[float], diameter: float, rgba: Sequence[float]) -> Dict | None:
    """A cylinder from point ``a`` to point ``b`` (a foxglove cylinder runs along its pose's z),
    or None when they coincide."""
    d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    length = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    if length < 1e-6:
        return None
    ux, uy, uz = d[0] / length, d[1] / length, d[2] / length
    if uz < -1.0 + 1e-9:
        q = (1.0, 0.0, 0.0, 0.0)  # half a turn about x
    else:  # the shortest rotation taking +z to u: axis z x u, angle acos(uz)
        x, y, w = -uy, ux, 1.0 + uz
        n = math.sqrt(x * x + y * y + w * w)
        q = (x / n, y / n, 0.0, w / n)
    mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2)
    return {
        "pose": pose(Pose(mid, q)),
        "size": vec3((diameter, diameter, length)),
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color(rgba),
    }


def arm_entity(state: RobotState, stamp_ns: int) -> Dict:
    """The arm: cylinders between consecutive link origins (from base_link's), spheres at the
    joints, and the gripper's boxes at its pose and aperture."""
    origins: list[tuple[float, float, float]] = []
    if state.link_poses:
        origins = [(0.0, 0.0, 0.0)] + [lp.pose.position for lp in state.link_poses if lp.name != "gripper_link"]
        origins.append(state.gripper_pose.position)
    cylinders = [
        c
        for c in (segment_cylinder(a, b, LINK_DIAMETER, LINK_RGBA) for a, b in zip(origins, origins[1:]))
        if c is not None
    ]
    spheres = [
        {"pose": pose(Pose(o)), "size": vec3((JOINT_DIAMETER,) * 3), "color": color(JOINT_RGBA)} for o in origins[1:-1]
    ]
    cubes = gripper_cubes(state.gripper_pose, GRIPPER_RGBA, gripper_boxes(state.gripper_aperture))
    return entity(
        "arm",
        stamp_ns,
        cylinders=cylinders,
        spheres=spheres,
        cubes=cubes,
        metadata={"held_object": state.held_object or ""},
    )


def arm_update(state: RobotState, stamp_ns: int) -> Dict:
    return {"deletions": [], "entities": [arm_entity(state, stamp_ns)]}


def frame_transforms(anchor: Pose | None, stamp_ns: int) -> Dict:
    """base_link in world (identity) and, when registered, headset_anchor in base_link (the
    inverse of ``anchor``, base_link in headset_anchor)."""
    out = [
        {
            "timestamp": stamp(stamp_ns),
            "parent_frame_id": WORLD_FRAME,
            "child_frame_id": BASE_FRAME,
            "translation": vec3((0.0, 0.0, 0.0)),
            "rotation": quat((0.0, 0.0, 0.0, 1.0)),
        }
    ]
    if anchor is not None:
        x, y, z, w = anchor.orientation
        n = math.sqrt(x * x + y * y + z * z + w * w)
        inv = (-x / n, -y / n, -z / n, w / n)
        t = rotate(inv, anchor.position)
        out.append(
            {
                "timestamp": stamp(stamp_ns),
                "parent_frame_id": BASE_FRAME,
                "child_frame_id": ANCHOR_FRAME,
                "translation": vec3((-t[0], -t[1], -t[2])),
                "rotation": quat(inv),
            }
        )
    return {"transforms": out}


# --- dicts -> foxglove-sdk objects -------------------------------------------------------------

_DELETION_TYPES = {"ALL": fm.SceneEntityDeletionType.All, "MATCHING_ID": fm.SceneEntityDeletionType.MatchingId}


def _sdk_time(d: Dict | None, cls):
    return None if d is None else cls(d["sec"], d["nsec"])


def _sdk_pose(d: Dict) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(**d["position"]), orientation=fm.Quaternion(**d["orientation"]))


def _sdk_primitive(cls, d: Dict):
    kw = dict(d)
    kw["pose"] = _sdk_pose(d["pose"])
    kw["color"] = fm.Color(**d["color"])
    if "size" in d:
        kw["size"] = fm.Vector3(**d["size"])
    return cls(**kw)


def _sdk_entity(d: Dict) -> fm.SceneEntity:
    return fm.SceneEntity(
        timestamp=_sdk_time(d["timestamp"], fm.Timestamp),
        frame_id=d["frame_id"],
        id=d["id"],
        lifetime=_sdk_time(d["lifetime"], fm.Duration),
        frame_locked=d["frame_locked"],
        metadata=[fm.KeyValuePair(key=m["key"], value=m["value"]) for m in d["metadata"]],
        cubes=[_sdk_primitive(fm.CubePrimitive, c) for c in d["cubes"]],
        spheres=[_sdk_primitive(fm.SpherePrimitive, s) for s in d["spheres"]],
        cylinders=[_sdk_primitive(fm.CylinderPrimitive, c) for c in d["cylinders"]],
        texts=[_sdk_primitive(fm.TextPrimitive, t) for t in d["texts"]],
    )


def sdk_scene_update(d: Dict) -> fm.SceneUpdate:
    """A foxglove.SceneUpdate from the dict of ``hologram_update``, ``scene_update`` etc."""
    return fm.SceneUpdate(
        deletions=[
            fm.SceneEntityDeletion(
                timestamp=_sdk_time(x["timestamp"], fm.Timestamp), type=_DELETION_TYPES[x["type"]], id=x["id"]
            )
            for x in d["deletions"]
        ],
        entities=[_sdk_entity(e) for e in d["entities"]],
    )


def sdk_frame_transforms(d: Dict) -> fm.FrameTransforms:
    return fm.FrameTransforms(
        transforms=[
            fm.FrameTransform(
                timestamp=_sdk_time(t["timestamp"], fm.Timestamp),
                parent_frame_id=t["parent_frame_id"],
                child_frame_id=t["child_frame_id"],
                translation=fm.Vector3(**t["translation"]),
                rotation=fm.Quaternion(**t["rotation"]),
            )
            for t in d["transforms"]
        ]
    )


# --- the view ------------------------------------------------------------------------------------


class _Listener(ServerListener):
    """foxglove-sdk's ServerListener (its other callbacks do nothing): a new subscription asks
    for that topic's snapshot."""

    def __init__(self, view: "FoxgloveView") -> None:
        self._view = view

    def on_subscribe(self, client, channel) -> None:
        self._view._want_snapshot(channel.topic)


class FoxgloveView:
    """A Viewer serving the rig to the Foxglove app (see the module's docstring).

    ``port`` 0 picks a free port; ``.port`` is the one bound and ``.url`` the address to open.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        resend_s: float = 2.0,
        max_pending: int = 64,
        name: str = "shared-control rig",
    ) -> None:
        self.resend_s, self.max_pending = resend_s, max_pending
        self._cond = threading.Condition()
        self._closed = False
        # what the Viewer calls left for the sender (guarded by _cond)
        self._scene: Scene | None = None
        self._scene_dirty = False
        self._pending: list[tuple[list[Hologram], bool]] = []
        self._state: RobotState | None = None
        self._state_dirty = False
        self._status: dict | None = None
        self._status_dirty = False
        self._anchor: Pose | None = None
        self._anchor_dirty = False
        self._snapshots: set[str] = set()
        # the sender's own (only its thread touches these)
        self._shown: dict[Key, Hologram] = {}
        self._object_poses: dict[str, Pose] = {}
        self._last_stamp = 0
        self._errors = Throttle(5.0)
        self.sent: dict[str, int] = dict.fromkeys(TOPICS, 0)  # messages logged per topic

        self._context = foxglove.Context()
        self._channels: dict[str, SceneUpdateChannel | FrameTransformsChannel | Channel] = {
            TOPIC_SCENE: SceneUpdateChannel(TOPIC_SCENE, context=self._context),
            TOPIC_ARM: SceneUpdateChannel(TOPIC_ARM, context=self._context),
            TOPIC_HOLOGRAMS: SceneUpdateChannel(TOPIC_HOLOGRAMS, context=self._context),
            TOPIC_TF: FrameTransformsChannel(TOPIC_TF, context=self._context),
            TOPIC_STATUS: Channel(TOPIC_STATUS, schema=STATUS_SCHEMA, context=self._context),
        }
        self._server = foxglove.start_server(
            name=name, host=host, port=port, server_listener=_Listener(self), context=self._context
        )
        self.host, self.port = host, self._server.port
        self.url = f"ws://[{host}]:{self.port}" if ":" in host else f"ws://{host}:{self.port}"
        self._thread = threading.Thread(target=self._run, name="foxglove-view", daemon=True)
        self._thread.start()
        log.info("Foxglove view on %s", self.url)

    # --- the Viewer protocol: store and wake the sender, nothing more ---
    def on_scene(self, scene: Scene) -> None:
        with self._cond:
            self._scene, self._scene_dirty = scene, True
            self._cond.notify()

    def on_holograms(self, msg: HologramScene, keyframe: bool) -> None:
        with self._cond:
            self._pending.append((list(msg.items), keyframe))
            self._cond.notify()

    def on_robot_state(self, state: RobotState) -> None:
        with self._cond:
            self._state, self._state_dirty = state, True
            self._cond.notify()

    def on_status(self, status: dict) -> None:
        with self._cond:
            self._status, self._status_dirty = dict(status), True
            self._cond.notify()

    def on_anchor(self, pose: Pose) -> None:
        with self._cond:
            self._anchor, self._anchor_dirty = pose, True
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=5.0)
        self._server.stop()
        for channel in self._channels.values():
            channel.close()

    def __enter__(self) -> "FoxgloveView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _want_snapshot(self, topic: str) -> None:
        with self._cond:
            self._snapshots.add(topic)
            self._cond.notify()

    # --- the sender thread ---
    def _stamp(self) -> int:
        """Wall-clock ns, strictly increasing: a deletion is never older than what it deletes."""
        self._last_stamp = max(time.time_ns(), self._last_stamp + 1)
        return self._last_stamp

    def _dirty(self) -> bool:
        return bool(
            self._pending
            or self._snapshots
            or self._scene_dirty
            or self._state_dirty
            or self._status_dirty
            or self._anchor_dirty
        )

    def _run(self) -> None:
        next_resend = time.monotonic() + self.resend_s
        while True:
            with self._cond:
                while not self._closed and not self._dirty() and time.monotonic() < next_resend:
                    self._cond.wait(timeout=max(0.0, next_resend - time.monotonic()))
                if self._closed:
                    return
                resend = time.monotonic() >= next_resend
                if resend:
                    next_resend = time.monotonic() + self.resend_s
                    self._snapshots |= {TOPIC_SCENE, TOPIC_ARM, TOPIC_TF, TOPIC_STATUS}
                snapshots, self._snapshots = self._snapshots, set()
                pending, self._pending = self._pending, []
                scene, scene_dirty, self._scene_dirty = self._scene, self._scene_dirty, False
                state, state_dirty, self._state_dirty = self._state, self._state_dirty, False
                status, status_dirty, self._status_dirty = self._status, self._status_dirty, False
                anchor, anchor_dirty, self._anchor_dirty = self._anchor, self._anchor_dirty, False
            try:
                self._send(
                    snapshots,
                    pending,
                    scene,
                    scene_dirty,
                    state,
                    state_dirty,
                    status,
                    status_dirty,
                    anchor,
                    anchor_dirty,
                )
            except Exception:  # noqa: BLE001 - the sender must outlive one bad message
                if self._errors.ready():
                    log.exception("Foxglove view: sending failed")

    def _log(self, topic: str, msg) -> None:
        self._channels[topic].log(msg)
        self.sent[topic] += 1

    def _send(
        self,
        snapshots: set[str],
        pending: list[tuple[list[Hologram], bool]],
        scene: Scene | None,
        scene_dirty: bool,
        state: RobotState | None,
        state_dirty: bool,
        status: dict | None,
        status_dirty: bool,
        anchor: Pose | None,
        anchor_dirty: bool,
    ) -> None:
        now = self._stamp()
        # Only topics someone subscribes to are converted; the state is kept whatever happens,
        # and a client that subscribes later gets its snapshot (asked for by on_subscribe).
        live = {topic for topic, channel in self._channels.items() if channel.has_sinks()}
        # holograms: the changes in order, or one snapshot (asked for, or too many piled up)
        if TOPIC_HOLOGRAMS in snapshots or len(pending) > self.max_pending:
            for items, keyframe in pending:
                _, self._shown = hologram_update(items, self._shown, now, keyframe)
            if TOPIC_HOLOGRAMS in live:
                self._log(TOPIC_HOLOGRAMS, sdk_scene_update(holograms_snapshot(self._shown, now)))
        else:
            for items, keyframe in pending:
                update, self._shown = hologram_update(items, self._shown, now, keyframe)
                if TOPIC_HOLOGRAMS in live and (update["deletions"] or update["entities"]):
                    self._log(TOPIC_HOLOGRAMS, sdk_scene_update(update))
        # the scene, and objects that moved
        moved: list[str] = []
        if state is not None and state_dirty:
            moved = [k for k, p in state.object_poses.items() if self._object_poses.get(k) != p]
            self._object_poses.update(state.object_poses)
        if scene is not None and TOPIC_SCENE in live:
            if scene_dirty or TOPIC_SCENE in snapshots:
                self._log(TOPIC_SCENE, sdk_scene_update(scene_update(scene, self._object_poses, now)))
            elif moved:
                self._log(
                    TOPIC_SCENE, sdk_scene_update(scene_update(scene, self._object_poses, now, table=False, only=moved))
                )
        if state is not None and TOPIC_ARM in live and (state_dirty or TOPIC_ARM in snapshots):
            self._log(TOPIC_ARM, sdk_scene_update(arm_update(state, now)))
        if TOPIC_TF in live and (anchor_dirty or TOPIC_TF in snapshots):
            self._log(TOPIC_TF, sdk_frame_transforms(frame_transforms(anchor, now)))
        if status is not None and TOPIC_STATUS in live and (status_dirty or TOPIC_STATUS in snapshots):
            self._log(TOPIC_STATUS, status)
