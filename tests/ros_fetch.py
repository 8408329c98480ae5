"""A stand-in Fetch on a ROS 1 master, for the bridge's tests: ``python -m tests.ros_fetch``.

What a Fetch shows the bridge, with the project's pinocchio model as its arm: ``/joint_states``
at 100 Hz (the seven arm joints, the torso lift, both fingers, stamped with ROS time), the
arm's Cartesian twist controller on ``/arm_controller/cartesian_twist/command`` and the
gripper's ``GripperCommandAction`` server with control_msgs' message definitions (a close within
the grasp tolerances of a keypoint stalls on the object; elsewhere the fingers close to 0), and
the arm's ``FollowJointTrajectory`` action on ``/arm_controller/follow_joint_trajectory`` (linear
between the points in time; a twist arriving meanwhile aborts it, as the controller manager
stops a trajectory controller when the twist controller claims the joints).

The controller does what fetch_ros's robot_controllers/CartesianTwistController does: the newest
TwistStamped is wrist_roll_link's twist in the root's axes (an empty frame_id stops it), solved
by damped least squares, all joint speeds scaled down together to at most 0.5 rad/s, joint
velocity changes limited to 1 rad/s^2 (so a zero twist stops the arm over a few tenths of a
second), positions clamped to the limits; no twist for 0.5 s and it stops (the arm held).

Every TwistStamped it receives is written to ``--log`` (JSON lines: wall time of receipt, the
header stamp, the twist and the arm's joint angles when it arrived), so a test checks what the
bridge sent against where the arm was. It starts at the scene's start configuration. With
``--object-pose ID=X,Y,Z`` it also plays a lab's tracking system (PoseStamped on /mocap/ID/pose).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

import numpy as np
import pinocchio as pin

from common.scene import DEFAULT_SCENE, load_scene
from services.robot_ros.ros_import import import_ros
from services.robot_sim.config import SimConfig
from services.robot_sim.grasping import Gripper
from services.robot_sim.ik import clamp_configuration, damped_solve
from services.robot_sim.model import ARM_JOINTS, DEFAULT_TORSO_HEIGHT, fetch_model, from_angles, to_angles
from services.robot_sim.start import start_configuration

RATE_HZ = 100.0
#: The controller stops (the arm held) when no twist came for this long (s), as fetch_ros's.
CONTROLLER_TIMEOUT_S = 0.5
#: fetch_ros's CartesianTwistController: joint speed cap (rad/s) and acceleration limit (rad/s^2).
JOINT_SPEED = 0.5
JOINT_ACCEL = 1.0
#: A stalled close leaves the fingers this far apart (m): the object's width.
OBJECT_WIDTH = 0.06
#: How long the fingers take to open or close (s).
GRIPPER_TRAVEL_S = 0.2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.ros_fetch")
    parser.add_argument("--log", required=True)
    parser.add_argument("--scene", default=str(DEFAULT_SCENE))
    parser.add_argument(
        "--object-pose",
        action="append",
        default=[],
        metavar="ID=X,Y,Z",
        help="publish object ID's pose (base_link, upright) on /mocap/ID/pose at 10 Hz, as a lab's tracking would",
    )
    args = parser.parse_args(argv)
    import_ros()
    import actionlib
    import rospy
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from sensor_msgs.msg import JointState

    from services.robot_ros.control_msgs import classes

    msgs = classes()
    scene = load_scene(args.scene)
    config = SimConfig()
    model = fetch_model(DEFAULT_TORSO_HEIGHT)
    data = model.createData()
    frame = model.getFrameId("gripper_link")
    tip = model.getFrameId("wrist_roll_link")  # the controller's chain ends there
    q = np.array(start_configuration(DEFAULT_TORSO_HEIGHT, scene.start_pose))
    lock = threading.Lock()
    latest: list = [None, 0.0]  # twist, monotonic receipt
    fingers = [0.05]
    log = open(args.log, "w", buffering=1)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    rospy.init_node("fetch_stand_in", disable_signals=True)

    def on_twist(msg: TwistStamped) -> None:
        t = msg.twist
        twist = [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]
        with lock:
            angles = to_angles(model, q).tolist()
            if msg.header.frame_id:  # the root's axes (base_link's); empty: stop
                latest[0], latest[1] = np.array(twist), time.monotonic()
            else:
                latest[0] = None
        log.write(
            json.dumps(
                {
                    "t": time.time(),
                    "stamp": msg.header.stamp.to_nsec(),
                    "frame": msg.header.frame_id,
                    "twist": twist,
                    "angles": angles,
                }
            )
            + "\n"
        )

    rospy.Subscriber("/arm_controller/cartesian_twist/command", TwistStamped, on_twist, queue_size=1, tcp_nodelay=True)
    states = rospy.Publisher("/joint_states", JointState, queue_size=1, tcp_nodelay=True)
    grasps = Gripper(scene, config.grasp_position_tol, config.grasp_angle_tol)

    def execute(goal) -> None:  # type: ignore[no-untyped-def]
        result = msgs["GripperCommandResult"]()
        with lock:
            pin.framesForwardKinematics(model, data, q)
            placement = pin.SE3(data.oMf[frame])
        if goal.command.position >= 0.05:
            end, stalled = 0.05, False
        else:
            _target, p, a = grasps.nearest(placement)
            stalled = p <= config.grasp_position_tol and a <= config.grasp_angle_tol
            end = OBJECT_WIDTH / 2 if stalled else goal.command.position / 2
        time.sleep(GRIPPER_TRAVEL_S)
        fingers[0] = end
        result.position, result.effort = 2 * end, goal.command.max_effort if stalled else 0.0
        result.stalled, result.reached_goal = stalled, not stalled
        server.set_succeeded(result)

    server = actionlib.SimpleActionServer(
        "/gripper_controller/gripper_action", msgs["GripperCommandAction"], execute, auto_start=False
    )
    server.start()
    trajectory_msgs = classes("FollowJointTrajectory")
    following = [False]

    def follow(goal) -> None:  # type: ignore[no-untyped-def]
        """The arm's trajectory controller: linear between the points, in time; a twist while it
        runs takes the arm (the controller manager stops this one), and the goal aborts."""
        nonlocal q
        result = trajectory_msgs["FollowJointTrajectoryResult"]()
        index = [goal.trajectory.joint_names.index(j.name) for j in ARM_JOINTS]
        times = [0.0] + [p.time_from_start.to_sec() for p in goal.trajectory.points]
        with lock:
            start, began, latest[0] = to_angles(model, q), time.monotonic(), None
            following[0] = True
        stops = [start] + [np.array([p.positions[i] for i in index]) for p in goal.trajectory.points]
        try:
            while not stop.is_set():
                t = time.monotonic() - began
                with lock:
                    if latest[0] is not None:  # a twist came: the twist controller has the arm
                        result.error_code, result.error_string = -4, "preempted by the twist controller"
                        trajectory_server.set_aborted(result)
                        return
                    k = next((i for i in range(1, len(times)) if t < times[i]), None)
                    if k is None:
                        q = from_angles(model, stops[-1])
                        break
                    f = (t - times[k - 1]) / (times[k] - times[k - 1])
                    q = clamp_configuration(model, from_angles(model, stops[k - 1] + (stops[k] - stops[k - 1]) * f))
                time.sleep(dt / 2)
        finally:
            with lock:
                following[0] = False
        trajectory_server.set_succeeded(result)

    trajectory_server = actionlib.SimpleActionServer(
        "/arm_controller/follow_joint_trajectory",
        trajectory_msgs["FollowJointTrajectoryAction"],
        follow,
        auto_start=False,
    )
    trajectory_server.start()
    tracked = []
    for spec in args.object_pose:
        object_id, xyz = spec.split("=")
        pose = PoseStamped()
        pose.header.frame_id = "base_link"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in xyz.split(","))
        pose.pose.orientation.w = 1.0
        tracked.append((rospy.Publisher(f"/mocap/{object_id}/pose", PoseStamped, queue_size=1), pose))
    names = [j.name for j in ARM_JOINTS] + ["torso_lift_joint", "l_gripper_finger_joint", "r_gripper_finger_joint"]
    dt = 1.0 / RATE_HZ
    next_at = time.monotonic()
    ticks = 0
    print("fetch stand-in ready", flush=True)
    dq = np.zeros(model.nv)
    while not stop.is_set() and not rospy.is_shutdown():
        with lock:
            twist, at = latest
            if following[0] or twist is None or time.monotonic() - at > CONTROLLER_TIMEOUT_S:
                dq = np.zeros(model.nv)  # stopped (or following a trajectory): twists do not move it
            else:
                J = pin.computeFrameJacobian(model, data, q, tip, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                target = damped_solve(J, twist, config.ik_damping, config.ik_singular_threshold)
                fastest = float(np.abs(target).max())
                if fastest > JOINT_SPEED:
                    target *= JOINT_SPEED / fastest
                change = float(np.abs(target - dq).max())
                scale = min(1.0, JOINT_ACCEL * dt / change) if change > 0.0 else 1.0
                dq = dq + (target - dq) * scale
                q = clamp_configuration(model, pin.integrate(model, q, dq * dt))
            angles = to_angles(model, q)
        msg = JointState()
        msg.header.stamp = rospy.Time.now()
        msg.name = names
        msg.position = angles.tolist() + [DEFAULT_TORSO_HEIGHT, fingers[0], fingers[0]]
        msg.velocity = dq.tolist() + [0.0, 0.0, 0.0]
        msg.effort = [0.0] * len(names)
        states.publish(msg)
        ticks += 1
        for publisher, pose in tracked if ticks % 10 == 0 else ():
            pose.header.stamp = msg.header.stamp
            publisher.publish(pose)
        next_at += dt
        stop.wait(max(0.0, next_at - time.monotonic()))
    rospy.signal_shutdown("stand-in stopping")
    log.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
