"""ArmSim: message-time clock, stale and rejected commands, the state it reports, determinism."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from common.codec import decode, encode
from common.messages import RobotCommand, RobotState
from common.scene import load_scene
from services.robot_sim.config import SimConfig
from services.robot_sim.model import ARM_LINKS
from services.robot_sim.sim import ArmSim

SCENE = load_scene()
X = (0.05, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.fixture
def sim() -> ArmSim:
    return ArmSim(SCENE)


def test_the_clock_starts_at_tick_one_and_advances_one_dt_per_step(sim):
    assert (sim.state.tick, sim.state.stamp_ns) == (1, 10_000_000)  # stamp 0 would mean "unset"
    state = sim.step(None).state
    assert (state.tick, state.stamp_ns, sim.time_ns) == (2, 20_000_000, 20_000_000)
    assert ArmSim(SCENE, SimConfig(rate_hz=250.0)).step(None).state.stamp_ns == 8_000_000


def test_state_fills_every_field(sim):
    state = sim.step(RobotCommand(twist=X, stamp_ns=sim.time_ns, seq=7)).state
    assert len(state.q) == 7 and len(state.dq) == 7 and any(state.dq)
    assert [lp.name for lp in state.link_poses] == list(ARM_LINKS)
    assert state.link_poses[-1].pose == state.gripper_pose
    assert set(state.object_poses) == {"A", "B", "C", "D"}
    assert state.object_poses["B"] == SCENE.objects[1].pose
    assert state.gripper_aperture == pytest.approx(0.10) and state.held_object is None
    assert state.applied_twist[0] == pytest.approx(0.05) and state.command_seq == 7
    assert state.seq == 0  # the publisher numbers states
    assert decode(encode(state), RobotState) == state  # valid on the wire (finite, in range)


def test_a_stale_command_stops_the_arm(sim):
    for _ in range(30):
        sim.step(None)
    old = RobotCommand(twist=X, stamp_ns=sim.time_ns - 200_000_000, seq=1)  # 0.2 s old
    before = sim.state.gripper_pose
    state = sim.step(old).state
    assert state.dq == [0.0] * 7 and state.gripper_pose == before and state.command_seq == 0
    assert sim.stale_ticks == 1


def test_a_command_left_unrefreshed_stops_the_arm_after_the_timeout(sim):
    cmd = RobotCommand(twist=X, stamp_ns=sim.time_ns, seq=1)  # answers the current state
    moving = [any(sim.step(cmd).state.dq) for _ in range(20)]
    # fresh while stamp >= now - 0.1 s: the tick it answers and the 10 after it (10 ms ticks)
    assert moving == [True] * 11 + [False] * 9
    still = sim.state.gripper_pose
    assert sim.step(cmd).state.gripper_pose == still


def test_a_command_stamped_ahead_of_sim_time_is_not_followed(sim):
    wall = RobotCommand(twist=X, stamp_ns=1_700_000_000_000_000_000, seq=1)  # a wall-clock stamp
    assert sim.step(wall).state.dq == [0.0] * 7
    assert (sim.clock_mismatch_ticks, sim.stale_ticks) == (1, 0)


@pytest.mark.parametrize("twist", [(math.nan, 0, 0, 0, 0, 0), (0, 0, 0, 0, math.inf, 0), (0, -math.inf, 0, 0, 0, 0)])
def test_non_finite_commands_are_rejected_and_counted(sim, twist):
    before = sim.state.gripper_pose
    cmd = RobotCommand(twist=twist, gripper="close", stamp_ns=sim.time_ns, seq=1)
    result = sim.step(cmd)
    assert result.state.dq == [0.0] * 7 and result.state.gripper_pose == before
    assert result.events == [] and sim.rejected_commands == 1
    sim.step(cmd)  # the same command again (a real-time loop re-using the latest) counts once
    assert sim.rejected_commands == 1
    sim.step(RobotCommand(twist=twist, stamp_ns=sim.time_ns, seq=2))
    assert sim.rejected_commands == 2


@pytest.mark.parametrize(
    "twist",
    [(1e300, 0, 0, 0, 0, 0), (0.8, 0.8, 0, 0, 0, 0), (0, 0, 0, 2.0, 2.0, 2.0), (-1.7e308, 1e-300, 0, 0, 0, 1e308)],
)
def test_too_fast_commands_are_scaled_into_the_speed_limits_and_counted(sim, twist):
    cmd = RobotCommand(twist=twist, stamp_ns=sim.time_ns, seq=1)
    applied = np.array(sim.step(cmd).state.applied_twist)
    c = sim.config
    assert np.linalg.norm(applied[:3]) <= c.max_linear_speed * (1 + 1e-9)
    assert np.linalg.norm(applied[3:]) <= c.max_angular_speed * (1 + 1e-9)
    big = np.array(twist) / np.max(np.abs(twist))
    assert applied @ big / (np.linalg.norm(applied) * np.linalg.norm(big)) == pytest.approx(1.0, abs=1e-6)  # direction
    # at a limit (a hair below it: the real motion over the tick is held to the limit too)
    assert max(
        np.linalg.norm(applied[:3]) / c.max_linear_speed, np.linalg.norm(applied[3:]) / c.max_angular_speed
    ) == pytest.approx(1.0, abs=1e-2)
    assert (sim.speed_clipped_commands, sim.rejected_commands) == (1, 0)
    sim.step(cmd)  # the same command again counts once
    assert sim.speed_clipped_commands == 1


def test_an_unknown_gripper_request_is_rejected(sim):
    bad = msgspec.structs.replace(RobotCommand(twist=X, stamp_ns=sim.time_ns, seq=1), gripper="squeeze")
    assert sim.step(bad).state.dq == [0.0] * 7 and sim.rejected_commands == 1


def test_a_gripper_request_applies_once_per_command(sim):
    cmd = RobotCommand(gripper="close", stamp_ns=sim.time_ns, seq=3)
    first = sim.step(cmd)
    assert [e.outcome for e in first.events] == ["failure"]
    assert [sim.step(cmd).events for _ in range(3)] == [[], [], []]  # same seq stepped again
    assert sim.refused_closes == 0  # ...is not even a request
    again = sim.step(RobotCommand(gripper="close", stamp_ns=sim.time_ns, seq=4))
    assert again.events == [] and sim.refused_closes == 1  # closed already: not a new attempt
    sim.step(RobotCommand(gripper="open", stamp_ns=sim.time_ns, seq=5))
    retry = sim.step(RobotCommand(gripper="close", stamp_ns=sim.time_ns, seq=6))
    assert [e.outcome for e in retry.events] == ["failure"]  # reopened: a new press is a new attempt


def test_reset_restores_arm_objects_gripper_and_takes_one_tick(sim):
    start = sim.state
    for k in range(30):
        sim.step(RobotCommand(twist=(0.05, 0.05, 0, 0, 0, 0.3), stamp_ns=sim.time_ns, seq=k + 1))
    tick = sim.tick
    state = sim.reset(trial_id=5)
    assert state.tick == tick + 1 and state.trial_id == 5 and sim.state is state
    assert state.q == start.q and state.gripper_pose == start.gripper_pose
    assert state.object_poses == start.object_poses and state.dq == [0.0] * 7


def test_commands_from_before_a_reset_are_ignored(sim):
    cmd = RobotCommand(twist=X, stamp_ns=sim.time_ns, seq=1)
    sim.step(cmd)
    sim.reset(1)
    assert sim.step(cmd).state.dq == [0.0] * 7
    assert sim.step(RobotCommand(twist=X, stamp_ns=sim.time_ns, seq=2)).state.dq != [0.0] * 7


def scripted_run(seed: int, ticks: int = 150) -> list[RobotState]:
    rng = np.random.default_rng(seed)
    sim = ArmSim(SCENE, SimConfig(lockstep=True))
    states = [sim.state]
    for k in range(ticks):
        twist = tuple(float(v) for v in rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.1, 0.5, 0.5, 0.5])
        gripper = ["none", "close", "open"][int(rng.integers(0, 3))] if k % 25 == 0 else "none"
        stamp = sim.time_ns if k % 17 else sim.time_ns - 500_000_000  # some stale ones
        states.append(sim.step(RobotCommand(twist=twist, gripper=gripper, stamp_ns=stamp, seq=k + 1)).state)
        if k == 90:
            states.append(sim.reset(2))
    return states


def test_identical_inputs_give_identical_states():
    a, b = scripted_run(3), scripted_run(3)
    assert a == b
    assert scripted_run(4) != a  # and the comparison is not vacuous
