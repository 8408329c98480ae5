"""The input node over in-process zenoh: live sources at their rate, the simulated operator's
lockstep answers and headset view, replay timing, and the process exiting cleanly on SIGTERM."""

from __future__ import annotations

import signal
import statistics
import threading
import time

import pytest
from evdev import ecodes

from common.keys import Topic
from common.messages import Hologram, HologramScene, Pose, RobotState, TrialEvent, UserCommand
from common.scene import load_scene
from services.input.gamepad import GamepadSource
from services.input.mapping import load_mapping
from services.input.node import OperatorNode, publish_live, publish_replay
from services.input.replay import ReplaySource, read_recording
from services.input.simulated import SimulatedOperator
from common.service import Node
from common.session import SessionOptions
from tests.conftest import free_port, spawned, wait_for
from tests.test_input_gamepad import FakeBus, axis


class Inbox:
    """UserCommands received by a probe node, with their arrival times."""

    def __init__(self, node) -> None:
        self.items: list[tuple[float, UserCommand]] = []
        self._lock = threading.Lock()
        node.subscribe(Topic.USER_COMMAND, self._on)

    def _on(self, cmd: UserCommand) -> None:
        with self._lock:
            self.items.append((time.monotonic(), cmd))

    def since(self, t: float) -> list[tuple[float, UserCommand]]:
        with self._lock:
            return [item for item in self.items if item[0] >= t]


def rate_of(items: list[tuple[float, UserCommand]]) -> float:
    return (len(items) - 1) / (items[-1][0] - items[0][0])


@pytest.mark.parametrize("rate", [50.0, 20.0])
def test_gamepad_commands_arrive_at_the_configured_rate_with_active_for_idle_and_moving_input(make_node, rate):
    input_node, probe = make_node("input"), make_node("probe")
    inbox = Inbox(probe)
    bus = FakeBus()
    source = GamepadSource(load_mapping("dualshock4"), bus.opener)
    stop = threading.Event()
    thread = threading.Thread(target=publish_live, args=(input_node, source, rate, stop), daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: inbox.items, 5.0)
        t_idle = time.monotonic()
        time.sleep(1.0)
        idle = inbox.since(t_idle)
        bus.pending = axis(ecodes.ABS_Y, 0)  # left stick full forward
        t_move = time.monotonic() + 0.1  # skip the tick that may straddle the change
        time.sleep(1.1)
        moving = inbox.since(t_move)
        bus.pending = axis(ecodes.ABS_Y, 128)
        t_rest = time.monotonic() + 0.1
        time.sleep(0.6)
        rest = inbox.since(t_rest)
    finally:
        stop.set()
        thread.join(2.0)
        source.close()
    assert not thread.is_alive()
    assert rate_of(idle) == pytest.approx(rate, rel=0.1) and rate_of(moving) == pytest.approx(rate, rel=0.1)
    assert all(not c.active and c.twist == (0.0,) * 6 for _, c in idle)
    assert all(c.active and c.twist[0] == pytest.approx(0.10) for _, c in moving)
    assert all(not c.active for _, c in rest)
    assert all(c.source == "gamepad" and c.state_seq == 0 for _, c in idle + moving)
    seqs = [c.seq for _, c in inbox.since(0.0)]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_simulated_operator_answers_every_state_and_follows_trial_events(make_node):
    scene = load_scene()
    input_node, rig = make_node("input"), make_node("rig")
    operator = SimulatedOperator(scene, seed=3)
    OperatorNode(input_node, operator)
    inbox = Inbox(rig)
    states, trials = rig.publisher(Topic.ROBOT_STATE), rig.publisher(Topic.TRIAL_EVENT)
    answers: dict[int, UserCommand] = {}

    def lockstep(ticks: int, start: int, trial_id: int = 0) -> None:
        for k in range(start, start + ticks):
            sent = states.put(
                RobotState(stamp_ns=k * 10_000_000, tick=k, gripper_pose=scene.start_pose, trial_id=trial_id)
            )
            assert wait_for(lambda: any(c.state_seq == sent.seq for _, c in inbox.since(0.0)), 2.0), k
            answers[sent.seq] = next(c for _, c in inbox.since(0.0) if c.state_seq == sent.seq)

    # The first states may race the subscription: retry until one is answered.
    assert wait_for(lambda: states.put(RobotState(stamp_ns=10_000_000, tick=1)) and inbox.items, 5.0, 0.05)
    lockstep(20, 2)
    assert not any(c.active for c in answers.values())  # no instruction yet
    trials.put(TrialEvent(kind="trial_start", object="C", condition="goal", trial_id=1))
    assert wait_for(lambda: operator._pending is not None, 2.0)  # instructed for trial 1's first state
    lockstep(2, 22)  # the simulator not yet reset into trial 1: the operator stays idle
    assert operator.object is None and not any(c.active for c in answers.values())
    lockstep(58, 24, trial_id=1)  # the reset into trial 1: the attempt begins at its first state
    assert operator.object == "C"
    ordered = [answers[s] for s in sorted(answers)]
    assert all(c.stamp_ns == (i + 2) * 10_000_000 for i, c in enumerate(ordered))
    assert any(c.active for c in ordered[22:]) and ordered[-1].source == "simulated"
    first_active = next(i for i, c in enumerate(ordered) if c.active)
    assert first_active >= 22 + 20  # 0.2 s reaction delay at 10 ms per state, from the reset
    trials.put(TrialEvent(kind="trial_end", object="C", trial_id=1, success=False))
    assert wait_for(lambda: operator.object is None, 2.0)
    answers.clear()
    lockstep(10, 82, trial_id=1)
    assert not any(c.active for c in answers.values())


def test_replay_publishes_each_record_once_at_its_recorded_spacing(make_node):
    input_node, probe = make_node("input"), make_node("probe")
    inbox = Inbox(probe)
    warm = input_node.publisher(Topic.USER_COMMAND)
    assert wait_for(lambda: warm.put(UserCommand(source="warmup")) and inbox.items, 5.0, 0.05)
    records = [
        UserCommand(
            stamp_ns=10**12 + i * 30_000_000,
            twist=(0.0, 0.001 * i, 0, 0, 0, 0),
            active=True,
            gripper="close" if i == 5 else "none",
        )
        for i in range(20)
    ]
    stop = threading.Event()
    t0 = time.monotonic()
    n = publish_replay(input_node, ReplaySource(records), stop)
    assert n == 20
    assert wait_for(lambda: len([c for _, c in inbox.since(t0) if c.source == "replay"]) == 21, 2.0)
    got = [(t, c) for t, c in inbox.since(t0) if c.source == "replay"]
    assert [c.twist[1] for _, c in got[:20]] == pytest.approx([0.001 * i for i in range(20)])
    assert [c.gripper for _, c in got].count("close") == 1
    gaps = [b[0] - a[0] for a, b in zip(got[:19], got[1:20])]
    assert statistics.median(gaps) == pytest.approx(0.030, abs=0.004)
    assert not got[-1][1].active  # the operator lets go at the end


def test_simulated_operator_node_applies_every_hologram_scene_to_its_headset_view(make_node):
    scene = load_scene()
    operator = SimulatedOperator(scene, seed=1)
    input_node, viz = make_node("input"), make_node("viz")
    wired = OperatorNode(input_node, operator)
    pub = viz.publisher(Topic.HOLOGRAMS)
    b = next(o for o in scene.objects if o.id == "B")
    sphere = Hologram(ns="goal", id=0, kind="sphere", pose=b.pose, scale=(0.2, 0.2, 0.2), text="B")
    ghosts = [Hologram(ns="ghosts", id=i, kind="gripper", pose=k.pose) for i, k in enumerate(b.grasps[0].keypoints)]
    assert wait_for(lambda: pub.put(HologramScene(items=[sphere])) and wired.holograms, 5.0, 0.05)
    pub.put(HologramScene(items=ghosts))
    pub.put(HologramScene(items=[Hologram(ns="ghosts", id=0, action="delete")]))  # changes apply in order
    expect = [k.pose for k in b.grasps[0].keypoints][1:]
    assert wait_for(lambda: operator.view.ghosts() == expect, 2.0)
    assert operator.view.sphere_object({o.id: o.pose for o in scene.objects}) == "B"
    pub.put(HologramScene(items=[Hologram(ns=ns, id=0, action="deleteall") for ns in ("goal", "ghosts")]))  # a keyframe
    assert wait_for(lambda: operator.view.empty, 2.0)


def test_simulated_node_process_records_its_answers_and_exits_0_on_sigterm(rig, make_node, tmp_path):
    port = free_port()
    record = tmp_path / "operator.ucmd"
    with spawned(
        "services.input",
        "--source",
        "simulated",
        "--seed",
        "1",
        "--rig",
        rig,
        "--listen",
        f"tcp/127.0.0.1:{port}",
        "--record",
        str(record),
    ) as proc:
        with Node("probe", SessionOptions(rig=rig, connect=(f"tcp/127.0.0.1:{port}",))) as probe:
            alive = probe.watch_alive()
            assert wait_for(lambda: "input" in alive, 10.0), proc.stderr.read1().decode() if proc.poll() else ""
            inbox = Inbox(probe)
            states = probe.publisher(Topic.ROBOT_STATE)
            assert wait_for(lambda: states.put(RobotState(stamp_ns=10_000_000)) and inbox.items, 5.0, 0.05)
            for k in range(2, 12):
                sent = states.put(RobotState(stamp_ns=k * 10_000_000, gripper_pose=Pose((0.55, 0.0, 1.0))))
                assert wait_for(lambda: any(c.state_seq == sent.seq for _, c in inbox.since(0.0)), 2.0)
        t = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(2.0) == 0
        assert time.monotonic() - t < 2.0
    recorded = list(read_recording(record))
    assert len(recorded) >= 10 and all(c.source == "simulated" for c in recorded)
    assert [c.stamp_ns for c in recorded[-10:]] == [k * 10_000_000 for k in range(2, 12)]


def test_gamepad_node_process_without_a_device_stays_up_inactive_and_exits_0_on_sigterm(rig):
    with spawned(
        "services.input", "--source", "gamepad", "--rig", rig, "--listen", f"tcp/127.0.0.1:{free_port()}"
    ) as proc:
        time.sleep(1.5)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(2.0) == 0
        assert b"no gamepad found" in proc.stderr.read()


def test_bad_configuration_exits_2_naming_the_field(rig):
    with spawned("services.input", "--source", "simulated", "--beta", "-1", "--rig", rig) as proc:
        assert proc.wait(10.0) == 2
        assert b"beta" in proc.stderr.read()


def test_with_population_each_trial_draws_its_participant_from_the_seed_its_trial_start_names(make_node):
    from services.input import population
    from services.input.simulated import attempt_seed

    study = make_node("study")
    node = make_node("input", announce=False)
    op = OperatorNode(node, SimulatedOperator(load_scene(), seed=0), population=True)
    trials, states = study.publisher(Topic.TRIAL_EVENT), study.publisher(Topic.ROBOT_STATE)
    assert trials.wait_matched() and states.wait_matched()
    event = TrialEvent(kind="trial_start", trial_id=4, round=2, object="B", condition="goal", attempt=1, seed=1234)
    trials.put(event)
    assert wait_for(lambda: op.operator._pending is not None)
    assert op.operator.config != population.draw(1234)  # not before the trial's first state
    states.put(RobotState(trial_id=4, tick=9, stamp_ns=90_000_000, gripper_pose=load_scene().start_pose))
    assert wait_for(lambda: op.answered == 1)
    assert op.operator.config == population.draw(1234) and op.operator.object == "B"
    # The attempt's randomness is its own seed's: the same grasp as a fresh operator with that seed picks.
    fresh = SimulatedOperator(load_scene(), population.draw(1234), seed=attempt_seed(1234, 2, "B", 1))
    fresh.instruct("B", "goal")
    assert op.operator.grasp == fresh.grasp


def test_lockstep_operator_answers_a_state_once_it_sees_the_holograms_of_the_plan_before_it(make_node):
    """A lockstep operator in a trial that shows something, with a viz bridge on the rig: state k
    waits for the bridge's HologramScene of the plan for state k - 1 (its state_seq), whichever
    arrives first; a tick robot_sim publishes again (a stalled loop) is answered at once."""
    scene = load_scene()
    input_node, rig = make_node("input", announce=False), make_node("study")
    make_node("viz_bridge")  # its token: a bridge is on the rig
    wired = OperatorNode(input_node, SimulatedOperator(scene, seed=3), lockstep=True)
    inbox = Inbox(rig)
    states, trials = rig.publisher(Topic.ROBOT_STATE), rig.publisher(Topic.TRIAL_EVENT)
    holograms = rig.publisher(Topic.HOLOGRAMS)
    assert states.wait_matched() and trials.wait_matched() and holograms.wait_matched()
    assert wait_for(lambda: "viz_bridge" in wired.alive)
    trials.put(TrialEvent(kind="trial_start", object="B", condition="goal", trial_id=2, seed=5))
    assert wait_for(lambda: wired.operator.pending_trial == 2)

    def state(tick: int) -> RobotState:
        return states.put(RobotState(tick=tick, stamp_ns=tick * 10_000_000, trial_id=2, gripper_pose=scene.start_pose))

    def answered(s: RobotState, timeout: float = 2.0) -> bool:
        return wait_for(lambda: any(c.state_seq == s.seq for _, c in inbox.since(0.0)), timeout)

    first = state(10)
    assert answered(first)  # the trial's first state: nothing to wait for
    second = state(11)
    assert not answered(second, 0.5)  # waits for the holograms of the plan for the first state
    holograms.put(HologramScene(condition="goal", trial_id=2, state_seq=first.seq))
    assert answered(second)
    third = state(12)
    assert not answered(third, 0.5)
    again = state(12)  # robot_sim asks again for tick 12: answered without the holograms
    assert answered(again) and not answered(third, 0.0)
