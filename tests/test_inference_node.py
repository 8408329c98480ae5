"""The inference node over in-process zenoh: states and user commands in, one Belief per
command out; resets on trial start and after a successful grasp; flags; SIGTERM exit."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import pytest

from common.keys import Topic
from common.messages import Belief, GraspEvent, Pose, RobotState, TrialEvent, UserCommand
from common.scene import load_scene, serve_scene
from services.inference.config import InferenceConfig
from services.inference.estimator import GoalEstimator
from services.inference.node import InferenceNode, resolve_scene, serve
from tests.conftest import free_port, wait_for

ROOT = Path(__file__).resolve().parents[1]
SCENE = load_scene()
TOWARD_A = (0.0, 0.1, 0.0, 0.0, 0.0, 0.0)  # +y: the mug is to the left


@pytest.fixture
def rig_nodes(make_node):
    """(driver node, the InferenceNode), the inference body running in a thread until stop."""
    inference_node = make_node("inference")
    driver = make_node("driver")
    stop = threading.Event()
    result: list[InferenceNode] = []
    thread = threading.Thread(target=lambda: result.append(serve(inference_node, SCENE, InferenceConfig(), stop)))
    thread.start()
    try:
        beliefs: list[Belief] = []
        driver.subscribe(Topic.BELIEF, beliefs.append)
        alive = driver.watch_alive()
        assert wait_for(lambda: "inference" in alive, 5.0)
        yield driver, beliefs
    finally:
        stop.set()
        thread.join(5.0)
    assert not thread.is_alive() and result[0].answered >= 0


def settle(driver, beliefs, n: int) -> None:
    assert wait_for(lambda: len(beliefs) >= n, 5.0), f"{len(beliefs)} of {n} beliefs"


def test_every_user_command_gets_a_belief_at_the_state_it_answers(rig_nodes):
    """The lockstep rule: a command answered before the next one arrives is never coalesced, and
    each is answered at the state it names."""
    driver, beliefs = rig_nodes
    states, users = driver.publisher(Topic.ROBOT_STATE), driver.publisher(Topic.USER_COMMAND)
    assert states.wait_matched() and users.wait_matched()  # let the subscriptions meet
    for k in range(1, 41):
        states.put(RobotState(tick=k, gripper_pose=SCENE.start_pose, stamp_ns=k * 10_000_000))
        users.put(UserCommand(twist=TOWARD_A, active=True, state_seq=k, stamp_ns=k * 10_000_000))
        settle(driver, beliefs, k)  # as lockstep does: the next state waits for it
    time.sleep(0.1)
    assert len(beliefs) == 40  # one each, no more
    assert [b.user_seq for b in beliefs] == list(range(1, 41))
    assert [b.state_seq for b in beliefs] == list(range(1, 41))
    assert all(b.observed_action == 2 for b in beliefs)
    assert beliefs[-1].inferred_goal == "A" and beliefs[-1].stamp_ns == 400_000_000
    assert beliefs[-1].goal_probabilities[0] > beliefs[0].goal_probabilities[0] > 0.25


def test_a_burst_is_coalesced_to_the_latest_and_every_command_is_accounted_for(make_node):
    """Commands faster than the worker: the newest is always answered, the ones it replaced are
    counted, none is silently lost (received = answered + coalesced)."""
    inference_node, driver = make_node("inference", announce=False), make_node("driver")
    wired = InferenceNode(inference_node, GoalEstimator(SCENE))
    try:
        beliefs: list[Belief] = []
        driver.subscribe(Topic.BELIEF, beliefs.append)
        states, users = driver.publisher(Topic.ROBOT_STATE), driver.publisher(Topic.USER_COMMAND)
        assert states.wait_matched() and users.wait_matched()
        states.put(RobotState(gripper_pose=SCENE.start_pose, stamp_ns=10_000_000))
        n = 2000
        users.put(UserCommand(twist=TOWARD_A, active=True, stamp_ns=11_000_000))  # seq 1, answered first
        assert wait_for(lambda: len(beliefs) == 1)
        for k in range(2, n + 1):
            users.put(UserCommand(twist=TOWARD_A, active=True, stamp_ns=10_000_000 + k * 1_000_000))
        time.sleep(0.3)
        n += 1
        users.put(UserCommand(twist=TOWARD_A, active=True, stamp_ns=10_000_000 + n * 1_000_000))  # after the burst
        missed = lambda: inference_node.counters["missed_user_command"]  # noqa: E731
        assert wait_for(lambda: beliefs and beliefs[-1].user_seq == n and len(beliefs) == wired.answered, 10.0)
        # Every command is accounted for: answered, coalesced (superseded before the worker took
        # it), or missed (zenoh dropped it on the way: a gap in the publisher's seq).
        assert wired.answered + wired.coalesced == wired.received and wired.received + missed() == n
        assert len(beliefs) == wired.answered and wired.coalesced > 0
        assert [b.user_seq for b in beliefs] == sorted(set(b.user_seq for b in beliefs))  # in order, each once
        assert inference_node.counters["coalesced"] == wired.coalesced
    finally:
        wired.close()


def test_inactive_commands_and_commands_before_any_state_apply_the_transition_only(rig_nodes):
    driver, beliefs = rig_nodes
    users = driver.publisher(Topic.USER_COMMAND)
    assert users.wait_matched()
    users.put(UserCommand(twist=TOWARD_A, active=True))  # no RobotState yet
    settle(driver, beliefs, 1)
    users.put(UserCommand(active=False))
    settle(driver, beliefs, 2)
    assert [b.observed_action for b in beliefs] == [None, None]
    assert all(b.inferred_goal is None for b in beliefs)


def test_trial_start_and_a_successful_grasp_reset_the_belief(rig_nodes):
    driver, beliefs = rig_nodes
    states, users = driver.publisher(Topic.ROBOT_STATE), driver.publisher(Topic.USER_COMMAND)
    trials, grasps = driver.publisher(Topic.TRIAL_EVENT), driver.publisher(Topic.GRASP_EVENT)
    assert all(p.wait_matched() for p in (states, users, trials, grasps))
    states.put(RobotState(gripper_pose=SCENE.start_pose))
    # Stamped 20 ms apart, as a 50 Hz source would be: evidence counts per second of message
    # time, and a burst stamped by the publisher (microseconds apart) would carry almost none.
    stamps = itertools.count(20_000_000, 20_000_000)

    def push(n: int, total: int) -> None:
        for i in range(n):  # one at a time, as a 50 Hz source sends them (a burst would be coalesced)
            users.put(UserCommand(twist=TOWARD_A, active=True, stamp_ns=next(stamps)))
            settle(driver, beliefs, total - n + i + 1)

    push(30, 30)
    assert beliefs[-1].inferred_goal == "A"
    trials.put(TrialEvent(kind="trial_start", trial_id=5, object="B"))
    time.sleep(0.2)
    users.put(UserCommand(active=False, stamp_ns=next(stamps)))
    settle(driver, beliefs, 31)
    assert beliefs[-1].trial_id == 5 and beliefs[-1].inferred_goal is None
    assert beliefs[-1].goal_probabilities == pytest.approx([0.25] * 4)
    push(30, 61)
    grasps.put(GraspEvent(outcome="failure", object="A"))  # a failed grasp changes nothing
    time.sleep(0.2)
    push(1, 62)
    assert beliefs[-1].inferred_goal == "A"
    grasps.put(GraspEvent(outcome="success", object="A", grasp="front", trial_id=5))
    time.sleep(0.2)
    users.put(UserCommand(active=False, stamp_ns=next(stamps)))
    settle(driver, beliefs, 63)
    assert beliefs[-1].inferred_goal is None and beliefs[-1].trial_id == 5


def test_the_service_process_exits_0_within_2_s_of_sigterm(rig):
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.inference",
            "--rig",
            rig,
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--scene",
            str(ROOT / "common" / "scenes" / "default.toml"),
            "--beta",
            "400",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        deadline = time.monotonic() + 15.0
        output = b""
        while b"inference on 8 grasps" not in output and time.monotonic() < deadline:
            output += proc.stdout.readline()
        assert b"beta 400" in output, output.decode()
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        assert proc.wait(timeout=5.0) == 0
        assert time.monotonic() - t0 < 2.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()


def test_bad_flags_exit_2_naming_the_field(rig):
    out = subprocess.run(
        [sys.executable, "-m", "services.inference", "--rig", rig, "--t-grasp", "0.8", "--t-goal", "0.5"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2 and "t_grasp + t_goal" in out.stderr


def test_without_a_scene_file_the_rigs_scene_is_used_else_the_default(make_node):
    inference_node, robot = make_node("inference"), make_node("robot_sim")
    stop = threading.Event()
    assert resolve_scene(inference_node, None, 0.3, stop).name == "default"  # nobody answers
    serve_scene(robot, msgspec.structs.replace(SCENE, name="rig-scene"))
    assert resolve_scene(inference_node, None, 3.0, stop).name == "rig-scene"
    assert resolve_scene(inference_node, str(ROOT / "common" / "scenes" / "default.toml"), 3.0, stop).name == "default"


def test_a_command_that_arrives_before_its_state_waits_for_it(rig_nodes, make_node):
    """Lockstep: the command for state k is answered at state k's pose even when it overtakes
    the state (published here from another session, as robot_sim would)."""
    driver, beliefs = rig_nodes
    robot = make_node("robot_sim")
    states, users = robot.publisher(Topic.ROBOT_STATE), driver.publisher(Topic.USER_COMMAND)
    assert states.wait_matched() and users.wait_matched()
    states.put(RobotState(gripper_pose=SCENE.start_pose))  # seq 1
    time.sleep(0.1)
    there = RobotState(gripper_pose=Pose((0.78, 0.25, 0.77)))  # just short of A/front
    users.put(UserCommand(twist=(0.0, 0.0, -0.1, 0.0, 0.0, 0.0), active=True, state_seq=2))
    time.sleep(0.002)
    states.put(there)  # seq 2, late
    settle(driver, beliefs, 1)
    expected = GoalEstimator(SCENE).observe(
        UserCommand(twist=(0.0, 0.0, -0.1, 0.0, 0.0, 0.0), active=True), msgspec.structs.replace(there, seq=2)
    )
    assert beliefs[0].state_seq == 2
    assert beliefs[0].grasp_probabilities == pytest.approx(expected.grasp_probabilities, abs=1e-15)
