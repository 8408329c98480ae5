"""The bridge's ROS 1 side: joint states in, twists and gripper goals out, the master watched.

rospy runs in this process (ros_import explains why) with its signal handlers off: the
service's own SIGINT/SIGTERM handling stops the bridge, which sends zero twists before it goes.
Joint states are handed to ``on_joint_state`` on rospy's thread as plain arrays and a stamp;
gripper results to ``on_gripper_result`` on actionlib's thread.
"""

from __future__ import annotations

import os
import socket
import xmlrpc.client
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from services.robot_ros.arm import ARM_JOINT_NAMES, FINGER_JOINTS, TORSO_JOINT
from services.robot_ros.config import RosConfig

__all__ = ["JointSample", "RosLink", "master_uri", "master_alive", "MasterLost"]


class MasterLost(RuntimeError):
    """The ROS master cannot be reached (at start, or any time after)."""


@dataclass(frozen=True)
class JointSample:
    """One /joint_states message, reduced to what the bridge uses."""

    stamp_ns: int
    angles: np.ndarray  # (7,) rad, the model's joint order
    velocities: np.ndarray  # (7,) rad/s (zeros when the robot sends none)
    torso: float | None  # m
    aperture: float | None  # m between the fingers


def master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


class _Timeout(xmlrpc.client.Transport):
    def __init__(self, timeout: float) -> None:
        super().__init__()
        self._timeout = timeout

    def make_connection(self, host):
        conn = super().make_connection(host)
        conn.timeout = self._timeout
        return conn


def master_alive(uri: str, timeout: float = 0.5) -> str | None:
    """None when the master at ``uri`` answers getPid within ``timeout`` s, else why not."""
    try:
        reply: Any = xmlrpc.client.ServerProxy(uri, transport=_Timeout(timeout)).getPid("/sc_robot_ros")
        code, msg, _pid = reply  # XML-RPC: [code, status message, pid]
    except (OSError, socket.timeout, xmlrpc.client.Error) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None if code == 1 else f"getPid answered {code} {msg}"


def joint_sample(msg, stamp_ns: int) -> JointSample | None:
    """The arm joints of a sensor_msgs/JointState, or None if it lacks one of them (a Fetch
    publishes all joints together; a partial message, e.g. the gripper's alone, is skipped)."""
    index = {name: i for i, name in enumerate(msg.name)}
    if any(n not in index for n in ARM_JOINT_NAMES) or len(msg.position) != len(msg.name):
        return None
    pos = np.array([msg.position[index[n]] for n in ARM_JOINT_NAMES], dtype=float)
    if not np.all(np.isfinite(pos)):
        return None
    vel = np.zeros(len(ARM_JOINT_NAMES))
    if len(msg.velocity) == len(msg.name):
        vel = np.nan_to_num(np.array([msg.velocity[index[n]] for n in ARM_JOINT_NAMES], dtype=float))
    torso = float(msg.position[index[TORSO_JOINT]]) if TORSO_JOINT in index else None
    aperture = None
    if all(f in index for f in FINGER_JOINTS):
        aperture = float(sum(msg.position[index[f]] for f in FINGER_JOINTS))
    return JointSample(stamp_ns, pos, vel, torso, aperture)


def _init_node_keeping_logging(rospy) -> None:
    """rospy.init_node, then the service's logging as it was: rospy's logging set-up (a
    fileConfig) disables every logger that exists and replaces the root's handlers."""
    import logging

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    rospy.init_node("sc_robot_ros", anonymous=True, disable_signals=True)
    for logger in list(logging.root.manager.loggerDict.values()):
        if isinstance(logger, logging.Logger) and logger.name.startswith("sc."):
            logger.disabled = False
    root.handlers[:] = handlers
    root.setLevel(level)
    logging.getLogger("rospy").setLevel(logging.WARNING)  # its connection chatter is not the rig's news
    logging.getLogger("rosout").addFilter(_StaleGoalStatus())


class _StaleGoalStatus:
    """Drops actionlib's "Got a transition callback on a goal handle that we're not tracking":
    SimpleActionClient forgets a finished goal when the next is sent, and the server's status
    array names the old goal for a while longer. Harmless, but logged as an ERROR."""

    def filter(self, record) -> bool:
        return "goal handle that we're not tracking" not in str(record.msg)


class RosLink:
    """rospy's node, the twist publisher, the joint-state subscriber and the gripper client."""

    def __init__(
        self,
        config: RosConfig,
        on_joint_state: Callable[[JointSample], None],
        on_gripper_result: Callable[[str, bool, bool, float], None],
        on_object_pose: Callable[[str, str, tuple, tuple], None] | None = None,
        objects: tuple[str, ...] = (),
    ) -> None:
        import actionlib
        import rospy
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from sensor_msgs.msg import JointState

        from services.robot_ros.control_msgs import classes

        self.config = config
        self.uri = master_uri()
        why = master_alive(self.uri, timeout=min(2.0, config.connect_timeout_s))
        if why is not None:
            raise MasterLost(
                f"no ROS master at ROS_MASTER_URI={self.uri} ({why}); start roscore or the robot, "
                "or set ROS_MASTER_URI and ROS_IP"
            )
        self._rospy = rospy
        self._TwistStamped = TwistStamped
        _init_node_keeping_logging(rospy)
        self._twist = rospy.Publisher(config.twist_topic, TwistStamped, queue_size=1, tcp_nodelay=True)
        self._gripper_msgs = classes()
        self._on_gripper_result = on_gripper_result

        def on_js(msg) -> None:
            sample = joint_sample(msg, msg.header.stamp.to_nsec() or rospy.Time.now().to_nsec())
            if sample is not None:
                on_joint_state(sample)

        self._js = rospy.Subscriber(config.joint_states_topic, JointState, on_js, queue_size=1, tcp_nodelay=True)
        self._objects = []
        if config.object_pose_topic and on_object_pose is not None:
            for object_id in objects:

                def on_pose(msg, object_id=object_id) -> None:
                    p, o = msg.pose.position, msg.pose.orientation
                    on_object_pose(object_id, msg.header.frame_id, (p.x, p.y, p.z), (o.x, o.y, o.z, o.w))

                self._objects.append(
                    rospy.Subscriber(
                        config.object_pose_topic.format(object=object_id), PoseStamped, on_pose, queue_size=1
                    )
                )
        self._gripper = actionlib.SimpleActionClient(config.gripper_action, self._gripper_msgs["GripperCommandAction"])
        self._trajectory = None
        if config.reset_motion == "trajectory":
            self._trajectory_msgs = classes("FollowJointTrajectory")
            self._trajectory = actionlib.SimpleActionClient(
                config.trajectory_action, self._trajectory_msgs["FollowJointTrajectoryAction"]
            )
        self.seq = 0

    # --- out ---
    def publish_twist(self, twist: tuple[float, ...], stamp_ns: int) -> None:
        """A TwistStamped of ``twist`` stamped ``stamp_ns`` (wall clock: ROS time on a real robot)."""
        msg = self._TwistStamped()
        msg.header.stamp = self._rospy.Time(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        msg.header.frame_id = self.config.twist_frame
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = twist[:3]
        msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = twist[3:]
        self._twist.publish(msg)
        self.seq += 1

    def twist_subscribers(self) -> int:
        return self._twist.get_num_connections()

    def gripper_ready(self, timeout: float) -> bool:
        return bool(self._gripper.wait_for_server(self._rospy.Duration(timeout)))

    def send_gripper(self, kind: str) -> None:
        """Send the open or close goal; the result comes to on_gripper_result(kind, stalled,
        reached_goal, position)."""
        c = self.config
        goal = self._gripper_msgs["GripperCommandGoal"]()
        goal.command.position = c.gripper_open_position if kind == "open" else c.gripper_closed_position
        goal.command.max_effort = c.gripper_max_effort

        def done(_status, result) -> None:
            if result is None:  # preempted or lost: take it as not holding
                self._on_gripper_result(kind, False, False, float("nan"))
            else:
                self._on_gripper_result(kind, bool(result.stalled), bool(result.reached_goal), float(result.position))

        self._gripper.send_goal(goal, done_cb=done)

    def send_trajectory(
        self, names: tuple[str, ...], points: list[tuple[list[float], float]], done: Callable[[bool, str], None]
    ) -> None:
        """A FollowJointTrajectory goal through ``points`` ((positions, seconds from start));
        ``done(ok, why)`` when it ends."""
        from trajectory_msgs.msg import JointTrajectoryPoint

        goal = self._trajectory_msgs["FollowJointTrajectoryGoal"]()
        goal.trajectory.joint_names = list(names)
        for positions, at in points:
            goal.trajectory.points.append(
                JointTrajectoryPoint(
                    positions=positions, velocities=[], time_from_start=self._rospy.Duration.from_sec(at)
                )
            )

        def finished(_status, result) -> None:
            ok = result is not None and result.error_code == 0
            done(ok, "done" if ok else (result.error_string if result is not None else "no result (preempted)"))

        self._trajectory.send_goal(goal, done_cb=finished)  # type: ignore[union-attr]

    def cancel_trajectory(self) -> None:
        if self._trajectory is not None:
            self._trajectory.cancel_all_goals()

    # --- master ---
    def master_problem(self) -> str | None:
        return master_alive(self.uri, timeout=min(0.5, self.config.master_check_s))

    def shutdown(self) -> None:
        try:
            self._js.unregister()
        finally:
            self._rospy.signal_shutdown("robot_ros stopping")
