"""The task scene: loading and validating scene files, and serving the scene over zenoh.

A scene file is TOML with the fields of ``common.messages.Scene``; poses are written as
``[[x, y, z], [qx, qy, qz, qw]]`` in ``base_link``. Type errors come from msgspec and name
the field (``$.objects[1].grasps[0].keypoints[2].pose[0][2]``); the rules msgspec cannot
express are checked here and name the field the same way.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from pathlib import Path

import msgspec

from common.keys import Topic
from common.messages import Pose, Scene
from common.service import Node

__all__ = [
    "DEFAULT_SCENE",
    "SceneError",
    "load_scene",
    "parse_scene",
    "validate_scene",
    "serve_scene",
    "fetch_scene",
    "resolve_scene",
    "grasp_ids",
]

#: The default scene shipped with the project: a table in front of the Fetch with four
#: objects A-D (B is the houseplant), 1-3 grasps each.
DEFAULT_SCENE = Path(__file__).with_name("scenes") / "default.toml"

MAX_GRASPS = 3
KEYPOINTS = (2, 3)
#: A scene lies within the arm's reach around base_link; anything beyond is a typo.
WORKSPACE_M = 3.0


class SceneError(ValueError):
    """A scene file that is not a valid scene; the message names the field."""


def _check_pose(where: str, pose: Pose) -> None:
    norm = math.sqrt(sum(c * c for c in pose.orientation))
    if abs(norm - 1.0) > 1e-3:
        raise SceneError(
            f"{where}: orientation has norm {norm:.4f}, allowed 1 +/- 0.001 (a unit quaternion x, y, z, w)"
        )
    if any(abs(c) > WORKSPACE_M for c in pose.position):
        raise SceneError(f"{where}: position {pose.position} is outside +/-{WORKSPACE_M} m of base_link")


def validate_scene(scene: Scene) -> Scene:
    """Check the rules the schema cannot express; return ``scene`` or raise SceneError."""
    if not scene.objects:
        raise SceneError("$.objects: a scene needs at least one object")
    _check_pose("$.start_pose", scene.start_pose)
    _check_pose("$.table.pose", scene.table.pose)
    seen: set[str] = set()
    for i, obj in enumerate(scene.objects):
        where = f"$.objects[{i}]"
        if not obj.id or "/" in obj.id or obj.id in seen:
            raise SceneError(f"{where}.id: {obj.id!r} must be non-empty, unique and without '/'")
        seen.add(obj.id)
        _check_pose(f"{where}.pose", obj.pose)
        if not 1 <= len(obj.grasps) <= MAX_GRASPS:
            raise SceneError(f"{where}.grasps: {len(obj.grasps)} grasps, allowed 1-{MAX_GRASPS}")
        grasp_seen: set[str] = set()
        for j, grasp in enumerate(obj.grasps):
            gw = f"{where}.grasps[{j}]"
            if not grasp.id or "/" in grasp.id or grasp.id in grasp_seen:
                raise SceneError(f"{gw}.id: {grasp.id!r} must be non-empty, unique within the object and without '/'")
            grasp_seen.add(grasp.id)
            n = len(grasp.keypoints)
            if not KEYPOINTS[0] <= n <= KEYPOINTS[1]:
                raise SceneError(f"{gw}.keypoints: {n} keypoints, allowed {KEYPOINTS[0]}-{KEYPOINTS[1]}")
            if grasp.keypoints[-1].label != "grasp":
                raise SceneError(f"{gw}.keypoints[{n - 1}].label: the last keypoint must be 'grasp'")
            for k, kp in enumerate(grasp.keypoints):
                _check_pose(f"{gw}.keypoints[{k}].pose", kp.pose)
    return scene


def parse_scene(text: str | bytes) -> Scene:
    """Decode and validate scene TOML."""
    try:
        scene = msgspec.toml.decode(text, type=Scene)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise SceneError(f"scene: {exc}") from exc
    return validate_scene(scene)


def load_scene(path: str | Path = DEFAULT_SCENE) -> Scene:
    """Load and validate the scene file at ``path`` (the default scene when omitted)."""
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise SceneError(f"scene: cannot read {path}: {exc.strerror}") from exc
    try:
        return parse_scene(text)
    except SceneError as exc:
        raise SceneError(f"{path}: {exc}") from exc


def grasp_ids(scene: Scene) -> list[str]:
    """Ids ``"<object>/<grasp>"`` of every grasp, goal by goal: the HMM's state order."""
    return [f"{obj.id}/{g.id}" for obj in scene.objects for g in obj.grasps]


def serve_scene(node: Node, scene: Scene) -> None:
    """Answer queries on ``sc/<rig>/scene`` with ``scene``, so late joiners can fetch it."""
    node.queryable(Topic.SCENE, lambda _request: scene)


def fetch_scene(node: Node, timeout: float = 2.0) -> Scene | None:
    """Ask the rig for its scene; None when nobody answers within ``timeout`` s."""
    replies = node.get(Topic.SCENE, Scene, timeout=timeout)
    return replies[0] if replies else None


def resolve_scene(node: Node, path: str | None, timeout: float, stop: threading.Event | None = None) -> Scene:
    """The scene a service works on: the ``path`` file if given; else the rig's (asked for up
    to ``timeout`` s, so a service started beside robot_sim gets the scene it serves); else the
    project's default scene, with a warning."""
    if path:
        return load_scene(path)
    log = logging.getLogger(f"sc.{node.name}")
    deadline = time.monotonic() + timeout
    while not (stop and stop.is_set()) and time.monotonic() < deadline:
        scene = fetch_scene(node, timeout=min(0.25, max(deadline - time.monotonic(), 0.01)))
        if scene is not None:
            log.info("scene %r from the rig", scene.name)
            return scene
    log.warning("no scene from the rig within %.1f s: using %s", timeout, DEFAULT_SCENE)
    return load_scene(DEFAULT_SCENE)
