"""The gripper: open/close requests, grasp detection against the scene's grasp keypoints, and
the held object riding along with the gripper.

A close request while the gripper is open is a grasp attempt: if ``gripper_link`` is within
the position and angle tolerances of the final keypoint of some grasp (keypoints move with
their object, so an object released elsewhere is grasped where it now is), that grasp's object
is attached (it then keeps its pose relative to the gripper) and the outcome is ``success``;
otherwise the fingers close on nothing and the outcome is ``failure``, reported against the
object whose grasp keypoint is nearest (by the rig's pose distance, so the errors reported are
that keypoint's). A close request while the gripper is closed (holding, or closed on nothing;
closing is instantaneous, so there is no "closing" in between) is not an attempt: it reports
nothing and is counted in ``refused_closes``. The study counts attempts, and fingers that are
already shut cannot try again; a sender repeating "close" with a new seq every tick would
otherwise rack up failed grasps and skip every object. To try again, open first. An open
request while holding releases the object where it is (``release``); opening an empty gripper
reports nothing.

The aperture jumps (no finger animation): 0.10 m open, 0 closed on nothing, and the object's
width across the fingers (capped at 0.10 m) while holding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from common.geometry import DEFAULT_W_ROT
from common.messages import GraspEvent, Pose, Scene
from services.robot_sim.model import GRIPPER_OPEN_APERTURE

__all__ = ["GraspTarget", "Gripper", "se3_of", "pose_of"]


def se3_of(pose: Pose) -> pin.SE3:
    """A message Pose as a pinocchio SE3."""
    return pin.XYZQUATToSE3(np.array([*pose.position, *pose.orientation], dtype=float))


def pose_of(placement: pin.SE3) -> Pose:
    """A pinocchio SE3 as a message Pose (unit quaternion, w >= 0 for a canonical sign).
    Plain floats, no numpy per pose: the state carries a dozen poses every tick."""
    x, y, z, qx, qy, qz, qw = pin.SE3ToXYZQUAT(placement).tolist()
    if qw < 0.0:
        qx, qy, qz, qw = -qx, -qy, -qz, -qw
    return Pose((x, y, z), (qx, qy, qz, qw))


@dataclass(frozen=True)
class GraspTarget:
    """The final (grasp) keypoint of one grasp of one object, held in the object's frame so
    that it moves with the object (a released object is grasped where it now stands)."""

    object_id: str
    grasp_id: str
    in_object: pin.SE3

    def errors(self, gripper: pin.SE3, obj: pin.SE3) -> tuple[float, float]:
        """Position (m) and angle (rad) from ``gripper`` to this keypoint, the object at ``obj``."""
        keypoint = obj.act(self.in_object)
        position = float(np.linalg.norm(gripper.translation - keypoint.translation))
        angle = float(np.linalg.norm(pin.log3(keypoint.rotation.T @ gripper.rotation)))
        return position, angle


class Gripper:
    """Fingers, held object and object poses of one scene."""

    def __init__(self, scene: Scene, position_tol: float, angle_tol: float) -> None:
        self.position_tol, self.angle_tol = position_tol, angle_tol
        self._home = {obj.id: se3_of(obj.pose) for obj in scene.objects}
        self._sizes = {obj.id: np.array(obj.size, dtype=float) for obj in scene.objects}
        self.targets = [
            GraspTarget(obj.id, g.id, self._home[obj.id].actInv(se3_of(g.keypoints[-1].pose)))
            for obj in scene.objects
            for g in obj.grasps
        ]
        self.refused_closes = 0  # close requests while already closed (kept across resets)
        self._poses: dict[str, tuple[pin.SE3, Pose]] = {}  # object_poses' last answer per object
        self.reset()

    def reset(self) -> None:
        """Objects back at their scene poses, gripper open and empty."""
        self.objects: dict[str, pin.SE3] = {k: pin.SE3(v) for k, v in self._home.items()}
        self.closed = False
        self.held: str | None = None
        self._in_gripper = pin.SE3.Identity()  # held object's pose in gripper_link

    @property
    def aperture(self) -> float:
        if not self.closed:
            return GRIPPER_OPEN_APERTURE
        if self.held is None:
            return 0.0
        # Extent of the object's box along the gripper's y axis (the fingers' travel).
        across = np.abs(self._in_gripper.rotation[1, :]) @ self._sizes[self.held]
        return float(min(across, GRIPPER_OPEN_APERTURE))

    def _scored(self, gripper: pin.SE3) -> list[tuple[GraspTarget, float, float]]:
        return [(t, *t.errors(gripper, self.objects[t.object_id])) for t in self.targets]

    @staticmethod
    def _closest(scored: list[tuple[GraspTarget, float, float]]) -> tuple[GraspTarget, float, float]:
        return min(scored, key=lambda s: s[1] + DEFAULT_W_ROT * s[2])  # the rig's pose distance

    def nearest(self, gripper: pin.SE3) -> tuple[GraspTarget, float, float]:
        """The grasp keypoint nearest ``gripper`` by the rig's pose distance, with its errors."""
        return self._closest(self._scored(gripper))

    def request(self, kind: str, gripper: pin.SE3, stamp_ns: int, trial_id: int) -> list[GraspEvent]:
        """Apply an ``open``/``close`` request at gripper pose ``gripper``; return the events."""
        if kind == "close":
            if self.closed:
                self.refused_closes += 1
                return []
            return [self._attempt(gripper, stamp_ns, trial_id)]
        if kind == "open":
            self.closed = False
            if self.held is not None:
                held, self.held = self.held, None
                return [GraspEvent(outcome="release", object=held, stamp_ns=stamp_ns, trial_id=trial_id)]
        return []

    def _attempt(self, gripper: pin.SE3, stamp_ns: int, trial_id: int) -> GraspEvent:
        self.closed = True
        scored = self._scored(gripper)
        within = [s for s in scored if s[1] <= self.position_tol and s[2] <= self.angle_tol]
        target, p, a = self._closest(within or scored)
        return self._outcome(bool(within), target, p, a, gripper, stamp_ns, trial_id)

    def _outcome(
        self, holds: bool, target: GraspTarget, p: float, a: float, gripper: pin.SE3, stamp_ns: int, trial_id: int
    ) -> GraspEvent:
        """The grasp event of a close against ``target`` (errors ``p``, ``a``); the object is held
        from here on when ``holds`` (robot_sim: within tolerance; robot_ros: the fingers stalled)."""
        if holds:
            self.held = target.object_id
            self._in_gripper = gripper.actInv(self.objects[target.object_id])
        return GraspEvent(
            outcome="success" if holds else "failure",
            object=target.object_id,
            grasp=target.grasp_id if holds else None,
            position_error=p,
            angle_error=a,
            stamp_ns=stamp_ns,
            trial_id=trial_id,
        )

    def follow(self, gripper: pin.SE3) -> None:
        """Move the held object rigidly with the gripper."""
        if self.held is not None:
            self.objects[self.held] = gripper.act(self._in_gripper)

    def object_poses(self) -> dict[str, Pose]:
        """Every object's pose (a new dict). An object's placement is replaced, never changed in
        place, when it moves, so a Pose is converted again only for a placement it was not
        converted from: the held object's, once per tick; the others' never."""
        out = {}
        for k, placement in self.objects.items():
            cached = self._poses.get(k)
            if cached is None or cached[0] is not placement:
                cached = self._poses[k] = (placement, pose_of(placement))
            out[k] = cached[1]
        return out
