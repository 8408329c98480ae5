"""A grasp's outcome from the real gripper: what the gripper action's result says happened.

The gripper action reports where the fingers stopped: ``stalled`` (at max effort, not moving)
means they closed on something, which the bridge takes for the object whose grasp keypoint is
nearest the gripper (robot_sim's Gripper.nearest, the rig's pose distance) and reports as a
``success`` with that keypoint's errors; closed to the end (``reached_goal``, not stalled) is a
``failure`` against the nearest. Opening while holding is a ``release``. As in robot_sim, a close
while the gripper is closed (or a goal still running) is not a new attempt (``refused_closes``).
The held object rides with the gripper; the others stay at the scene's poses (the lab does not
track them unless it publishes them).
"""

from __future__ import annotations

import pinocchio as pin

from common.messages import GraspEvent, Scene
from services.robot_sim.grasping import Gripper

__all__ = ["RealGripper"]


class RealGripper(Gripper):
    """robot_sim's object bookkeeping, with outcomes from the gripper action's results."""

    def __init__(self, scene: Scene, position_tol: float, angle_tol: float) -> None:
        super().__init__(scene, position_tol, angle_tol)
        self.pending: str | None = None  # "open" or "close" while a goal runs
        self.measured_aperture = 0.0

    def reset(self) -> None:
        super().reset()
        self.pending = None

    @property
    def aperture(self) -> float:
        return self.measured_aperture

    def may_request(self, kind: str) -> bool:
        """Whether to send the gripper a ``kind`` goal now (a close while closed or a goal
        running is refused and counted, as robot_sim counts it)."""
        if kind == "close" and (self.closed or self.pending == "close"):
            self.refused_closes += 1
            return False
        if kind == "open" and self.pending == "open":
            return False
        self.pending = kind
        return True

    def closed_result(self, stalled: bool, gripper: pin.SE3, stamp_ns: int, trial_id: int) -> GraspEvent:
        """The close goal ended: stalled on an object = held, else closed on nothing."""
        self.pending = None
        self.closed = True
        target, p, a = self.nearest(gripper)
        return self._outcome(stalled, target, p, a, gripper, stamp_ns, trial_id)

    def opened_result(self, stamp_ns: int, trial_id: int) -> list[GraspEvent]:
        """The open goal ended: a held object is released where it is."""
        self.pending = None
        self.closed = False
        if self.held is None:
            return []
        held, self.held = self.held, None
        return [GraspEvent(outcome="release", object=held, stamp_ns=stamp_ns, trial_id=trial_id)]
