"""robot_ros settings: the Fetch's ROS interface and how the bridge runs, one frozen dataclass.

The limits (speeds, table margin, workspace box, torso height) are robot_sim's SimConfig, read
from the same ``--sim-config`` TOML, so the real arm is held to exactly the simulator's limits.
Bad values raise ValueError naming the field and its allowed range, at construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import msgspec

from common.config import check_range, check_ranges

__all__ = ["RosConfig", "RESET_MOTIONS"]

#: How a reset brings the arm back: the bridge drives the gripper to the start pose with twists
#: (through every limit), or sends the arm's trajectory controller a joint trajectory to the start
#: configuration (only if the straight joint path keeps every limit; else with twists), or the
#: experimenter moves it. The reset is answered once the gripper is at the start pose.
RESET_MOTIONS = ("twist", "trajectory", "experimenter")


@dataclass(frozen=True)
class RosConfig:
    """The Fetch's topics, frames and rates (fetch_ros's defaults), and the bridge's watchdogs."""

    #: sensor_msgs/JointState of every joint, ~100 Hz on a Fetch.
    joint_states_topic: str = "/joint_states"
    #: geometry_msgs/TwistStamped for the arm's Cartesian twist controller (fetch_ros's
    #: robot_controllers/CartesianTwistController on arm_controller/cartesian_twist), in ``twist_frame``.
    twist_topic: str = "/arm_controller/cartesian_twist/command"
    #: The frame_id the twists carry. That controller takes any frame_id but "end_effector_frame"
    #: as its root's (torso_lift_link: base_link's axes, the torso only lifts), and an empty one
    #: as "stop the controller", so zero twists are sent with this frame too (the arm is held).
    twist_frame: str = "base_link"
    #: The link whose origin's velocity the controller's linear part means: its KDL chain ends at
    #: wrist_roll_link (its tip_name default). The rig's twists are of gripper_link's origin, so
    #: the bridge sends v + w x (point - gripper) (the same motion). "gripper_link": sent as is.
    twist_point: str = "wrist_roll_link"
    #: control_msgs/GripperCommandAction server of the gripper.
    gripper_action: str = "/gripper_controller/gripper_action"
    #: Where the lab's tracking publishes each object's pose (geometry_msgs/PoseStamped in
    #: ``twist_frame``), ``{object}`` standing for the scene's object id, e.g.
    #: "/vrpn_client_node/{object}/pose". Empty: the objects are where the scene puts them (the
    #: held one rides with the gripper).
    object_pose_topic: str = ""
    #: Rate (Hz) of TwistStamped commands: the arm controller's 100 Hz.
    twist_rate_hz: float = 100.0
    #: Gripper goal positions (m, the gap between the fingers): Fetch's fingers open to 0.1 m.
    gripper_open_position: float = 0.10
    gripper_closed_position: float = 0.0
    #: Gripper goal max_effort (N). Fetch's own examples ask 35-100 N; 60 N is a middle value,
    #: not tried on a robot: set it for the lab's objects.
    gripper_max_effort: float = 60.0
    #: No joint state for this long (s of wall time) and the arm is not known: zero twist.
    joint_state_timeout_s: float = 0.1
    #: A bounded joint may not be driven closer than this (rad) to its limit.
    joint_limit_margin: float = 0.05
    #: The guard keeps the arm this far (m) inside robot_sim's limits (the table grown by this
    #: much more, the workspace box shrunk by it): what the arm really does may differ a little
    #: from the guard's prediction (a joint state up to a period old, the controller's own IK; at
    #: a stretched elbow, tens of micrometres were seen), and that difference must not reach the limits.
    guard_clearance: float = 0.002
    #: Each twist is checked against where it takes the arm over this horizon (s): the twist is
    #: followed until the next one (10 ms), at most for the command timeout (0.1 s) before a zero
    #: twist, and that controller then slows its joints at 1 rad/s^2 (robot_controllers'
    #: accel_limit): from the 0.2-0.3 rad/s the rig's speeds ask of a joint, another ~0.15 s of
    #: slowing motion. 0.3 s covers all of it.
    lookahead_s: float = 0.3
    #: The ROS master is checked this often (s); lost: zero twist, a clear error, exit 1.
    master_check_s: float = 0.5
    #: Reset: "twist", "trajectory" or "experimenter" (RESET_MOTIONS).
    reset_motion: str = "twist"
    #: control_msgs/FollowJointTrajectoryAction server of the arm (reset_motion "trajectory").
    trajectory_action: str = "/arm_controller/follow_joint_trajectory"
    #: The reset trajectory's pace (rad/s of the joint that moves furthest; at least 2 s long).
    reset_joint_speed: float = 0.3
    #: ...at this speed (m/s, within max_linear_speed)...
    reset_speed: float = 0.08
    #: ...until within these tolerances of the start pose (m, rad).
    reset_position_tol: float = 0.01
    reset_angle_tol: float = math.radians(3.0)
    #: Seconds to wait for the master and the first joint state at start.
    connect_timeout_s: float = 10.0

    _RANGES = {
        "twist_rate_hz": (1.0, 1000.0),
        "gripper_open_position": (0.0, 0.2),
        "gripper_closed_position": (0.0, 0.2),
        "gripper_max_effort": (0.0, 1000.0),
        "joint_state_timeout_s": (0.001, 5.0),
        "joint_limit_margin": (0.0, 0.5),
        "guard_clearance": (0.0, 0.05),
        "lookahead_s": (0.001, 1.0),
        "master_check_s": (0.01, 10.0),
        "reset_speed": (0.001, 1.0),
        "reset_joint_speed": (0.01, 1.0),
        "reset_position_tol": (0.001, 0.2),
        "reset_angle_tol": (0.001, math.pi),
        "connect_timeout_s": (0.1, 600.0),
    }

    def __post_init__(self) -> None:
        for name in ("joint_states_topic", "twist_topic", "gripper_action", "trajectory_action"):
            value = getattr(self, name)
            if not (isinstance(value, str) and value.startswith("/") and " " not in value and len(value) > 1):
                raise ValueError(f"{name}: {value!r} must be an absolute ROS name (/like/this)")
        topic = self.object_pose_topic
        if topic and not (
            isinstance(topic, str) and topic.startswith("/") and "{object}" in topic and " " not in topic
        ):
            raise ValueError(
                f"object_pose_topic: {topic!r} must be empty or an absolute ROS name with {{object}} "
                "in it (e.g. /vrpn_client_node/{object}/pose)"
            )
        if not (isinstance(self.twist_frame, str) and self.twist_frame and " " not in self.twist_frame):
            raise ValueError(f"twist_frame: {self.twist_frame!r} must be a frame name")
        from services.robot_sim.model import ARM_LINKS

        if self.twist_point not in ARM_LINKS:
            raise ValueError(
                f"twist_point: {self.twist_point!r} is not one of the arm's links ({', '.join(ARM_LINKS)})"
            )
        check_ranges(self, self._RANGES)
        check_range(
            "gripper_closed_position",
            self.gripper_closed_position,
            0.0,
            self.gripper_open_position,
            allowed=f"[0, gripper_open_position {self.gripper_open_position}] m",
        )
        if self.reset_motion not in RESET_MOTIONS:
            raise ValueError(f"reset_motion: {self.reset_motion!r} is not one of {', '.join(RESET_MOTIONS)}")

    @classmethod
    def from_toml(cls, path: str | Path) -> "RosConfig":
        """Settings from a TOML file of RosConfig fields (any subset; the rest keep defaults)."""
        try:
            data = msgspec.toml.decode(Path(path).read_bytes())
        except (OSError, msgspec.DecodeError) as exc:
            raise ValueError(f"ros config: cannot read {path}: {exc}") from exc
        return cls().with_overrides(**data)

    def with_overrides(self, **values: Any) -> "RosConfig":
        """A copy with the given fields replaced; None values are skipped (unset flags)."""
        names = {f.name for f in fields(self)}
        for name in values:
            if name not in names:
                raise ValueError(f"{name}: not a robot_ros setting (allowed: {', '.join(sorted(names))})")
        return replace(self, **{k: v for k, v in values.items() if v is not None})
