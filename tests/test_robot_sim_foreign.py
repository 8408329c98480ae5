"""A foreign sender on a running rig (issue 9): a second zenoh session that subscribes to
robot/state and answers every state with a RobotCommand carrying its stamp, at 100 Hz, with
huge downward, sideways and turning twists and a close with a new seq every tick. robot_sim
runs in real time; what the arm did is judged from the RobotStates the intruder received.
"""

from __future__ import annotations

import re
import threading

import numpy as np

from common.codec import encode
from common.keys import Topic
from common.messages import ControlReply, ControlRequest, GraspEvent, RobotCommand, RobotState
from common.scene import load_scene
from services.robot_sim.body import state_body_points
from services.robot_sim.config import SimConfig
from services.robot_sim.sim import ArmSim
from tests.conftest import wait_for
from tests.test_robot_sim_limits import rotation_angle, table_violations, workspace_violations
from tests.test_robot_sim_node import running

SCENE = load_scene()
#: The defaults, but a workspace box 0.70 m wide (y -0.35 .. 0.35) instead of 1.60: the
#: start posture's elbow is at y = 0.28, so two seconds of attack reach the box as well as the
#: table.
CONFIG = SimConfig(workspace_min=(-0.10, -0.35, 0.40), workspace_max=(1.10, 0.35, 1.60))
TICKS = 200  # 2 s at 100 Hz


def attack(k: int) -> tuple[float, ...]:
    """The intruder's twist for its k-th command: down, then down and sideways, then all at once."""
    if k < 80:
        return (0.0, 0.0, -1e12, 0.0, 0.0, 0.0)  # straight down into the table (issue 9: to z = 0.24)
    if k < 160:
        return (0.0, 1e12, -1e12, 0.0, 0.0, 0.0)  # sideways along it, into the workspace's side
    return (1e12, 1e12, -1e12, 1e9, -1e9, 1e9)  # everything, turning too


def counter(detail: str, name: str) -> int:
    match = re.search(rf"\b{name} (\d+)", detail)
    assert match, detail
    return int(match.group(1))


def test_a_foreign_sender_cannot_break_the_limits_or_spam_grasp_attempts(make_node):
    sim_side = make_node("robot_sim")
    intruder = make_node("intruder")  # any zenoh session that knows the rig's name
    key = intruder.key(Topic.ROBOT_COMMAND)
    states: list[RobotState] = []
    events: list[GraspEvent] = []
    lock = threading.Lock()

    def answer(state: RobotState) -> None:  # copy the state's stamp, new seq and close every time
        with lock:
            k = len(states)
            states.append(state)
        if k < TICKS:
            command = RobotCommand(
                twist=attack(k), gripper="close", stamp_ns=state.stamp_ns, seq=k + 1, state_seq=state.seq
            )
            intruder.session.put(key, encode(command))  # raw bytes: no rig Publisher involved

    intruder.subscribe(Topic.GRASP_EVENT, events.append)
    intruder.subscribe(Topic.ROBOT_STATE, answer)
    sim = ArmSim(SCENE, CONFIG)
    with running(sim_side, sim):
        assert wait_for(lambda: len(states) >= TICKS + 5, timeout=20)
        [reply] = intruder.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="get"))
    with lock:
        received = list(states)
    applied = [s for s in received if s.command_seq]
    assert len(applied) > 0.8 * TICKS  # the intruder's commands were followed, as in the issue...
    dt = sim.dt
    for before, after in zip(received, received[1:]):  # ...but within every limit
        twist = np.array(after.applied_twist)
        assert np.linalg.norm(twist[:3]) <= CONFIG.max_linear_speed * (1 + 1e-9)
        assert np.linalg.norm(twist[3:]) <= CONFIG.max_angular_speed * (1 + 1e-9)
        if after.tick == before.tick + 1:
            moved = np.linalg.norm(np.subtract(after.gripper_pose.position, before.gripper_pose.position))
            assert moved <= CONFIG.max_linear_speed * dt * (1 + 1e-6)
            assert rotation_angle(before, after) <= CONFIG.max_angular_speed * dt * (1 + 1e-6)
        points = state_body_points(after)
        assert len(table_violations(points, CONFIG)) == 0
        assert len(workspace_violations(points, CONFIG)) == 0
    low = min(state_body_points(s)[:, 2].min() for s in received)
    assert low > CONFIG.workspace_min[2]  # issue 9: 0.24 m
    # the gripper came down onto the table and went sideways as far as the box allows
    y_max = max(state_body_points(s)[:, 1].max() for s in received)
    assert y_max > CONFIG.workspace_max[1] - 0.005
    # one grasp attempt (the first close, on nothing); every later close was refused
    assert [e.outcome for e in events] == ["failure"]
    assert reply.ok
    for name in ("speed_clipped_commands", "motion_clipped_ticks", "refused_closes"):
        assert counter(reply.detail, name) > 0, reply.detail
    assert counter(reply.detail, "refused_closes") >= 0.8 * TICKS - 1
