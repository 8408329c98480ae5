"""The pieces of fault handling that need no rig: a rig fault in a recording and its replay, the
orchestrator's check of Beliefs, the launcher's supervision (real processes, the light router
and arbiter) and the reconnection settings."""

from __future__ import annotations

import io
import logging
import signal
import time

import pytest

from common import codec
from common.context import FAULT, RigFault, fault_key
from common.keys import Topic, key
from common.messages import Belief, GraspEvent, ParticipantInfo, RobotState, TrialEvent
from common.scene import load_scene
from common.service import Node
from common.session import RECONNECT, SessionOptions, zenoh_config
from rig.launcher import RestartPolicy, RigProcesses
from common.validate import SceneCheck
from services.recorder.measures import TrialReplay, recorded_trials
from services.recorder.read import messages
from services.recorder.recording import Recorder
from services.recorder.tables import FAULT_COLUMNS, write_faults
from services.study.orchestrator import Orchestrator
from tests.conftest import wait_for

SCENE = load_scene()


def _start(trial_id: int, attempt: int = 0, stamp: int = 0) -> TrialEvent:
    return TrialEvent(
        kind="trial_start",
        trial_id=trial_id,
        round=1,
        object="A",
        alpha=0.5,
        attempt=attempt,
        stamp_ns=stamp or trial_id * 1000,
    )


def _run(replay: TrialReplay, trial_id: int, first_seq: int, outcome: str | None) -> int:
    """States of ``trial_id`` from ``first_seq``, ending in a grasp with ``outcome``; the next seq."""
    seq = first_seq
    for _ in range(3):
        replay.feed(RobotState(seq=seq, tick=seq, stamp_ns=seq * 10_000_000, trial_id=trial_id))
        seq += 1
    if outcome:
        replay.feed(GraspEvent(outcome=outcome, object="A", trial_id=trial_id, stamp_ns=seq * 10_000_000))
    return seq


def test_a_rig_fault_ends_the_open_trial_without_a_row_and_its_run_again_is_the_row():
    replay = TrialReplay("P01")
    replay.feed(_start(1))
    seq = _run(replay, 1, 1, "failure")  # a failed grasp in the run the rig then interrupts
    replay.feed(_start(2, attempt=1))
    seq = _run(replay, 2, seq, None)
    fault = RigFault(
        trial_ids=[1, 2],
        round=1,
        object="A",
        alpha=0.5,
        attempt=1,
        service="inference",
        reason="inference went away during trial 2",
    )
    replay.feed(fault)
    replay.feed(_start(3))  # the trial again from its start
    seq = _run(replay, 3, seq, "success")
    replay.feed(TrialEvent(kind="trial_end", trial_id=3, round=1, object="A", alpha=0.5, attempt=0, success=True))
    trials = replay.finish()
    assert [(t.trial_ids, t.measures.failures, t.measures.success) for t in trials] == [((3,), 0, True)]
    assert replay.unfinished == 0
    assert [(f.participant, f.fault.service, f.fault.trial_ids) for f in replay.faults] == [
        ("P01", "inference", [1, 2])
    ]


def test_the_recorder_records_a_rig_fault_and_the_tables_list_it(tmp_path):
    path = tmp_path / "participant-P01.mcap"
    rec = Recorder(open(path, "wb"), "r1", "P01")
    t = time.time_ns()
    samples = [
        (Topic.PARTICIPANT, ParticipantInfo(participant="P01", condition="goal", alphas=[0.0], seed=5)),
        (Topic.TRIAL_EVENT, _start(1)),
        (Topic.ROBOT_STATE, RobotState(seq=1, stamp_ns=10, trial_id=1)),
    ]
    for i, (topic, msg) in enumerate(samples):
        rec.on_sample(key("r1", topic), codec.encode(msg), t + i)
    fault = RigFault(
        trial_ids=[1],
        round=1,
        object="A",
        alpha=0.5,
        condition="goal",
        service="arbiter",
        reason="arbiter went away during trial 1",
        stamp_ns=99,
    )
    assert rec.on_sample(fault_key("r1"), codec.encode(fault), t + 10) is True  # flushed at once, like a trial event
    rec.finish()
    assert rec.undecodable == 0
    assert [m for _, m in messages([path], ["/" + FAULT])] == [fault]
    faults: list = []
    assert recorded_trials([path], faults=faults) == []
    out = io.StringIO()
    assert write_faults(out, faults) == 1
    header, row = out.getvalue().splitlines()
    assert header.split(",") == list(FAULT_COLUMNS)
    assert row == "P01,goal,1,0.5,A,1,0,arbiter,arbiter went away during trial 1"


def _belief(**kw) -> Belief:
    a = next(o for o in SCENE.objects if o.id == "A")
    base = dict(
        grasp_ids=[f"A/{a.grasps[0].id}"],
        grasp_probabilities=[1.0],
        goal_ids=["A"],
        goal_probabilities=[1.0],
        most_likely_goal="A",
    )
    return Belief(**{**base, **kw})


@pytest.mark.parametrize(
    "kw, problem",
    [
        ({}, None),
        ({"grasp_probabilities": [0.5, 0.5]}, "grasp_lists_differ"),
        ({"goal_ids": ["A", "B"]}, "goal_lists_differ"),
        ({"goal_ids": ["Q"], "most_likely_goal": "Q"}, "unknown_goal"),
        ({"most_likely_goal": "B"}, "most_likely_goal_not_listed"),
        ({"inferred_goal": "B"}, "inferred_goal_not_listed"),
    ],
)
def test_the_progress_displays_check_names_what_a_belief_gets_wrong(kw, problem):
    # The progress display checks beliefs as the arbiter and the viz bridge do (common.validate).
    assert SceneCheck(SCENE).belief(_belief(**kw)) == problem


def test_the_progress_display_counts_and_ignores_foreign_beliefs(make_node, caplog):
    study, foreign = make_node("study"), make_node("intruder")
    progress: list = []
    orch = Orchestrator(study, SCENE, on_progress=progress.append)
    pub = foreign.publisher(Topic.BELIEF, block=True)  # none dropped on the way: each must be counted
    assert pub.wait_matched()
    with caplog.at_level(logging.WARNING):
        for _ in range(75):  # the probe of issue 13: 75 mismatched Beliefs
            pub.put(_belief(goal_ids=["A", "B"], goal_probabilities=[1.0]))
        pub.put(_belief(goal_ids=["Z"], goal_probabilities=[1.0], most_likely_goal="Z"))
        # Unequal lists do not decode (the wire's rejection, counted as dropped); the unknown goal
        # decodes and is the display's to refuse. Every one is counted once.
        key = study.key(Topic.BELIEF)
        assert wait_for(lambda: study.drops[key] == 75 and study.counters["rejected_belief"] == 1, 10)
        pub.put(_belief(trial_id=0))  # a valid one is taken
        assert wait_for(lambda: orch._belief is not None, 10)
    assert not [r for r in caplog.records if r.exc_info]  # no traceback
    warnings = [r for r in caplog.records if "ignored a belief that does not fit the scene" in r.getMessage()]
    assert 1 <= len(warnings) <= 2  # rate-limited


def test_the_launcher_restarts_a_killed_service_bounded_and_leaves_a_clean_exit_alone(rig, tmp_path):
    policy = RestartPolicy(max_restarts=2, first_backoff_s=0.2, max_backoff_s=0.2)
    with RigProcesses(rig=rig, router=True, services=("arbiter",), restart=policy, log_dir=tmp_path) as procs:
        for n in (1, 2):
            pid = procs.pid("arbiter")
            procs.procs["arbiter"].send_signal(signal.SIGKILL)
            assert wait_for(lambda: len(procs.restarts) == n, 15), procs.tail("arbiter")
            r = procs.restarts[-1]
            assert (r.service, r.exit_code, r.backoff_s) == ("arbiter", -9, policy.backoff_s(n)) and r.pid != pid
            assert procs.pid("arbiter") == r.pid and procs.procs["arbiter"].poll() is None
        assert procs.tail("arbiter", 500).count("--- rig: exited with -9; restarted by the launcher ---") == 2
        procs.procs["arbiter"].send_signal(signal.SIGKILL)  # a third death: past max_restarts
        assert wait_for(lambda: procs.given_up == ["arbiter"], 15)
        time.sleep(0.5)
        assert len(procs.restarts) == 2 and procs.dead() == ["arbiter"]
    procs.finish(failed=False)
    assert procs.log_dir.exists()  # a run with restarts keeps its logs
    with (
        RigProcesses(rig=rig + "b", router=True, services=("arbiter",)) as clean,
        Node("watch", SessionOptions(rig=rig + "b", connect=(clean.endpoint,))) as node,
    ):
        alive = node.watch_alive()
        assert wait_for(lambda: "arbiter" in alive, 30)  # its signal handlers are installed
        clean.procs["arbiter"].send_signal(signal.SIGTERM)  # exits 0: stopped on purpose, not restarted
        assert clean.procs["arbiter"].wait(10) == 0
        time.sleep(0.5)
        assert clean.restarts == [] and clean.dead() == ["arbiter"]


def test_policy_backoff_and_reconnect_settings():
    p = RestartPolicy()
    assert [p.backoff_s(n) for n in range(1, 6)] == [0.0, 0.5, 1.0, 2.0, 4.0]
    with pytest.raises(ValueError):
        RestartPolicy(first_backoff_s=5.0, max_backoff_s=1.0)
    conf = zenoh_config(SessionOptions(connect=("tcp/127.0.0.1:1",)))
    import json

    assert json.loads(conf.get_json("connect/retry")) == RECONNECT
    assert RECONNECT["period_max_ms"] <= 500  # reconnection within 1 s of the peer listening again


def test_a_service_gone_between_trials_is_waited_for_and_recorded_as_a_rig_fault(make_node, stand_in_rig):
    """Before a survey's answers go out (StudySession): the arbiter went away between trials; the
    orchestrator waits until it is back and the simulator ticks, and records a RigFault with no
    trial ids (nothing was interrupted)."""
    import threading

    study = make_node("study")
    arbiter = stand_in_rig["arbiter"]
    orch = Orchestrator(study, SCENE)
    heard: list[RigFault] = []
    study.session.declare_subscriber(
        fault_key(study.rig), lambda s: heard.append(codec.decode(s.payload.to_bytes(), RigFault))
    )
    orch.wait_ready(20)
    assert orch.ensure_whole(threading.Event()) and orch.faults == []
    arbiter.close()
    assert wait_for(lambda: "arbiter" not in orch.alive, 10)
    threading.Timer(0.5, lambda: make_node("arbiter")).start()
    t0 = time.monotonic()
    assert orch.ensure_whole(threading.Event(), "before the survey's answers")
    assert time.monotonic() - t0 >= 0.4 and "arbiter" in orch.alive
    assert [(f.service, f.trial_ids) for f in orch.faults] == [("arbiter", [])]
    assert wait_for(lambda: [f.service for f in heard] == ["arbiter"], 10)
