"""Where the measured joints put the Fetch: forward kinematics of the project's pinocchio model.

``MeasuredArm.update(angles)`` takes the seven arm joints of a joint state (and the torso lift
when the robot reports it) and computes what the rig needs of them: gripper_link's placement,
the link poses a RobotState carries, the body points the limits judge (robot_sim's body.py)
and the gripper Jacobian the twist check integrates. The torso is fixed in the model; a robot
whose measured torso differs from the model's by more than ``TORSO_TOL`` gets a new model
(the torso does not move during a study, so this is rare).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from common.messages import LinkPose
from services.robot_sim.body import CHAIN_LINKS, body_points
from services.robot_sim.grasping import pose_of
from services.robot_sim.model import ARM_JOINTS, ARM_LINKS, TORSO_RANGE, fetch_model, from_angles

__all__ = ["MeasuredArm", "ARM_JOINT_NAMES", "TORSO_JOINT", "FINGER_JOINTS", "TORSO_TOL"]

#: The joint names of a Fetch's /joint_states that the model has, in the model's order.
ARM_JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in ARM_JOINTS)
TORSO_JOINT = "torso_lift_joint"
#: Each finger's joint is its distance (m) from the gripper's centre: the gap is their sum.
FINGER_JOINTS = ("l_gripper_finger_joint", "r_gripper_finger_joint")
#: A measured torso lift this far (m) from the model's rebuilds the model.
TORSO_TOL = 0.002

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class MeasuredArm:
    """The model at the latest measured configuration (call ``update`` first)."""

    def __init__(self, torso_height: float) -> None:
        self._build(torso_height)
        self.angles = np.zeros(len(ARM_JOINTS))
        self.q = from_angles(self.model, self.angles)

    def _build(self, torso_height: float) -> None:
        self.torso_height = float(torso_height)
        self.model = fetch_model(self.torso_height)
        self.data = self.model.createData()
        self.gripper_frame = self.model.getFrameId("gripper_link")
        self._chain = [self.model.getFrameId(n) for n in CHAIN_LINKS]
        self._links = [(n, self.model.getFrameId(n)) for n in ARM_LINKS]

    def update(self, angles: np.ndarray, torso: float | None = None) -> None:
        """Forward kinematics of seven measured joint angles (rad), and the torso lift (m) if known."""
        if torso is not None and abs(torso - self.torso_height) > TORSO_TOL:
            self._build(min(max(torso, TORSO_RANGE[0]), TORSO_RANGE[1]))
        self.angles = np.asarray(angles, dtype=float)
        self.q = from_angles(self.model, self.angles)
        pin.framesForwardKinematics(self.model, self.data, self.q)

    @property
    def gripper(self) -> pin.SE3:
        """gripper_link in base_link (a copy)."""
        return pin.SE3(self.data.oMf[self.gripper_frame])

    def origin(self, link: str) -> np.ndarray:
        """``link``'s origin in base_link at the measured configuration (a copy)."""
        return np.array(self.data.oMf[self.model.getFrameId(link)].translation)

    def link_poses(self) -> list[LinkPose]:
        """Every ARM_LINKS pose, base to tool (the last is gripper_link's)."""
        return [LinkPose(name, pose_of(self.data.oMf[f])) for name, f in self._links]

    def points_at(self, q: np.ndarray) -> np.ndarray:
        """The body points (robot_sim's body.py) at configuration ``q``; leaves the model at ``q``."""
        pin.framesForwardKinematics(self.model, self.data, q)
        origins = np.array([self.data.oMf[f].translation for f in self._chain])
        return body_points(origins, self.data.oMf[self.gripper_frame].rotation)

    def points(self) -> np.ndarray:
        """The body points at the measured configuration."""
        return self.points_at(self.q)

    def jacobian(self, q: np.ndarray | None = None) -> np.ndarray:
        """gripper_link's 6 x 7 Jacobian at ``q`` (default: the measured configuration),
        LOCAL_WORLD_ALIGNED: the rig's twist convention."""
        return pin.computeFrameJacobian(self.model, self.data, self.q if q is None else q, self.gripper_frame, _LWA)
