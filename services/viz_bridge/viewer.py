"""What the bridge hands to a viewer (the Foxglove server, the headset and browser client).

A viewer gets the scene once, every hologram change in order plus a keyframe at ``keyframe_hz``,
the robot's state at a bounded rate (latest only), and the status overlay. Every call comes from
one of the node's threads and must return at once: a viewer never blocks the rig, and a slow
client gets the newest state rather than a backlog (it keeps at most the latest robot state
and, when it falls behind on holograms, replaces what it has not sent by the next keyframe).
"""

from __future__ import annotations

from typing import Protocol

from common.messages import HologramScene, Pose, RobotState, Scene

__all__ = ["Viewer"]


class Viewer(Protocol):
    """One way of looking at the rig."""

    def on_scene(self, scene: Scene) -> None:
        """The table, the objects and their grasps (once, at start)."""

    def on_holograms(self, msg: HologramScene, keyframe: bool) -> None:
        """Hologram changes (``keyframe``: the whole set, after a deleteall of each namespace)."""

    def on_robot_state(self, state: RobotState) -> None:
        """The arm's links, the gripper and the objects' poses (at most ``viewer_state_hz``)."""

    def on_status(self, status: dict) -> None:
        """The overlay: instructed object, inferred goal and probability, alpha, condition."""

    def on_anchor(self, pose: Pose) -> None:
        """base_link in the headset's anchor frame, when the registration changes."""

    def close(self) -> None:
        """Stop serving; release ports and threads."""
