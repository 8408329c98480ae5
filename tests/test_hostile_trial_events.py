"""Trial events are checked against the running study before a service acts on them (issue 13):
a stray round_end, an end of another trial, an unknown object or a stranger's event is counted
and ignored with a rate-limited warning, never a traceback, and the trial goes on."""

from __future__ import annotations

import logging

from common.keys import Topic, key
from common.messages import RobotState, TrialAck, TrialEvent
from common.scene import load_scene
from common.trials import TrialFollower
from services.input.node import OperatorNode
from services.input.simulated import SimulatedOperator
from tests.conftest import wait_for

SCENE = load_scene()
#: ``{"kind": "round_end"}`` as MessagePack, untagged: the issue's probe.
UNTAGGED_ROUND_END = b"\x81\xa4kind\xa9round_end"


def _operator_rig(make_node):
    study = make_node("study")
    operator = SimulatedOperator(SCENE, seed=1)
    wired = OperatorNode(make_node("input", announce=False), operator)
    acks: list[TrialAck] = []
    study.subscribe(Topic.TRIAL_ACK, acks.append)
    events = study.publisher(Topic.TRIAL_EVENT)
    assert events.wait_matched()
    return study, wired, operator, events, acks


def test_a_stray_round_end_does_not_stop_the_operator_mid_trial(make_node, caplog):
    study, wired, operator, events, acks = _operator_rig(make_node)
    node = wired.trials.node
    events.put(TrialEvent(kind="trial_start", trial_id=4, object="B", round=1, stamp_ns=1))
    assert wait_for(lambda: len(acks) == 1) and operator.pending_trial == 4 and operator.instructed == "B"
    operator_states = make_node("robot_sim").publisher(Topic.ROBOT_STATE)
    assert operator_states.wait_matched()
    operator_states.put(RobotState(gripper_pose=SCENE.start_pose, trial_id=4, stamp_ns=10_000_000))  # the reset into it
    assert wait_for(lambda: wired.answered == 1) and operator.phase == "reaching" and operator.object == "B"
    stranger = make_node("stranger")
    assert wait_for(lambda: node.senders.registered("study"))  # the study's session is known
    stray = stranger.publisher(Topic.TRIAL_EVENT)
    assert stray.wait_matched()
    stranger.session.put(key(stranger.rig, Topic.TRIAL_EVENT), UNTAGGED_ROUND_END)  # raw, no sender
    stray.put(TrialEvent(kind="trial_end", trial_id=4))  # a typed one, not the study
    assert wait_for(lambda: node.counters["foreign_trial_event"] == 2), node.counters
    # From the study's own session, but not what a running study sends:
    events.put(TrialEvent(kind="round_end", round=1))  # mid-trial
    events.put(TrialEvent(kind="trial_end", trial_id=3))  # another trial
    events.put(TrialEvent(kind="skip", trial_id=0))
    assert wait_for(lambda: node.counters["rejected_trial_event"] == 3)
    assert node.counters["rejected_trial_event_round_end_during_trial"] == 1
    assert node.counters["rejected_trial_event_not_the_trial_in_force"] == 2
    assert operator.phase == "reaching" and operator.object == "B"  # the attempt goes on
    operator_states.put(RobotState(gripper_pose=SCENE.start_pose, trial_id=4, stamp_ns=20_000_000))
    assert wait_for(lambda: wired.answered == 2)
    # The real end of the trial, then the round's end, are obeyed.
    events.put(TrialEvent(kind="trial_end", trial_id=4, success=True))
    assert wait_for(lambda: operator.phase == "idle")
    events.put(TrialEvent(kind="round_end", round=1))
    events.put(TrialEvent(kind="round_start", round=2, alpha=0.5))
    events.put(TrialEvent(kind="trial_start", trial_id=5, object="C", round=2, stamp_ns=2))
    assert wait_for(lambda: operator.instructed == "C" and operator.pending_trial == 5 and len(acks) == 2)
    assert node.counters["rejected_trial_event"] == 3
    assert not [r for r in caplog.records if r.exc_info]


def test_a_trial_start_naming_an_unknown_object_is_refused_with_one_warning_not_a_traceback(make_node, caplog):
    caplog.set_level(logging.WARNING)
    study, wired, operator, events, acks = _operator_rig(make_node)
    node = wired.trials.node
    for i in range(200):  # an orchestrator repeating it, or a flood of them
        # within the wire bound (64): the check is the study's
        events.put(TrialEvent(kind="trial_start", trial_id=9, object="Z" * 60, stamp_ns=100 + i))
    assert wait_for(lambda: node.counters["rejected_trial_event_unknown_object"] == 200, 10.0)
    assert acks == [] and operator.phase == "idle"  # not acknowledged: not instructed
    warnings = [r for r in caplog.records if r.name == "sc.input" and "ignored trial event" in r.getMessage()]
    assert len(warnings) == 1 and len(warnings[0].getMessage()) < 500
    assert not [r for r in caplog.records if r.exc_info]
    events.put(TrialEvent(kind="trial_start", trial_id=10, object="A", stamp_ns=1000))
    assert wait_for(lambda: len(acks) == 1 and operator.instructed == "A")


def test_a_start_the_service_cannot_act_on_is_counted_not_raised(make_node, caplog):
    service, study = make_node("inference"), make_node("study")

    def refuse(event: TrialEvent) -> None:
        raise ValueError(f"object_id: {event.object!r} cannot be instructed")

    follower = TrialFollower(service, refuse)
    acks: list[TrialAck] = []
    study.subscribe(Topic.TRIAL_ACK, acks.append)
    events = study.publisher(Topic.TRIAL_EVENT)
    assert events.wait_matched()
    for i in range(20):
        events.put(TrialEvent(kind="trial_start", trial_id=1, object="A", stamp_ns=7))
    assert wait_for(lambda: service.counters["rejected_trial_event_refused"] == 20)
    assert acks == [] and follower.current is None and not [r for r in caplog.records if r.exc_info]


def test_without_a_study_on_the_rig_any_sender_is_followed(make_node):
    """Tests and tools that drive a service by hand (no study registered) are obeyed as before."""
    service, driver = make_node("arbiter"), make_node("driver")
    started: list[int] = []
    TrialFollower(service, lambda e: started.append(e.trial_id), objects=["A"])
    events = driver.publisher(Topic.TRIAL_EVENT)
    assert events.wait_matched()
    events.put(TrialEvent(kind="trial_start", trial_id=2, object="A"))
    assert wait_for(lambda: started == [2]) and service.counters["foreign_trial_event"] == 0


def test_a_round_start_mid_trial_is_a_restarted_study_and_is_taken(make_node):
    """services.study resuming after a crash mid-trial starts with the round's round_start: the
    interrupted trial is over, its alpha is the round's."""
    service, study = make_node("arbiter"), make_node("study")
    others: list[str] = []
    follower = TrialFollower(service, lambda e: None, lambda e: others.append(e.kind), objects=["A"])
    events = study.publisher(Topic.TRIAL_EVENT)
    assert events.wait_matched()
    events.put(TrialEvent(kind="trial_start", trial_id=1, object="A", stamp_ns=5))
    assert wait_for(lambda: follower.running)
    events.put(TrialEvent(kind="round_start", round=2, alpha=0.25))
    assert wait_for(lambda: others == ["round_start"]) and not follower.running
    events.put(TrialEvent(kind="round_end", round=2))  # no trial runs now: taken
    assert wait_for(lambda: others == ["round_start", "round_end"]) and service.counters["rejected_trial_event"] == 0
