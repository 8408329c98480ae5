"""The recording's 3-D channels: the rig as ``foxglove.SceneUpdate`` messages, JSON-encoded.

The conversions are the live Foxglove view's (``services.viz_bridge.foxglove_view``: the same
entities, ids and colours), imported, not copied. That module shapes plain dicts after the
foxglove schemas with enums by name; Foxglove's JSON encoding wants them as in its published
JSON Schemas (``foxglove/schemas``, ``jsonschema/SceneUpdate.json``), so ``json_scene_update``
turns a deletion's ``type`` into its number (MATCHING_ID 0, ALL 1), an unset lifetime into the
zero duration (forever) and gives every entity all of its primitive lists. foxglove-sdk ships
SceneUpdate's schema only as protobuf (``foxglove.messages.SceneUpdate.get_schema()``), so the
JSON Schema is written here (``SCENE_UPDATE_SCHEMA``, named ``foxglove.SceneUpdate``, which is
how the Foxglove app recognises the type), covering the primitives the rig draws.

Channels: ``/holograms_3d`` (every HologramScene: goal sphere, ghost grippers, letter; a
keyframe, i.e. deletealls followed by adds, becomes a delete-all then the whole set, so seeking
in a replay shows the right set within a second), ``/scene_3d`` (table and objects once the
scene is known, then each object that moved, at most every ``period_ns``) and ``/arm_3d`` (the
arm, at most every ``period_ns`` of log time).
"""

from __future__ import annotations

from typing import Any

from common.messages import Hologram, HologramScene, Pose, RobotState, Scene
from services.viz_bridge.foxglove_view import arm_update, hologram_update, scene_update

__all__ = [
    "TOPIC_HOLOGRAMS_3D",
    "TOPIC_SCENE_3D",
    "TOPIC_ARM_3D",
    "SCENE_UPDATE_SCHEMA",
    "json_scene_update",
    "is_keyframe",
    "Scene3D",
]

TOPIC_HOLOGRAMS_3D, TOPIC_SCENE_3D, TOPIC_ARM_3D = "/holograms_3d", "/scene_3d", "/arm_3d"
DELETION_TYPES = {"MATCHING_ID": 0, "ALL": 1}
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


# --- the JSON Schema (after foxglove's published jsonschema/SceneUpdate.json) ----------------


def _obj(title: str, props: dict[str, Any]) -> dict:
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


_NUM = {"type": "number"}
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
}
_VEC3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CYLINDER = _obj(
    "foxglove.CylinderPrimitive",
    {"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR},
)
_TEXT = _obj(
    "foxglove.TextPrimitive",
    {
        "pose": _POSE,
        "billboard": {"type": "boolean"},
        "font_size": _NUM,
        "scale_invariant": {"type": "boolean"},
        "color": _COLOR,
        "text": {"type": "string"},
    },
)
_UNUSED = {"type": "array", "maxItems": 0, "description": "not drawn by the rig: always empty"}
_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _DURATION,
        "frame_locked": {"type": "boolean"},
        "metadata": {
            "type": "array",
            "items": _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}}),
        },
        "arrows": _UNUSED,
        "cubes": {"type": "array", "items": _CUBE},
        "spheres": {"type": "array", "items": _SPHERE},
        "cylinders": {"type": "array", "items": _CYLINDER},
        "lines": _UNUSED,
        "triangles": _UNUSED,
        "texts": {"type": "array", "items": _TEXT},
        "models": _UNUSED,
    },
)
_DELETION = _obj(
    "foxglove.SceneEntityDeletion",
    {
        "timestamp": _TIME,
        "type": {
            "title": "foxglove.SceneEntityDeletionType",
            "oneOf": [{"title": name, "const": value} for name, value in DELETION_TYPES.items()],
        },
        "id": {"type": "string"},
    },
)
SCENE_UPDATE_SCHEMA: dict = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene (the rig's subset of foxglove's schema)",
    "type": "object",
    "properties": {"deletions": {"type": "array", "items": _DELETION}, "entities": {"type": "array", "items": _ENTITY}},
    "required": ["deletions", "entities"],
}


def json_scene_update(d: dict) -> dict:
    """A foxglove_view SceneUpdate dict in Foxglove's JSON encoding (see the module's docstring)."""
    deletions = [{**x, "type": DELETION_TYPES[x["type"]]} for x in d["deletions"]]
    entities = []
    for e in d["entities"]:
        e = {**e, "lifetime": e.get("lifetime") or {"sec": 0, "nsec": 0}}
        for name in _PRIMITIVES:
            e.setdefault(name, [])
        entities.append(e)
    return {"deletions": deletions, "entities": entities}


def is_keyframe(items: list[Hologram]) -> bool:
    """A viz_bridge keyframe: one or more deletealls, then only additions."""
    n = 0
    while n < len(items) and items[n].action == "deleteall":
        n += 1
    return n > 0 and all(h.action == "add" for h in items[n:])


class Scene3D:
    """What the 3-D channels hold, stepped with the recorded messages (no I/O). Each method
    returns the (topic, JSON dict) pairs to write, stamped ``stamp_ns`` (the recording's log time)."""

    def __init__(self, period_ns: int = 100_000_000) -> None:
        self.period_ns = period_ns
        self._shown: dict = {}
        self._scene: Scene | None = None
        self._poses: dict[str, Pose] = {}
        self._sent_poses: dict[str, Pose] = {}
        self._last_arm = -(1 << 62)
        self._last_objects = -(1 << 62)

    def on_holograms(self, msg: HologramScene, stamp_ns: int) -> list[tuple[str, dict]]:
        update, self._shown = hologram_update(msg.items, self._shown, stamp_ns, keyframe=is_keyframe(msg.items))
        if not (update["deletions"] or update["entities"]):
            return []
        return [(TOPIC_HOLOGRAMS_3D, json_scene_update(update))]

    def on_scene(self, scene: Scene, stamp_ns: int) -> list[tuple[str, dict]]:
        self._scene = scene
        self._sent_poses = dict(self._poses)
        return [(TOPIC_SCENE_3D, json_scene_update(scene_update(scene, self._poses, stamp_ns)))]

    def on_state(self, state: RobotState, stamp_ns: int) -> list[tuple[str, dict]]:
        self._poses.update(state.object_poses)
        out: list[tuple[str, dict]] = []
        if stamp_ns - self._last_arm >= self.period_ns:
            self._last_arm = stamp_ns
            out.append((TOPIC_ARM_3D, json_scene_update(arm_update(state, stamp_ns))))
        if self._scene is not None and stamp_ns - self._last_objects >= self.period_ns:
            moved = [k for k, p in self._poses.items() if self._sent_poses.get(k) != p]
            if moved:
                self._last_objects = stamp_ns
                self._sent_poses.update({k: self._poses[k] for k in moved})
                out.append(
                    (
                        TOPIC_SCENE_3D,
                        json_scene_update(scene_update(self._scene, self._poses, stamp_ns, table=False, only=moved)),
                    )
                )
        return out
