"""A participant's session on a real lockstep rig (separate processes): the protocol in order, the
skip after four failures, the surveys published, and resume after the runner is killed."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from common.keys import Topic
from common.messages import ParticipantInfo, SurveyResponse, TrialEvent
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from services.study.orchestrator import Orchestrator
from services.study.protocol import plan_participant
from services.study.session import StudySession
from tests.conftest import spawned, wait_for


@pytest.fixture(scope="module")
def lockstep_rig():
    rig = f"study{os.getpid()}"
    with RigProcesses(rig=rig, lockstep=True, extra={"input": ["--seed", "2"]}) as procs:
        yield procs
    assert all(code == 0 for code in procs.exit_codes.values())


def _lines(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")] if path.exists() else []


@pytest.mark.timeout(300)
def test_a_session_runs_the_rounds_in_order_skips_after_four_failures_and_publishes_surveys(lockstep_rig, tmp_path):
    procs = lockstep_rig
    opts = SessionOptions(rig=procs.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
    plan = plan_participant(4, 1, objects=("A",))
    with Node("study", opts) as node, Node("observer", opts) as observer:
        events: list[TrialEvent] = []
        surveys: list[SurveyResponse] = []
        infos: list[ParticipantInfo] = []
        observer.subscribe(Topic.TRIAL_EVENT, events.append)
        observer.subscribe(Topic.SURVEY, surveys.append)
        observer.subscribe(Topic.PARTICIPANT, infos.append)
        observer.announce()
        # 0.3 s of sim time per attempt: no grasp can be made, so every object ends skipped.
        orch = Orchestrator(node, load_scene(), max_attempt_s=0.3)
        orch.wait_ready(60.0)
        assert node.publisher(Topic.PARTICIPANT).wait_matched()  # the observer hears the announcement
        session = StudySession(node, orch, plan, tmp_path)
        assert session.run() is True
        rows = [r for r in _lines(tmp_path / f"{plan.participant}.progress.jsonl") if r["kind"] == "trial"]
        assert [r["round"] for r in rows] == [0, 1, 2, 3]
        assert [r["measures"]["alpha"] for r in rows] == plan.alphas and plan.alphas[0] == 0.0
        assert all(not r["measures"]["success"] and r["measures"]["failures"] == 4 for r in rows)
        starts = [e for e in events if e.kind == "trial_start"]
        assert len(starts) == 4 * 4  # four attempts per object
        assert [e.attempt for e in starts[:4]] == [0, 1, 2, 3]
        assert {e.condition for e in starts} == {plan.condition}
        assert [e.kind for e in events if e.kind in ("round_start", "round_end", "skip")][:3] == [
            "round_start",
            "skip",
            "round_end",
        ]
        assert wait_for(lambda: len(surveys) == 10 + 3 * 12)  # SUS each round; + predictability when assisted
        assert {s.item for s in surveys if s.alpha == 0.0} == {f"sus{i}" for i in range(1, 11)}
        assert all(s.simulated and s.participant == plan.participant for s in surveys)
        assert infos and infos[0].condition == plan.condition and infos[0].alphas == plan.alphas


@pytest.mark.timeout(300)
def test_a_killed_session_resumes_at_the_next_trial_with_no_duplicate_or_missing_trial(lockstep_rig, tmp_path):
    procs = lockstep_rig
    args = [
        "--rig",
        procs.rig,
        "--connect",
        procs.endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--participant",
        "3",
        "--study-seed",
        "4",
        "--objects",
        "A,B",
        "--survey",
        "model",
        "--out",
        str(tmp_path),
        "--max-attempt",
        "20",
    ]
    progress = tmp_path / "P03.progress.jsonl"
    trials = lambda: [r for r in _lines(progress) if r["kind"] == "trial"]  # noqa: E731
    with spawned("services.study", *args) as first:
        assert wait_for(lambda: len(trials()) >= 3 or first.poll() is not None, timeout=200.0), first.stderr.read1()
        first.send_signal(signal.SIGKILL)  # mid-session, most likely mid-trial
        first.wait(10)
    killed_at = len(trials())
    assert 3 <= killed_at < 8
    t0 = time.monotonic()
    with spawned("services.study", *args) as second:
        assert second.wait(250) == 0, second.stderr.read().decode()[-2000:]
        log = second.stderr.read().decode()
    assert f"resuming after {killed_at} completed trials" in log, log[-1500:]
    rows = trials()
    keys = [(r["round"], r["object"]) for r in rows]
    plan = plan_participant(4, 2, objects=("A", "B"))
    assert keys == [(r.index, o) for r, o in plan.trials()]  # every trial once, in the protocol's order
    assert sorted(r["round"] for r in _lines(progress) if r["kind"] == "survey") == [0, 1, 2, 3]
    assert time.monotonic() - t0 < 250
