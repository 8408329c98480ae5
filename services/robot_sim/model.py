"""The Fetch arm as a pinocchio Model, built in code from Fetch's published kinematic table.

The numbers below restate Fetch Robotics' public robot description (joint placements, axes,
limits). Only the chain from ``base_link`` to ``gripper_link`` is modelled: the base does not
move in the grasping task and the torso lift is held at a fixed height (a parameter), so the
model has exactly the seven arm joints, in order:

    shoulder_pan, shoulder_lift, upperarm_roll, elbow_flex, forearm_roll, wrist_flex, wrist_roll

Every joint frame in the table is a pure translation from its parent (all rpy are zero), and
each joint turns about x, y or z of its own frame. The three roll joints are continuous
(unbounded): pinocchio stores each as (cos, sin), so ``nq = nv + 3 = 10``. Move a configuration
with ``pinocchio.integrate`` and compare two with ``pinocchio.difference``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = [
    "ArmJoint",
    "ARM_JOINTS",
    "ARM_LINKS",
    "TORSO_XYZ",
    "TORSO_RANGE",
    "SHOULDER_PAN_XYZ",
    "GRIPPER_XYZ",
    "DEFAULT_TORSO_HEIGHT",
    "GRIPPER_OPEN_APERTURE",
    "fetch_model",
    "lower_limits",
    "upper_limits",
    "velocity_limits",
    "bounded_mask",
    "to_angles",
    "from_angles",
    "BOUNDED_Q_INDEX",
]


@dataclass(frozen=True)
class ArmJoint:
    """One arm joint of the table: the link it moves, its placement in the parent joint's frame
    (``xyz``, m; rpy is zero for every arm joint), its axis, and its limits (rad, rad/s).
    ``lower``/``upper`` are None for continuous joints."""

    name: str
    link: str
    xyz: tuple[float, float, float]
    axis: str  # "x", "y" or "z"
    lower: float | None
    upper: float | None
    max_velocity: float


#: torso_lift_joint: base_link -> torso_lift_link (prismatic along z, 0 .. 0.38615 m).
TORSO_XYZ = (-0.086875, 0.0, 0.37743)
TORSO_RANGE = (0.0, 0.38615)
#: shoulder_pan_joint's placement in torso_lift_link.
SHOULDER_PAN_XYZ = (0.119525, 0.0, 0.34858)

ARM_JOINTS: tuple[ArmJoint, ...] = (
    ArmJoint("shoulder_pan_joint", "shoulder_pan_link", SHOULDER_PAN_XYZ, "z", -1.6056, 1.6056, 1.256),
    ArmJoint("shoulder_lift_joint", "shoulder_lift_link", (0.117, 0.0, 0.06), "y", -1.221, 1.518, 1.454),
    ArmJoint("upperarm_roll_joint", "upperarm_roll_link", (0.219, 0.0, 0.0), "x", None, None, 1.571),
    ArmJoint("elbow_flex_joint", "elbow_flex_link", (0.133, 0.0, 0.0), "y", -2.251, 2.251, 1.521),
    ArmJoint("forearm_roll_joint", "forearm_roll_link", (0.197, 0.0, 0.0), "x", None, None, 1.571),
    ArmJoint("wrist_flex_joint", "wrist_flex_link", (0.1245, 0.0, 0.0), "y", -2.16, 2.16, 2.268),
    ArmJoint("wrist_roll_joint", "wrist_roll_link", (0.1385, 0.0, 0.0), "x", None, None, 2.268),
)
#: gripper_axis (fixed): wrist_roll_link -> gripper_link, the tool frame between the fingers.
GRIPPER_XYZ = (0.16645, 0.0, 0.0)

#: Links whose world poses RobotState reports, base to tool, so a viewer can draw the arm.
ARM_LINKS: tuple[str, ...] = ("torso_lift_link",) + tuple(j.link for j in ARM_JOINTS) + ("gripper_link",)

#: Default torso lift (m). 0.35 m of the 0.386 m travel puts the shoulder lift axis at 1.14 m,
#: 0.17-0.37 m above the default scene's keypoints (z 0.77-0.96): the arm reaches down and
#: forward onto the table with the elbow bent, away from the stretched-arm singularity. Lower,
#: the keypoints nearest the robot (15 cm approaches) need the elbow folded to its limit; at
#: the top of the travel the side grasp of D leaves the workspace. Every keypoint of the
#: default scene is reachable with it (tests/test_robot_sim_reach.py checks it).
DEFAULT_TORSO_HEIGHT = 0.35

#: Aperture of the open gripper (m): both fingers at the 0.05 m end of their travel.
GRIPPER_OPEN_APERTURE = 0.10

_JOINT_MODELS = {
    ("x", False): pin.JointModelRX,
    ("y", False): pin.JointModelRY,
    ("z", False): pin.JointModelRZ,
    ("x", True): pin.JointModelRUBX,  # continuous: (cos, sin) in q
}


def _translation(xyz: tuple[float, float, float]) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array(xyz, dtype=float))


def fetch_model(torso_height: float = DEFAULT_TORSO_HEIGHT) -> pin.Model:
    """The 7-joint Fetch arm with the torso fixed at ``torso_height`` (m, within the torso's
    0 .. 0.38615 m travel). Frames: ``base_link`` (the world), ``torso_lift_link``, one body
    frame per arm link, and ``gripper_link`` (the tool frame)."""
    if not (np.isfinite(torso_height) and TORSO_RANGE[0] <= torso_height <= TORSO_RANGE[1]):
        raise ValueError(f"torso_height: {torso_height} is outside [{TORSO_RANGE[0]}, {TORSO_RANGE[1]}] m")
    model = pin.Model()
    model.name = "fetch_arm"
    model.addFrame(pin.Frame("base_link", 0, 0, pin.SE3.Identity(), pin.FrameType.FIXED_JOINT))
    torso = _translation((TORSO_XYZ[0], TORSO_XYZ[1], TORSO_XYZ[2] + torso_height))
    model.addFrame(pin.Frame("torso_lift_link", 0, 0, torso, pin.FrameType.FIXED_JOINT))
    parent, placement = 0, torso
    for joint in ARM_JOINTS:
        continuous = joint.lower is None
        placement = placement * _translation(joint.xyz)
        jm = _JOINT_MODELS[(joint.axis, continuous)]()
        vmax = np.array([joint.max_velocity])
        if continuous:  # pinocchio's bounds on (cos, sin) stay at its defaults
            jid = model.addJoint(parent, jm, placement, joint.name)
            model.velocityLimit[model.joints[jid].idx_v] = joint.max_velocity
        else:
            jid = model.addJoint(
                parent,
                jm,
                placement,
                joint.name,
                np.array([1e3]),
                vmax,
                np.array([joint.lower]),
                np.array([joint.upper]),
            )
        frame = model.addJointFrame(jid, model.nframes - 1)
        model.addFrame(pin.Frame(joint.link, jid, frame, pin.SE3.Identity(), pin.FrameType.BODY))
        parent, placement = jid, pin.SE3.Identity()
    model.addFrame(
        pin.Frame("gripper_link", parent, model.nframes - 1, _translation(GRIPPER_XYZ), pin.FrameType.OP_FRAME)
    )
    return model


def lower_limits() -> np.ndarray:
    """(7,) lower position limits (rad); -inf for the continuous joints."""
    return np.array([-np.inf if j.lower is None else j.lower for j in ARM_JOINTS])


def upper_limits() -> np.ndarray:
    """(7,) upper position limits (rad); +inf for the continuous joints."""
    return np.array([np.inf if j.upper is None else j.upper for j in ARM_JOINTS])


def velocity_limits() -> np.ndarray:
    """(7,) maximum joint speeds (rad/s)."""
    return np.array([j.max_velocity for j in ARM_JOINTS])


def bounded_mask() -> np.ndarray:
    """(7,) True for the joints with position limits (pan, lift, elbow flex, wrist flex)."""
    return np.array([j.lower is not None for j in ARM_JOINTS])


def _q_layout() -> tuple[np.ndarray, np.ndarray]:
    """Index into q of each joint's first coordinate, and which joints are continuous."""
    index, continuous, i = [], [], 0
    for joint in ARM_JOINTS:
        index.append(i)
        continuous.append(joint.lower is None)
        i += 2 if joint.lower is None else 1
    return np.array(index), np.array(continuous)


#: Fixed by the joint order: where each joint lives in a configuration of ``fetch_model()``.
_Q_INDEX, _CONTINUOUS = _q_layout()
_COS, _SIN = _Q_INDEX[_CONTINUOUS], _Q_INDEX[_CONTINUOUS] + 1
_REVOLUTE = _Q_INDEX[~_CONTINUOUS]
BOUNDED_Q_INDEX = _REVOLUTE  # the bounded joints are exactly the non-continuous ones


def to_angles(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """(7,) joint angles of a configuration of ``fetch_model()``; a continuous joint's
    (cos, sin) becomes atan2(sin, cos) in (-pi, pi]."""
    out = np.empty(len(ARM_JOINTS))
    out[~_CONTINUOUS] = q[_REVOLUTE]
    out[_CONTINUOUS] = np.arctan2(q[_SIN], q[_COS])
    return out


def from_angles(model: pin.Model, angles: np.ndarray) -> np.ndarray:
    """The configuration (nq = 10) of ``fetch_model()`` for 7 joint angles."""
    angles = np.asarray(angles, dtype=float)
    q = np.empty(model.nq)
    q[_REVOLUTE] = angles[~_CONTINUOUS]
    q[_COS] = np.cos(angles[_CONTINUOUS])
    q[_SIN] = np.sin(angles[_CONTINUOUS])
    return q
