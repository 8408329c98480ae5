"""``python -m services.study --console`` (what docker-compose.session.yml runs): the runner waits
for the console's "start round", runs the round, and stops on "end session", resumably. A real-time
rig of separate processes; the console is a stand-in session registered as the viz bridge."""

from __future__ import annotations

import json

import pytest

from common.keys import Topic
from common.messages import SessionStatus, TrialEvent
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from tests.stand_in_console import StandInConsole
from tests.conftest import spawned, wait_for


@pytest.mark.timeout(240)
def test_the_study_service_with_console_waits_for_the_experimenter_and_stops_on_end_session(rig, tmp_path):
    (tmp_path / "logs").mkdir()
    with RigProcesses(rig=rig, log_dir=tmp_path / "logs") as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("viz_bridge", opts) as console, Node("observer", opts) as observer:
            desk = StandInConsole(console)
            statuses: list[SessionStatus] = []
            events: list[TrialEvent] = []
            observer.subscribe(Topic.SESSION, statuses.append)
            observer.subscribe(Topic.TRIAL_EVENT, events.append)
            with spawned(
                "services.study",
                "--rig",
                rig,
                "--connect",
                procs.endpoint,
                "--listen",
                "tcp/127.0.0.1:0",
                "--participant",
                "1",
                "--objects",
                "A",
                "--survey",
                "model",
                "--console",
                "--practice",
                "0",
                "--out",
                str(tmp_path / "study"),
            ) as proc:
                last = lambda: statuses[-1] if statuses else None  # noqa: E731
                assert wait_for(
                    lambda: last() and last().waiting_for == "start_round" or proc.poll() is not None, timeout=60.0
                ), proc.stderr.read1().decode()
                assert not any(e.kind == "round_start" for e in events)  # nothing runs before the experimenter says so
                desk.press("start_round")
                assert wait_for(lambda: any(e.kind == "round_end" for e in events), timeout=90.0)
                assert wait_for(lambda: last().waiting_for == "start_round" and last().round == 1, timeout=30.0)
                desk.press("end_session")
                assert proc.wait(timeout=30.0) == 0
    lines = [json.loads(x) for x in (tmp_path / "study" / "P01.progress.jsonl").read_text().splitlines()]
    assert [(r["round"], r["object"]) for r in lines if r["kind"] == "trial"] == [(0, "A")]
    assert [r["round"] for r in lines if r["kind"] == "survey"] == [0]
