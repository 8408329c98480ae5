"""The ROS bridge (services/robot_ros) against a real ROS 1 master: Debian's roscore on a free
port, the stand-in Fetch of tests/ros_fetch.py (the project's pinocchio arm integrating the
twists it receives, /joint_states at 100 Hz, the gripper action with control_msgs' message
definitions), the project's router, and the rig's own services as processes.

Every twist the Fetch receives is recorded and checked (tests.ros_rig.twist_violations): none
faster than the speed limits, none sent while the arm was inside the table or outside the
workspace, none taking a body point deeper into them. Without roscore or rospy the ROS tests
skip and say what to install (``make system`` installs it as root where apt-get exists).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from common.keys import Topic
from common.messages import ControlReply, ControlRequest, GraspEvent, RobotCommand, RobotState
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from services.robot_ros.config import RosConfig
from services.robot_sim.config import SimConfig
from tests.conftest import ROOT, free_port, wait_for
from tests.ros_rig import RosRig, read_twists, ros_missing, twist_violations

_MISSING = ros_missing()
needs_ros = pytest.mark.skipif(_MISSING is not None, reason=_MISSING or "")
#: The bound the issue sets on stopping (s): no non-zero twist stamped later than this after
#: the arbiter is killed, the link cut or the study's stop sent.
STOP_BOUND_S = 0.15


# --- settings, no ROS needed ------------------------------------------------------------------


@pytest.mark.parametrize(
    "field,value,expected",
    [
        ("twist_rate_hz", 0.0, "twist_rate_hz: 0.0 is outside [1.0, 1000.0]"),
        ("lookahead_s", float("nan"), "lookahead_s: nan is outside"),
        ("twist_topic", "arm_controller/command", "twist_topic: 'arm_controller/command' must be an absolute ROS name"),
        ("gripper_closed_position", 0.15, "gripper_closed_position: 0.15 is outside [0, gripper_open_position 0.1] m"),
        ("reset_motion", "teleport", "reset_motion: 'teleport' is not one of twist, trajectory, experimenter"),
        ("object_pose_topic", "/mocap/pose", "object_pose_topic: '/mocap/pose' must be empty or an absolute ROS name"),
    ],
)
def test_bad_settings_name_the_field_and_its_range(field, value, expected):
    with pytest.raises(ValueError, match=expected.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(")):
        RosConfig(**{field: value})


def test_unknown_setting_in_the_toml_is_refused_by_name(tmp_path):
    path = tmp_path / "ros.toml"
    path.write_text('twist_topic = "/my_arm/twist"\ntwist_rat_hz = 50\n')
    with pytest.raises(ValueError, match="twist_rat_hz: not a robot_ros setting"):
        RosConfig.from_toml(path)
    path.write_text('twist_topic = "/my_arm/twist"\n')
    assert RosConfig.from_toml(path).twist_topic == "/my_arm/twist"


@pytest.mark.parametrize(
    "argv,expected",
    [
        (["--lockstep"], "lockstep: robot_ros drives a real arm in real time only"),
        (["--twist-rate", "0"], "twist_rate_hz: 0.0 is outside"),
    ],
)
def test_lockstep_and_bad_flags_exit_2_with_a_clear_message(argv, expected):
    out = subprocess.run(
        [sys.executable, "-m", "services.robot_ros", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert out.returncode == 2, out.stderr
    assert expected in out.stderr


# --- ROS ---------------------------------------------------------------------------------------


@needs_ros
def test_generated_actions_have_control_msgs_md5sums():
    """A real controller checks the md5sum of every topic's type: the generated gripper and
    trajectory actions must carry control_msgs' own (taken from control_msgs' generated libraries)."""
    code = (
        "import json; from services.robot_ros.ros_import import import_ros; import_ros(); "
        "from services.robot_ros.control_msgs import classes; "
        "print(json.dumps({n: [c._md5sum, c._type] for n, c in classes().items()}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["GripperCommandAction"] == ["950b2a6ebe831f5d4f4ceaba3d8be01e", "control_msgs/GripperCommandAction"]
    assert got["GripperCommandActionGoal"][0] == "aa581f648a35ed681db2ec0bf7a82bea"
    assert got["GripperCommandGoal"][0] == "86fd82f4ddc48a4cb6856cfa69217e43"
    assert got["GripperCommandResult"][0] == "e4cbff56d3562bcf113da5a5adeef91f"
    code = code.replace("classes()", "classes('FollowJointTrajectory')")
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["FollowJointTrajectoryAction"] == [
        "bc4f9b743838566551c0390c65f1a248",
        "control_msgs/FollowJointTrajectoryAction",
    ]
    assert got["FollowJointTrajectoryResult"][0] == "493383b18409bfb604b4e26c676401d2"


@needs_ros
def test_no_master_exits_1_naming_ros_master_uri(tmp_path, rig):
    env = dict(
        os.environ, PYTHONPATH=str(ROOT), ROS_MASTER_URI=f"http://127.0.0.1:{free_port()}", ROS_HOME=str(tmp_path)
    )
    out = subprocess.run(
        [sys.executable, "-m", "services.robot_ros", "--rig", rig, "--listen", f"tcp/127.0.0.1:{free_port()}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert out.returncode == 1, out.stderr
    assert "no ROS master at ROS_MASTER_URI=" in out.stderr


def _study(rig: RosRig) -> Node:
    node = Node("study", SessionOptions(rig=rig.rig, connect=(rig.endpoint,), listen=("tcp/127.0.0.1:0",)))
    node.announce()
    return node


def _control(node: Node, command: str, **kw) -> ControlReply:
    replies = node.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command=command, **kw), timeout=5.0)
    assert replies, f"no reply to {command}"
    return replies[0]


def _counters(node: Node) -> dict[str, int]:
    words = _control(node, "get").detail.split()
    return {k: int(v) for k, v in zip(words, words[1:]) if v.lstrip("-").isdigit()}


@needs_ros
@pytest.mark.timeout(240)
@pytest.mark.parametrize("reset_motion", ["twist", "trajectory"])
def test_trials_of_the_simulated_operator_run_through_ros_to_a_grasp(tmp_path, rig, reset_motion):
    """The rig's inference, arbiter and simulated operator (processes) and an orchestrator run
    two trials on the bridge and the stand-in Fetch: each grasp succeeds through the gripper
    action, the measures come from the bridge's RobotStates (the orchestrator's TrialLog, as on
    robot_sim), the second trial's reset releases the first object and brings the arm back to
    the start pose before the trial starts (by twists, or by a joint trajectory to the start
    configuration itself), and every twist the Fetch got was within the limits."""
    from rig.launcher import RigProcesses
    from services.study.orchestrator import Orchestrator

    scene = load_scene()
    with RosRig(tmp_path, rig) as ros:
        ros.bridge("--reset-motion", reset_motion)
        with (
            RigProcesses(
                rig=rig, join=ros.endpoint, services=("inference", "arbiter", "input"), extra={"input": ["--seed", "1"]}
            ) as procs,
            _study(ros) as node,
        ):
            events: list[GraspEvent] = []
            states: list[RobotState] = []
            node.subscribe(Topic.GRASP_EVENT, events.append)
            node.subscribe(Topic.ROBOT_STATE, lambda s: states.append(s) if len(states) < 100_000 else None)
            orch = Orchestrator(node, scene, max_attempt_s=60.0, ack_timeout_s=30.0)
            orch.wait_ready(60.0)
            measures = orch.run_trial("B", 0.99, seed=1)
            # the next trial's reset opens the gripper and drives the arm back to the start pose
            # (answered only once it is there), so the arm starts the trial where robot_sim's would
            second = orch.run_trial("C", 0.99, seed=1)
            codes = procs.stop()
        assert ros.stop("bridge") == 0, ros.log("bridge")[-3000:]
    assert measures.success and second.success, (measures, second, ros.log("bridge")[-3000:])
    holding = [s for s in states if s.held_object == "B"]  # (the grasp event comes before the states that hold it)
    assert holding, "no state held B"
    last_trial = max(s.trial_id for s in states)
    start = next(s for s in states if s.trial_id == last_trial)  # the reset's state
    assert start.held_object is None and start.tick > holding[-1].tick
    assert math.dist(start.gripper_pose.position, scene.start_pose.position) <= RosConfig().reset_position_tol
    if reset_motion == "trajectory":  # the start configuration, not only the pose
        import numpy as np

        from services.robot_sim.model import fetch_model, to_angles
        from services.robot_sim.start import start_configuration

        home = to_angles(fetch_model(), np.array(start_configuration(SimConfig().torso_height, scene.start_pose)))
        assert np.abs(np.angle(np.exp(1j * (np.array(start.q) - home)))).max() < 1e-6
        assert "joint trajectory home" in ros.log("bridge")
    assert measures.time_to_grasp_s is not None and measures.time_to_grasp_s > 0.0
    assert measures.input_ticks > 0 and measures.grasp is not None
    outcomes = [(e.outcome, e.object) for e in events]
    assert ("success", "B") in outcomes and ("release", "B") in outcomes and outcomes[-1] == ("success", "C")
    stamps = [s.stamp_ns for s in states]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # the robot's clock, never back
    assert all(c == 0 for c in codes.values()), codes
    records = read_twists(ros.twist_log)
    moving = [r for r in records if any(r["twist"])]
    assert len(moving) > 100, "the arm hardly moved"
    assert all(r["frame"] == "base_link" for r in records)
    assert twist_violations(records, scene, SimConfig()) == []


@needs_ros
@pytest.mark.timeout(180)
def test_the_limits_hold_on_the_real_arm_whatever_the_arbiter_asks(tmp_path, rig):
    """An arbiter asking for 1 m/s straight down with a turn, for seconds: the Fetch gets twists
    scaled into the speed limits and cut at the table's margin, never into it; a stranger's
    commands are dropped."""
    scene = load_scene()
    with RosRig(tmp_path, rig) as ros:
        ros.bridge()
        with _study(ros) as node:
            stranger = Node("stranger", SessionOptions(rig=rig, connect=(ros.endpoint,), listen=("tcp/127.0.0.1:0",)))
            with stranger:
                pub = stranger.publisher(Topic.ROBOT_COMMAND)
                ros.pusher("--twist", "0.2,0.1,-1.0,0.0,0.0,0.6")
                assert _moving(ros.twist_log, time.time()), "the arm never moved"

                def low() -> bool:
                    records = read_twists(ros.twist_log)[-50:]
                    return len(records) == 50 and all(max(map(abs, r["twist"][:3])) < 0.01 for r in records)

                end = time.monotonic() + 60.0
                while not low() and time.monotonic() < end:  # until the table holds the arm
                    pub.put(RobotCommand(twist=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0), stamp_ns=time.time_ns()))
                    time.sleep(0.02)
                counters = _counters(node)
        assert ros.stop("bridge") == 0
    records = read_twists(ros.twist_log)
    assert low(), "the arm never came to rest against the limits"
    assert counters["speed_clipped_commands"] > 0 and counters["motion_clipped_ticks"] > 0, counters
    assert counters["foreign_robot_command"] > 0, counters
    assert twist_violations(records, scene, SimConfig()) == []


def _first_zero_after(path, t: float, timeout: float = 5.0) -> float | None:
    """Seconds from wall time ``t`` to the first zero twist the Fetch received after it."""
    found: list[float] = []

    def seen() -> bool:
        for r in read_twists(path):
            if r["t"] >= t and not any(r["twist"]):
                found.append(r["t"] - t)
                return True
        return False

    return found[0] if wait_for(seen, timeout=timeout, every=0.02) else None


def _moving(path, after: float) -> bool:
    return wait_for(
        lambda: sum(1 for r in read_twists(path)[-20:] if r["t"] > after and any(r["twist"])) >= 10,
        timeout=30.0,
        every=0.05,
    )


def _late_moving(path, t: float) -> list[dict]:
    """Non-zero twists stamped (the bridge's decision, ROS header stamp) later than t + STOP_BOUND_S,
    once the Fetch has received twists for twice that long after ``t`` (so that there is
    something to check: the bridge keeps sending zero twists at 100 Hz)."""
    assert wait_for(lambda: any(r["t"] > t + 2 * STOP_BOUND_S for r in read_twists(path)), timeout=10.0)
    return [r for r in read_twists(path) if any(r["twist"]) and r["stamp"] * 1e-9 > t + STOP_BOUND_S]


RUNS = 10


@needs_ros
@pytest.mark.timeout(300)
def test_stop_arbiter_kill_and_link_loss_zero_the_twist(tmp_path, rig):
    """With an arbiter moving the arm: the study's ``stop``, the arbiter SIGKILLed, and the rig's
    link cut (the router SIGKILLed, the arbiter a client of it) each bring zero twists: none non-zero stamped later than
    150 ms after it (the bridge stamps a twist when it decides it). The wall time to the first
    zero twist the Fetch received is printed."""
    measured: dict[str, list[float]] = {"stop": [], "arbiter SIGKILL": [], "link cut": []}
    with RosRig(tmp_path, rig) as ros:
        ros.bridge()
        for _ in range(RUNS):
            with _study(ros) as node:
                ros.pusher()
                assert _moving(ros.twist_log, time.time())
                t = time.time()
                assert _control(node, "stop").ok
                measured["stop"].append(_first_zero_after(ros.twist_log, t))
                assert _late_moving(ros.twist_log, t) == []
                assert _control(node, "release").ok
                assert _moving(ros.twist_log, time.time()), "release did not let the arm move again"
                t = time.time()
                ros.stop("pusher", signal.SIGKILL)
                measured["arbiter SIGKILL"].append(_first_zero_after(ros.twist_log, t))
                assert _late_moving(ros.twist_log, t) == []
        for _ in range(RUNS):
            ros.pusher("--mode", "client")  # its only link to the bridge is through the router
            assert _moving(ros.twist_log, time.time())
            t = time.time()
            ros.stop("router", signal.SIGKILL)
            measured["link cut"].append(_first_zero_after(ros.twist_log, t))
            assert _late_moving(ros.twist_log, t) == []
            ros.stop("pusher", signal.SIGKILL)
            ros.module("router", "services.router", "--listen", ros.endpoint)
            ros._ready("router", "router ready")
        assert ros.stop("bridge") == 0
    for what, values in measured.items():
        assert None not in values, (what, values)
        print(f"zero twist after {what}: " + ", ".join(f"{v * 1e3:.0f} ms" for v in values) + f" ({RUNS} runs)")
    assert twist_violations(read_twists(ros.twist_log), load_scene(), SimConfig()) == []


@needs_ros
@pytest.mark.timeout(120)
def test_roscore_killed_zero_twist_clear_error_exit_1(tmp_path, rig):
    with RosRig(tmp_path, rig) as ros:
        bridge = ros.bridge()
        ros.pusher()
        assert _moving(ros.twist_log, time.time())
        ros.stop("roscore", signal.SIGKILL)
        bridge.wait(timeout=30.0)
        log = ros.log("bridge")
        assert bridge.returncode == 1, log[-3000:]
        assert "ROS master at http://127.0.0.1:" in log and "lost" in log
        last = read_twists(ros.twist_log)[-1]
    assert not any(last["twist"]), last  # the Fetch heard the zero twists: peer links outlive the master


@needs_ros
@pytest.mark.timeout(120)
def test_objects_follow_the_labs_tracking_when_it_publishes_them(tmp_path, rig):
    """object_pose_topic set: an object's pose in the RobotStates is where the tracking says; the
    others stay at the scene's poses."""
    scene = load_scene()
    config = tmp_path / "ros.toml"
    config.write_text('object_pose_topic = "/mocap/{object}/pose"\n')
    with RosRig(tmp_path, rig, fetch_args=("--object-pose", "C=0.9,0.2,0.8")) as ros:
        ros.bridge("--ros-config", str(config))
        with _study(ros) as node:
            states: list[RobotState] = []
            node.subscribe(Topic.ROBOT_STATE, states.append)
            assert wait_for(
                lambda: states and states[-1].object_poses["C"].position != scene.objects[2].pose.position, timeout=10.0
            )
            last = states[-1]
        assert ros.stop("bridge") == 0
    assert scene.objects[2].id == "C"
    assert last.object_poses["C"].position == pytest.approx((0.9, 0.2, 0.8))
    assert last.object_poses["A"].position == pytest.approx(scene.objects[0].pose.position)


@needs_ros
@pytest.mark.timeout(240)
def test_a_bridge_killed_mid_trial_is_a_rig_fault_and_the_trial_runs_again(tmp_path, rig):
    """SIGKILL the bridge while the simulated operator moves the arm (the Fetch's controller
    holds the arm once twists stop): the orchestrator records a rig fault, and once the bridge
    is started again (it asks the study for its context, as robot_sim does) the trial runs
    again, its reset driving the arm home, to a grasp."""
    import threading

    from rig.launcher import RigProcesses
    from services.study.orchestrator import Orchestrator

    scene = load_scene()
    with RosRig(tmp_path, rig) as ros:
        ros.bridge()
        with (
            RigProcesses(
                rig=rig, join=ros.endpoint, services=("inference", "arbiter", "input"), extra={"input": ["--seed", "2"]}
            ) as procs,
            _study(ros) as node,
        ):
            orch = Orchestrator(node, scene, max_attempt_s=60.0, ack_timeout_s=30.0)
            orch.wait_ready(60.0)
            result: list = []
            runner = threading.Thread(target=lambda: result.append(orch.run_trial("D", 0.99, seed=2)), daemon=True)
            runner.start()
            assert _moving(ros.twist_log, time.time()), "the trial never moved the arm"
            ros.stop("bridge", signal.SIGKILL)
            ros.env["SC_RECOVER_S"] = "10"
            ros.bridge()
            runner.join(timeout=180)
            codes = procs.stop()
        assert ros.stop("bridge") == 0
    assert result and result[0].success, (result, ros.log("bridge")[-3000:])
    assert len(orch.faults) == 1 and orch.faults[0].service == "robot_sim", orch.faults
    assert "study context after" in ros.log("bridge")
    assert all(c == 0 for c in codes.values()), codes
    assert twist_violations(read_twists(ros.twist_log), scene, SimConfig()) == []
