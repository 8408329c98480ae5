"""robot_sim over in-process zenoh: commands in, states and grasp events out, reset, lockstep."""

from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Iterator

import msgspec
import numpy as np
import pytest

from common.keys import Topic
from common.messages import ControlReply, ControlRequest, GraspEvent, RobotCommand, RobotState
from common.scene import fetch_scene, load_scene
from common.service import Node
from services.robot_sim.config import SimConfig
from services.robot_sim.node import SimNode
from services.robot_sim.sim import ArmSim
from tests.conftest import wait_for

SCENE = load_scene()
X = (0.05, 0.0, 0.0, 0.0, 0.0, 0.0)


@contextmanager
def running(node: Node, sim: ArmSim) -> Iterator[SimNode]:
    """The SimNode's loop on a thread, stopped and joined on exit (the node is closed by make_node)."""
    sim_node = SimNode(node, sim)
    stop = threading.Event()
    thread = threading.Thread(target=sim_node.run, args=(stop,), name="robot_sim", daemon=True)
    thread.start()
    try:
        yield sim_node
    finally:
        stop.set()
        thread.join(timeout=5.0)
        assert not thread.is_alive(), "robot_sim loop did not stop"


class Recorder:
    """Collects what a peer receives."""

    def __init__(self, node: Node) -> None:
        self.states: list[RobotState] = []
        self.events: list[GraspEvent] = []
        self.lock = threading.Lock()
        node.subscribe(Topic.ROBOT_STATE, self._state)
        node.subscribe(Topic.GRASP_EVENT, self._event)
        self.on_state = None

    def _state(self, state: RobotState) -> None:
        with self.lock:
            self.states.append(state)
        if self.on_state:
            self.on_state(state)

    def _event(self, event: GraspEvent) -> None:
        with self.lock:
            self.events.append(event)

    def latest(self) -> RobotState | None:
        with self.lock:
            return self.states[-1] if self.states else None


def test_commands_in_states_out_and_a_silent_arbiter_stops_the_arm(make_node):
    sim_side = make_node("robot_sim")
    peer = make_node("arbiter")
    rec = Recorder(peer)
    commands = peer.publisher(Topic.ROBOT_COMMAND)
    answering = threading.Event()
    answering.set()

    def answer(state: RobotState) -> None:  # like the arbiter: one command per state, stamped with it
        if answering.is_set():
            commands.put(RobotCommand(twist=X, state_seq=state.seq, stamp_ns=state.stamp_ns))

    rec.on_state = answer
    with running(sim_side, ArmSim(SCENE)):
        assert wait_for(lambda: sum(1 for s in list(rec.states) if s.command_seq) >= 50, timeout=10)
        answering.clear()
        last_sent = rec.latest().tick
        assert wait_for(lambda: rec.latest().tick > last_sent + 30, timeout=10)
    states = list(rec.states)
    seqs = [s.seq for s in states]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # every tick published, in order
    assert all(b.stamp_ns - a.stamp_ns == 10_000_000 for a, b in zip(states, states[1:]))
    moving = [s for s in states if s.command_seq]
    assert all(s.applied_twist[0] == pytest.approx(0.05) for s in moving)
    dx = states[-1].gripper_pose.position[0] - states[0].gripper_pose.position[0]
    assert dx == pytest.approx(0.05 * len(moving) * 0.01, rel=0.05)
    assert all(s.dq == [0.0] * 7 for s in states[-10:])  # stale: the arm stopped
    assert sim_side.drops == {}


def test_a_grasp_over_the_wire_reports_success_then_release(make_node):
    grasp = SCENE.objects[0].grasps[0]  # A/front
    scene = msgspec.structs.replace(SCENE, start_pose=grasp.keypoints[-1].pose)
    sim_side = make_node("robot_sim")
    peer = make_node("arbiter")
    rec = Recorder(peer)
    commands = peer.publisher(Topic.ROBOT_COMMAND)
    with running(sim_side, ArmSim(scene)):
        assert wait_for(lambda: rec.latest() is not None)
        state = rec.latest()
        commands.put(RobotCommand(gripper="close", state_seq=state.seq, stamp_ns=state.stamp_ns))
        assert wait_for(lambda: rec.events)
        assert wait_for(lambda: rec.latest().held_object == "A")
        state = rec.latest()
        commands.put(RobotCommand(gripper="open", state_seq=state.seq, stamp_ns=state.stamp_ns))
        assert wait_for(lambda: len(rec.events) >= 2)
    success, release = rec.events[:2]
    assert (success.outcome, success.object, success.grasp) == ("success", "A", "front")
    assert success.position_error < 1e-4
    assert (release.outcome, release.object) == ("release", "A")
    assert len(rec.events) == 2  # the latest command is stepped every tick, but applied once


def test_reset_over_the_control_queryable_and_the_scene_is_served(make_node):
    sim_side = make_node("robot_sim")
    peer = make_node("study")
    rec = Recorder(peer)
    commands = peer.publisher(Topic.ROBOT_COMMAND)
    with running(sim_side, ArmSim(SCENE)):
        assert wait_for(lambda: fetch_scene(peer, timeout=0.5) is not None, timeout=10.0)  # the queryable reached us
        assert fetch_scene(peer) == SCENE
        assert wait_for(lambda: rec.latest() is not None)
        for _ in range(20):
            state = rec.latest()
            commands.put(RobotCommand(twist=(0.1, 0, 0, 0, 0, 0), state_seq=state.seq, stamp_ns=state.stamp_ns))
            wait_for(lambda: rec.latest().tick > state.tick)
        moved = rec.latest()
        assert moved.gripper_pose.position[0] > SCENE.start_pose.position[0] + 0.01
        [reply] = peer.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="reset", trial_id=7))
        assert reply.ok and "trial 7" in reply.detail
        assert wait_for(lambda: rec.latest().trial_id == 7)
        fresh = next(s for s in rec.states if s.trial_id == 7)
        assert fresh.gripper_pose.position == pytest.approx(SCENE.start_pose.position, abs=1e-5)
        assert fresh.stamp_ns == reply.stamp_ns
        [bad] = peer.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="explode"))
        assert not bad.ok and "reset" in bad.detail


def test_undecodable_commands_are_dropped_and_counted(make_node):
    sim_side = make_node("robot_sim")
    peer = make_node("fuzzer")
    rec = Recorder(peer)
    with running(sim_side, ArmSim(SCENE)):
        assert wait_for(lambda: rec.latest() is not None)
        peer.session.put(peer.key(Topic.ROBOT_COMMAND), b"\xc1 not msgpack")
        assert wait_for(lambda: sum(sim_side.drops.values()) == 1)
        tick = rec.latest().tick
        assert wait_for(lambda: rec.latest().tick > tick + 5)  # still ticking


def test_lockstep_waits_for_the_answer_to_each_state_and_is_deterministic(make_node):
    config = SimConfig(lockstep=True, lockstep_timeout_s=2.0)
    sim_side = make_node("robot_sim")
    peer = make_node("arbiter")
    rec = Recorder(peer)
    commands = peer.publisher(Topic.ROBOT_COMMAND)
    sent: list[RobotCommand] = []
    ticks = 80

    def answer(state: RobotState) -> None:
        if len(sent) >= ticks:
            return
        k = state.tick
        # a decoy answering an older state first: lockstep must ignore it
        commands.put(RobotCommand(twist=(-0.1, 0, 0, 0, 0, 0), state_seq=state.seq - 1, stamp_ns=state.stamp_ns))
        twist = (0.04 * np.cos(k / 10), 0.04 * np.sin(k / 10), 0.0, 0.0, 0.0, 0.2 * np.sin(k / 7))
        gripper = "close" if k == 40 else "none"
        sent.append(
            commands.put(
                RobotCommand(
                    twist=tuple(float(v) for v in twist), gripper=gripper, state_seq=state.seq, stamp_ns=state.stamp_ns
                )
            )
        )

    rec.on_state = answer
    sim_node = SimNode(sim_side, ArmSim(SCENE, config))
    # the route to the peer's subscriber is up before state 1 (a query before the queryable's
    # declaration has reached the peer gets no reply: ask until one comes)
    assert wait_for(lambda: fetch_scene(peer, timeout=0.5) is not None, timeout=10.0)
    stop = threading.Event()
    thread = threading.Thread(target=sim_node.run, args=(stop,), daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: len(rec.states) >= ticks + 1, timeout=20)
    finally:
        stop.set()
        thread.join(timeout=5.0)
    assert not thread.is_alive()
    assert sim_node.lockstep_timeouts == 0
    states = rec.states[: ticks + 1]
    assert [s.command_seq for s in states[1:]] == [c.seq for c in sent[:ticks]]  # each answer, no decoy
    # The same commands stepped in-process give the very same states.
    replay = ArmSim(SCENE, config)
    expected = [replay.state] + [replay.step(c).state for c in sent[:ticks]]
    assert [msgspec.structs.replace(s, seq=0) for s in states] == expected
    assert [e.outcome for e in rec.events] == ["failure"]


def test_clipped_and_refused_input_is_logged_rate_limited_and_reported_by_get(make_node, caplog):
    sim_side = make_node("robot_sim")
    peer = make_node("study")
    sim = ArmSim(SCENE)
    sim_node = SimNode(sim_side, sim)
    caplog.set_level("WARNING", logger="sc.robot_sim")
    for k in range(30):  # too fast and down into the table, closing every tick
        sim_node.step(
            RobotCommand(twist=(0.0, 0.0, -5.0, 0.0, 0.0, 0.0), gripper="close", stamp_ns=sim.time_ns, seq=k + 1)
        )
        sim_node._warn_counters()
    sim.motion_clipped_ticks += 1  # and whatever else grows: within 5 s, not logged again
    sim_node._warn_counters()
    messages = [r.getMessage() for r in caplog.records]
    assert sum("scaled down into the limits" in m for m in messages) == 1
    assert sum("close requests refused" in m for m in messages) == 1
    assert sum("cut or slid at the table" in m for m in messages) <= 1
    [reply] = peer.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="get"))
    assert reply.ok and "speed_clipped_commands 30" in reply.detail and "refused_closes 29" in reply.detail
    assert "motion_clipped_ticks" in reply.detail and "speed_scaled_ticks" in reply.detail
    # the same counts are the node's counters, so the stats key and `rig health` show them
    assert sim_side.counters["speed_clipped_commands"] == 30 and sim_side.counters["refused_closes"] == 29
