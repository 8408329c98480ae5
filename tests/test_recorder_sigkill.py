"""A recorder SIGKILLed mid-trial leaves a file that opens and holds every message of every
trial it saw end (issue 11: flushed at every trial boundary), and the trials table from it
lists exactly those trials.

The test drives the rig's messages itself (trial events, states, commands, beliefs, grasp
events from one session, so they reach the recorder in the order sent) and gives the recorder
a 60 s --flush-s, so only the trial boundaries flush during the test. All its publishers block
rather than drop when the link is busy (``Node.publisher(block=True)``; the rig's streams drop,
which on a loaded 2-core machine loses a sample now and then at 1 kHz): this test is about what
the recorder keeps of what it received, not about zenoh's delivery.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common import messages as m
from common.keys import Topic
from common.measures import TrialLog
from rig.launcher import ROOT
from services.recorder.measures import recorded_trials
from services.recorder.read import SegmentInfo, messages
from tests.conftest import spawned, wait_for

GOALS = ["A", "B", "C", "D"]


class Driver:
    """Publishes a lockstep-like stream of one trial after another, and what the orchestrator
    would have measured from it (TrialLog fed in the order sent)."""

    def __init__(self, node) -> None:
        self.pubs = {
            t: node.publisher(t, block=True)
            for t in (Topic.TRIAL_EVENT, Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.BELIEF, Topic.GRASP_EVENT)
        }
        self.sent: dict[Topic, list[m.Message]] = {t: [] for t in self.pubs}
        self.trial_id = 0
        self.clock_ns = 1_000_000_000
        self.expected = []

    def put(self, topic: Topic, msg: m.Message) -> m.Message:
        sent = self.pubs[topic].put(msg)
        self.sent[topic].append(sent)
        return sent

    def start(self, obj: str, alpha: float) -> None:
        self.trial_id += 1
        self.put(
            Topic.TRIAL_EVENT,
            m.TrialEvent(
                kind="trial_start", trial_id=self.trial_id, object=obj, alpha=alpha, condition="goal", round=1
            ),
        )
        self.log = TrialLog(obj, alpha)
        self.obj = obj

    def ticks(self, n: int, grasp_at_end: bool = False) -> None:
        for i in range(n):
            self.clock_ns += 10_000_000
            state = self.put(Topic.ROBOT_STATE, m.RobotState(trial_id=self.trial_id, stamp_ns=self.clock_ns))
            self.log.on_state(state)
            if grasp_at_end and i == n - 1:
                event = self.put(
                    Topic.GRASP_EVENT,
                    m.GraspEvent(
                        outcome="success", object=self.obj, grasp="top", trial_id=self.trial_id, stamp_ns=self.clock_ns
                    ),
                )
                self.log.on_grasp(event)
            active = 5 <= i < n - 3
            cmd = self.put(
                Topic.USER_COMMAND,
                m.UserCommand(
                    twist=(0.1 if (i // 7) % 2 else 0.0, 0.0 if (i // 7) % 2 else 0.1, 0.0, 0.0, 0.0, 0.0)
                    if active
                    else m.ZERO_TWIST,
                    active=active,
                    gripper="close" if i == n - 2 else "none",
                    state_seq=state.seq,
                    stamp_ns=state.stamp_ns,
                    source="simulated",
                ),
            )
            self.log.on_user(cmd)
            goal = self.obj if i > n // 2 else None
            belief = self.put(
                Topic.BELIEF,
                m.Belief(
                    grasp_ids=[f"{g}/top" for g in GOALS],
                    grasp_probabilities=[0.25] * 4,
                    goal_ids=GOALS,
                    goal_probabilities=[0.25] * 4,
                    most_likely_goal=goal or "A",
                    inferred_goal=goal,
                    state_seq=state.seq,
                    trial_id=self.trial_id,
                    stamp_ns=state.stamp_ns,
                ),
            )
            self.log.on_belief(belief)
            time.sleep(0.0005)

    def end(self) -> None:
        self.put(
            Topic.TRIAL_EVENT,
            m.TrialEvent(
                kind="trial_end",
                trial_id=self.trial_id,
                object=self.obj,
                alpha=self.log.alpha,
                condition="goal",
                round=1,
                success=True,
            ),
        )
        self.expected.append(self.log.measures())


def _recorded_trial_ends(path: Path) -> list[int]:
    return [e.trial_id for _, e in messages([path], ["/study/trial_event"]) if e.kind == "trial_end"]


@pytest.mark.timeout(120)
def test_a_sigkilled_recorder_keeps_every_trial_up_to_the_last_flush(rig, endpoint, make_node, tmp_path):
    study = make_node("study")
    alive = study.watch_alive()
    out = tmp_path / "rec"
    args = (
        "--rig",
        rig,
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--out",
        str(out),
        "--participant",
        "P02",
        "--flush-s",
        "60",
    )
    with spawned("services.recorder", *args) as recorder:
        line = recorder.stdout.readline().decode()
        assert line.startswith("recorder: recording "), recorder.stderr.read().decode()
        path = Path(line.split("recording ", 1)[1].strip())
        assert wait_for(lambda: "recorder" in alive, 20.0)
        drive = Driver(study)
        assert all(pub.wait_matched(10.0) for pub in drive.pubs.values())
        for n, (obj, alpha) in enumerate([("A", 0.0), ("B", 0.5), ("C", 0.99)], start=1):
            drive.start(obj, alpha)
            drive.ticks(60, grasp_at_end=True)
            drive.end()
            # the trial_end flushed: on disk while the recorder runs on (no periodic flush for 60 s)
            assert wait_for(lambda: _recorded_trial_ends(path) == list(range(1, n + 1)), 10.0, every=0.05)
        complete = {t: list(msgs) for t, msgs in drive.sent.items()}
        drive.start("D", 0.25)
        drive.ticks(30)
        time.sleep(0.3)  # received, buffered in the open chunk: lost with the kill
        recorder.send_signal(signal.SIGKILL)
        assert recorder.wait(timeout=10.0) == -signal.SIGKILL

    infos: list[SegmentInfo] = []
    got: dict[str, list] = {}
    for rec, msg in messages([path], infos=infos):
        got.setdefault(rec.topic, []).append(msg)
    assert not infos[0].complete  # no footer: the writer never finished
    assert infos[0].metadata["sc.recording"]["participant"] == "P02"
    for topic, msgs in complete.items():
        recorded = got.get("/" + topic.value, [])
        assert recorded[: len(msgs)] == msgs, topic  # every message up to the last flush, in order, intact
    events = [e for e in got["/study/trial_event"]]
    assert [(e.kind, e.trial_id) for e in events][:6] == [
        ("trial_start", 1),
        ("trial_end", 1),
        ("trial_start", 2),
        ("trial_end", 2),
        ("trial_start", 3),
        ("trial_end", 3),
    ]
    assert ("trial_start", 4) in [(e.kind, e.trial_id) for e in events]  # a TrialEvent flushes at once too

    # The measures of the finished trials, from the cut file alone, equal the orchestrator's rules.
    trials = recorded_trials([path])
    assert [t.measures for t in trials] == drive.expected
    assert [t.trial_ids for t in trials] == [(1,), (2,), (3,)]
    table = tmp_path / "trials.csv"
    out_cli = subprocess.run(
        [sys.executable, "-m", "services.recorder.tables", str(path), "--trials", str(table)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out_cli.returncode == 0, out_cli.stderr
    assert "cut" in out_cli.stderr
    rows = list(csv.DictReader(table.open()))
    assert [(r["participant"], r["condition"], r["object"], r["alpha"], r["success"], r["complete"]) for r in rows] == [
        ("P02", "goal", "A", "0.0", "true", "true"),
        ("P02", "goal", "B", "0.5", "true", "true"),
        ("P02", "goal", "C", "0.99", "true", "true"),
    ]
