"""The recorder beside a real rig (issue 11, recording): the measures computed from the MCAP
alone equal the live orchestrator's, field by field, and the tables CLI lists the trials.

A real lockstep rig (separate processes over zenoh), the recorder as its own process, two
trials run by the rig's Orchestrator. The orchestrator counts a UserCommand by when it arrives;
the replay by what it answers (services/recorder/measures.py). Where the orchestrator's arrival
order was not the causal one, at an attempt's first state or at the success, the live count
includes or misses that one boundary command: the test sees which commands the live TrialLog
counted (a TrialLog subclass that notes them, the orchestrator otherwise untouched) and requires
every difference to be exactly such a boundary command, accounted tick for tick.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import rig.orchestrator as orchestrator_module
from common import messages as m
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import ROOT, RigProcesses
from rig.measures import TrialLog, TrialMeasures
from rig.orchestrator import Orchestrator
from services.recorder.measures import MEASURE_TOPICS, TrialReplay
from services.recorder.read import SegmentInfo, messages
from services.recorder.segments import segments_of
from tests.conftest import spawned, wait_for

TICK_FIELDS = {"input_ticks", "active_ticks", "acceptance_pct"}


LOGS: list["CountingTrialLog"] = []


@dataclass
class CountingTrialLog(TrialLog):
    """The orchestrator's TrialLog, noting the seq of every UserCommand it counts."""

    counted: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        LOGS.append(self)

    def on_user(self, cmd: m.UserCommand) -> None:
        if self.start_ns is not None and self.success_ns is None:
            self.counted.append(cmd.seq)
        super().on_user(cmd)


def _trial_ends(path: Path) -> int:
    return sum(1 for _, e in messages([path], ["/study/trial_event"]) if e.kind in ("trial_end", "skip"))


def _boundaries(paths: list[Path], trial_ids: tuple[int, ...]) -> tuple[dict[int, m.UserCommand], set[int], int | None]:
    """The recording's UserCommands by seq; the seqs of each attempt's first state and of the
    state before it; the stamp of the success grasp (that of the state it happened in)."""
    cmds: dict[int, m.UserCommand] = {}
    started: set[int] = set()
    at_start: set[int] = set()
    success: int | None = None
    for _, msg in messages(paths, ["/robot/state", "/input/user_command", "/robot/grasp_event"]):
        if isinstance(msg, m.UserCommand):
            cmds[msg.seq] = msg
        elif isinstance(msg, m.RobotState) and msg.trial_id in trial_ids and msg.trial_id not in started:
            started.add(msg.trial_id)
            at_start |= {msg.seq, msg.seq - 1}
        elif isinstance(msg, m.GraspEvent) and msg.trial_id in trial_ids and msg.outcome == "success":
            success = msg.stamp_ns
    return cmds, at_start, success


def _expected_from_recording(rec: TrialMeasures, extra: list[m.UserCommand], missing: list[m.UserCommand]) -> TrialMeasures:
    """The recorded measures with the boundary commands the live orchestrator counted (``extra``)
    or did not (``missing``) accounted for: one input tick each (each must be inactive, no press)."""
    for cmd in extra + missing:
        assert not cmd.active and cmd.gripper == "none", f"boundary command {cmd} is an action, not just a tick"
    ticks = rec.input_ticks + len(extra) - len(missing)
    acceptance = round(100.0 * (1.0 - rec.active_ticks / ticks), 2) if ticks else 0.0
    return dataclasses.replace(rec, input_ticks=ticks, acceptance_pct=acceptance)


@pytest.mark.timeout(300)
def test_measures_from_the_recording_equal_the_live_ones(tmp_path, monkeypatch):
    monkeypatch.setattr(orchestrator_module, "TrialLog", CountingTrialLog)
    rig = f"rec{os.getpid()}"
    out = tmp_path / "recordings"
    LOGS.clear()
    with RigProcesses(rig=rig, lockstep=True, extra={"input": ["--seed", "4"]}) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node, \
                spawned("services.recorder", "--rig", rig, "--connect", procs.endpoint, "--listen", "tcp/127.0.0.1:0",
                        "--out", str(out), "--participant", "P01") as recorder:
            line = recorder.stdout.readline().decode()
            assert line.startswith("recorder: recording "), recorder.stderr.read().decode()
            path = Path(line.split("recording ", 1)[1].strip())
            assert path == out / "participant-P01.mcap"
            orch = Orchestrator(node, load_scene(), condition="goal+trajectory", max_attempt_s=60.0)
            orch.wait_ready(60.0)
            assert wait_for(lambda: "recorder" in orch.alive, 20.0)
            # The recorder hears the rig once robot states reach its file (flushed every second).
            assert wait_for(lambda: any(True for _ in messages([path], ["/robot/state"])), 20.0, every=0.2)
            live = [orch.run_trial("A", 0.0), orch.run_trial("B", 0.5)]
            # Flushed at each trial boundary: the last trial_end is on disk as soon as it is received.
            assert wait_for(lambda: _trial_ends(path) == 2, 10.0, every=0.1)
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
    assert [t.measures.object for t in recorded] == ["A", "B"] and all(t.complete for t in recorded)
    assert [(t.participant, t.condition, t.round) for t in recorded] == [("P01", "goal+trajectory", 0)] * 2
    assert len(LOGS) == 2
    notes = []
    for live_m, rec, log in zip(live, recorded, LOGS):
        replay_counted = {seq for tid, seq in replay.fed if tid in rec.trial_ids}
        live_counted = set(log.counted)
        if replay_counted == live_counted:
            assert rec.measures == live_m  # every field
            continue
        cmds, first_states, success_stamp = _boundaries(paths, rec.trial_ids)
        extra = [cmds[s] for s in sorted(live_counted - replay_counted)]
        missing = [cmds[s] for s in sorted(replay_counted - live_counted)]
        for cmd in extra + missing:
            at_start = cmd.state_seq in first_states
            at_success = success_stamp is not None and cmd.stamp_ns == success_stamp
            assert at_start or at_success, f"{cmd} differs between live and recorded, and is no boundary command"
        assert _expected_from_recording(rec.measures, extra, missing) == live_m
        notes.append(f"{live_m.object}: live counted {[c.state_seq for c in extra]} / not {[c.state_seq for c in missing]}")
    if notes:
        print("orchestrator arrival-order boundary ticks:", "; ".join(notes))

    # The tables from the recording alone.
    trials_csv = tmp_path / "trials.csv"
    out_cli = subprocess.run([sys.executable, "-m", "services.recorder.tables", str(out), "--trials", str(trials_csv)],
                             cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                             timeout=60)
    assert out_cli.returncode == 0, out_cli.stderr
    rows = list(csv.DictReader(trials_csv.open()))
    assert [(r["participant"], r["condition"], r["round"], r["alpha"], r["object"], r["success"]) for r in rows] == [
        ("P01", "goal+trajectory", "0", "0.0", "A", "true"), ("P01", "goal+trajectory", "0", "0.5", "B", "true")]
    for row, rec in zip(rows, recorded):
        assert row["input_ticks"] == str(rec.measures.input_ticks)
        assert row["completion_effort"] == str(rec.measures.completion_effort)
        assert row["time_to_grasp_s"] == str(rec.measures.time_to_grasp_s)
    for column in ("participant", "condition", "round", "alpha", "object", "success", "failures", "completion_effort",
                   "acceptance_pct", "time_to_grasp_s", "mode_switches", "time_to_correct_goal_s"):
        assert column in rows[0]
