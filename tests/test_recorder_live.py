"""The recorder beside a real rig (issue 11, recording): the measures computed from the MCAP
alone equal the live orchestrator's, field by field, and the tables CLI lists the trials.

A real lockstep rig (separate processes over zenoh), the recorder as its own process, four
trials run by the rig's Orchestrator. Both count UserCommands through the same
``common.measures.CommandGate`` (by what a command answers, not by when it arrives), so the measures
must be equal, every field, and so must the very commands counted: the test sees which ones the
live TrialLog counted (a TrialLog subclass that notes them, the orchestrator otherwise untouched)
and compares them with the replay's.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import services.study.orchestrator as orchestrator_module
from common import messages as m
from common.measures import TrialLog
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import ROOT, RigProcesses
from services.recorder.measures import MEASURE_TOPICS, TrialReplay
from services.recorder.read import SegmentInfo, messages
from services.recorder.segments import segments_of
from services.study.orchestrator import Orchestrator
from tests.conftest import spawned, wait_for

TRIALS = [("A", 0.0), ("B", 0.5), ("C", 0.25), ("D", 0.99)]


LOGS: list["CountingTrialLog"] = []


@dataclass
class CountingTrialLog(TrialLog):
    """The orchestrator's TrialLog, noting the seq of every UserCommand it counts."""

    counted: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        LOGS.append(self)

    def on_counted_user(self, cmd: m.UserCommand) -> None:
        self.counted.append(cmd.seq)
        super().on_counted_user(cmd)


def _trial_ends(path: Path) -> int:
    return sum(1 for _, e in messages([path], ["/study/trial_event"]) if e.kind in ("trial_end", "skip"))


@pytest.mark.timeout(300)
def test_measures_from_the_recording_equal_the_live_ones(tmp_path, monkeypatch):
    monkeypatch.setattr(orchestrator_module, "TrialLog", CountingTrialLog)
    rig = f"rec{os.getpid()}"
    out = tmp_path / "recordings"
    LOGS.clear()
    with RigProcesses(rig=rig, lockstep=True, extra={"input": ["--seed", "4"]}) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with (
            Node("study", opts) as node,
            spawned(
                "services.recorder",
                "--rig",
                rig,
                "--connect",
                procs.endpoint,
                "--listen",
                "tcp/127.0.0.1:0",
                "--out",
                str(out),
                "--participant",
                "P01",
            ) as recorder,
        ):
            line = recorder.stdout.readline().decode()
            assert line.startswith("recorder: recording "), recorder.stderr.read().decode()
            path = Path(line.split("recording ", 1)[1].strip())
            assert path == out / "participant-P01.mcap"
            orch = Orchestrator(node, load_scene(), condition="goal+trajectory", max_attempt_s=60.0)
            orch.wait_ready(60.0)
            assert wait_for(lambda: "recorder" in orch.alive, 20.0)
            # The recorder hears the rig once robot states reach its file (flushed every second).
            assert wait_for(lambda: any(True for _ in messages([path], ["/robot/state"])), 20.0, every=0.2)
            live = [orch.run_trial(obj, alpha) for obj, alpha in TRIALS]
            # Flushed at each trial boundary: the last trial_end is on disk as soon as it is received.
            assert wait_for(lambda: _trial_ends(path) == len(TRIALS), 10.0, every=0.1)
            recorder.send_signal(signal.SIGTERM)
            assert recorder.wait(timeout=15.0) == 0, recorder.stderr.read().decode()
    assert procs.exit_codes and all(code == 0 for code in procs.exit_codes.values())

    paths = segments_of(out, "P01")
    assert paths == [path]
    infos: list[SegmentInfo] = []
    replay = TrialReplay(trace=True)
    replay.participant = "P01"
    for _, msg in messages(paths, MEASURE_TOPICS, infos):
        replay.feed(msg)
    recorded = replay.finish()
    assert infos[0].complete and infos[0].error is None
    assert [t.measures.object for t in recorded] == [obj for obj, _ in TRIALS] and all(t.complete for t in recorded)
    assert [(t.participant, t.condition, t.round) for t in recorded] == [("P01", "goal+trajectory", 0)] * len(TRIALS)
    assert len(LOGS) == len(TRIALS)
    for live_m, rec, log in zip(live, recorded, LOGS):
        replay_counted = [seq for tid, seq in replay.fed if tid in rec.trial_ids]
        assert replay_counted == log.counted, (
            f"{live_m.object}: live counted {sorted(set(log.counted) - set(replay_counted))} more, "
            f"{sorted(set(replay_counted) - set(log.counted))} fewer than the replay"
        )
        assert rec.measures == live_m  # every field
        print(
            f"{live_m.object}: attempts {len(rec.trial_ids)}, ticks {live_m.input_ticks}, "
            f"effort {live_m.completion_effort}, equal"
        )

    # The tables from the recording alone.
    trials_csv = tmp_path / "trials.csv"
    out_cli = subprocess.run(
        [sys.executable, "-m", "services.recorder.tables", str(out), "--trials", str(trials_csv)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out_cli.returncode == 0, out_cli.stderr
    rows = list(csv.DictReader(trials_csv.open()))
    assert [(r["participant"], r["condition"], r["round"], r["alpha"], r["object"]) for r in rows] == [
        ("P01", "goal+trajectory", "0", str(alpha), obj) for obj, alpha in TRIALS
    ]
    assert [r["success"] for r in rows] == ["true" if t.measures.success else "false" for t in recorded]
    for row, rec in zip(rows, recorded):
        assert row["input_ticks"] == str(rec.measures.input_ticks)
        assert row["completion_effort"] == str(rec.measures.completion_effort)
        assert row["time_to_grasp_s"] == str(rec.measures.time_to_grasp_s)
    for column in (
        "participant",
        "condition",
        "round",
        "alpha",
        "object",
        "success",
        "failures",
        "completion_effort",
        "acceptance_pct",
        "time_to_grasp_s",
        "mode_switches",
        "time_to_correct_goal_s",
    ):
        assert column in rows[0]
