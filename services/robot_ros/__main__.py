"""python -m services.robot_ros: a real Fetch over ROS 1 in robot_sim's place on the rig.

Limits come from SimConfig (``--sim-config``, robot_sim's TOML: speeds, table margin, workspace,
torso height), the ROS interface from RosConfig (``--ros-config``, a TOML of its fields), then
the flags below. ROS_MASTER_URI and ROS_IP (or ROS_HOSTNAME) say where the robot's master is
and how it reaches this machine, as for any ROS node. Exit: 0 when stopped (SIGINT/SIGTERM,
zero twists sent first), 1 when the ROS master is lost or never answers, 2 on bad settings or
``--lockstep`` (the real arm runs in real time only).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time

from common.scene import DEFAULT_SCENE, load_scene
from common.session import SessionOptions
from services.robot_ros.config import RESET_MOTIONS, RosConfig
from services.robot_sim.config import SimConfig

__all__ = ["add_args", "configs_from_args", "run"]

DESCRIPTION = (
    "A real Fetch over ROS 1 (rospy) in robot_sim's place: /joint_states to RobotState, RobotCommand "
    "twists to the arm's Cartesian twist controller (checked against robot_sim's limits from the "
    "measured joints), gripper requests to the gripper action, grasp outcomes from its result. "
    "Real time only."
)
#: Zero twists sent before the bridge lets go (the controller then holds the arm).
_FINAL_ZEROS = 5


def add_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("robot_ros")
    g.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene TOML file (default: the project's default scene)")
    g.add_argument(
        "--sim-config",
        metavar="FILE",
        help="robot_sim's SimConfig TOML: the limits (speeds, table margin, workspace box, torso height)",
    )
    g.add_argument(
        "--ros-config",
        metavar="FILE",
        help="TOML file of RosConfig fields (topics, frames, rates, gripper positions); flags below override it",
    )
    g.add_argument(
        "--command-timeout",
        type=float,
        dest="command_timeout_s",
        help="commands older than this many seconds stop the arm (default 0.1)",
    )
    g.add_argument("--twist-rate", type=float, dest="twist_rate_hz", help="TwistStamped rate in Hz (default 100)")
    g.add_argument("--joint-states", dest="joint_states_topic", help="JointState topic (default /joint_states)")
    g.add_argument(
        "--twist-topic", dest="twist_topic", help="TwistStamped topic (default /arm_controller/cartesian_twist/command)"
    )
    g.add_argument("--twist-frame", dest="twist_frame", help="frame of the twists (default base_link)")
    g.add_argument(
        "--gripper-action",
        dest="gripper_action",
        help="GripperCommandAction server (default /gripper_controller/gripper_action)",
    )
    g.add_argument(
        "--reset-motion",
        choices=RESET_MOTIONS,
        dest="reset_motion",
        help="how a reset brings the arm to the start pose: twist (the bridge drives it, default) "
        "or experimenter (answered once someone has)",
    )
    g.add_argument("--lockstep", action="store_true", help="refused: lockstep is the simulator's alone (exit 2)")


def configs_from_args(args: argparse.Namespace) -> tuple[SimConfig, RosConfig]:
    """(SimConfig, RosConfig) from defaults, the TOML files, then flags (ValueError names the field)."""
    if args.lockstep:
        raise ValueError(
            "lockstep: robot_ros drives a real arm in real time only; lockstep is robot_sim's "
            "(drop --lockstep and SC_LOCKSTEP for this service)"
        )
    sim = SimConfig.from_toml(args.sim_config) if args.sim_config else SimConfig()
    if sim.lockstep:
        raise ValueError("lockstep: the --sim-config file asks for lockstep; robot_ros runs in real time only")
    sim = sim.with_overrides(command_timeout_s=args.command_timeout_s)
    ros = RosConfig.from_toml(args.ros_config) if args.ros_config else RosConfig()
    ros = ros.with_overrides(
        twist_rate_hz=args.twist_rate_hz,
        joint_states_topic=args.joint_states_topic,
        twist_topic=args.twist_topic,
        twist_frame=args.twist_frame,
        gripper_action=args.gripper_action,
        reset_motion=args.reset_motion,
    )
    return sim, ros


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    sim, ros = configs_from_args(args)
    scene = load_scene(args.scene)
    from services.robot_ros.ros_import import RosMissing, import_ros

    try:
        import_ros()
    except RosMissing as exc:
        raise ValueError(f"ros: {exc}") from exc
    from common.runtime import RateLoop
    from common.service import Node
    from services.robot_ros.bridge import SERVICE, Bridge
    from services.robot_ros.ros_link import MasterLost, RosLink

    log = logging.getLogger("sc.robot_ros")
    with Node(SERVICE, opts) as node:
        bridge = Bridge(node, scene, sim, ros)
        try:
            link = RosLink(
                ros,
                bridge.on_joint_state,
                bridge.on_gripper_result,
                bridge.on_object_pose,
                tuple(o.id for o in scene.objects),
            )
        except MasterLost as exc:
            log.error("%s", exc)
            raise SystemExit(1) from exc
        bridge.attach(link)
        lost = _watch_master(bridge, link, ros, stop, log)
        if not _first_joint_state(bridge, ros, stop):
            if stop.is_set():  # stopped while waiting: nothing to say
                link.shutdown()
                return
            log.error(
                "no %s within %.0f s from the robot at %s: is the robot's driver running?",
                ros.joint_states_topic,
                ros.connect_timeout_s,
                link.uri,
            )
            link.shutdown()
            raise SystemExit(1)
        if not link.gripper_ready(min(5.0, ros.connect_timeout_s)):
            log.warning("gripper action %s not answering: grasps will not complete", ros.gripper_action)
        node.announce()  # last: the rig sees "robot_sim" only once the robot answers
        log.info(
            "robot_ros up: ROS master %s, %s -> RobotState, RobotCommand -> %s (%s, %.0f Hz), gripper %s",
            link.uri,
            ros.joint_states_topic,
            ros.twist_topic,
            ros.twist_frame,
            ros.twist_rate_hz,
            ros.gripper_action,
        )
        try:
            RateLoop(ros.twist_rate_hz, stop, log=log).run(bridge.step)
        finally:
            bridge.stopped = True
            for _ in range(_FINAL_ZEROS):  # peer-to-peer links outlive the master: the controller hears these
                bridge.step()
                time.sleep(1.0 / ros.twist_rate_hz)
            c = node.counters
            log.info(
                "robot_ros stopping after %d states, %d twists (%d zero), counters %s",
                bridge.tick,
                c["twists"],
                c["zero_twists"],
                dict(c),
            )
            link.shutdown()
    if lost.is_set():
        raise SystemExit(1)


def _first_joint_state(bridge, ros: RosConfig, stop: threading.Event) -> bool:
    end = time.monotonic() + ros.connect_timeout_s
    while time.monotonic() < end and not stop.is_set():
        if bridge._joints.peek() is not None:
            bridge.step()  # the first state, before anyone listens: the rig's clock starts
            return True
        time.sleep(0.01)
    return False


def _watch_master(bridge, link, ros: RosConfig, stop: threading.Event, log: logging.Logger) -> threading.Event:
    """A thread asking the master for its pid every master_check_s; on failure: zero twists
    (bridge.master_problem), a clear error, and the service stops (exit 1)."""
    lost = threading.Event()

    def watch() -> None:
        while not stop.wait(ros.master_check_s):
            problem = link.master_problem()
            if problem is not None:
                bridge.master_problem = problem
                log.error(
                    "ROS master at %s lost (%s): zero twist sent, robot_ros exits; restart it once the master is back",
                    link.uri,
                    problem,
                )
                lost.set()
                stop.set()
                return

    threading.Thread(target=watch, name="robot_ros-master", daemon=True).start()
    return lost


if __name__ == "__main__":
    from common.runtime import service_main

    sys.exit(service_main("robot_ros", DESCRIPTION, add_args, run))
