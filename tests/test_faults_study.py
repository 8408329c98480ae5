"""A running simulated study whose services are SIGKILLed one after another, each during a trial:
robot_sim, input, inference, arbiter, viz_bridge, then the participant's recorder.

One participant, objects A and B (8 trials), one rig. Each kill falls 0.3 s after a new trial's
announcement reached the simulated operator, one kill per completed trial. What must hold:

- the study finishes (exit 0) on its own: the launcher restarted each rig service, the study
  its recorder, and the orchestrator ran each interrupted trial again;
- every (round, object) is in ``trials.csv`` exactly once, in the protocol's order, complete,
  and is the trial the runner saw live (its progress file); no row holds an interrupted run's
  trial ids (its failures are the rig's, never the participant's);
- each kill is one row of ``faults.csv`` naming the killed service, with the interrupted run's
  trial ids, and one ``fault`` line of the progress file;
- the recording is intact up to the kill: the recorder's first segment, cut by the SIGKILL, is
  readable up to at most a flush interval before the kill, and the second continues it.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.launcher import ROOT
from services.recorder.read import SegmentInfo, messages, read_segment
from services.recorder.segments import segments_of
from services.study.protocol import plan_study
from tests.processes import children

SEED, OBJECTS = 0, ("A", "B")
PLAN = plan_study(SEED, 1, OBJECTS)[0]
KILLS = ("robot_sim", "input", "inference", "arbiter", "viz_bridge", "recorder")
#: What a trial's row says from trial and grasp events alone (tests/test_rig_study_kill.py).
EXACT = ("participant", "condition", "round", "object", "alpha", "seed", "success", "failures", "grasp")


def _pid_of(root: int, service: str) -> int | None:
    return next((pid for pid, cmd in children(root).items() if f"-m services.{service} " in cmd), None)


def _progress(out: Path) -> list[dict]:
    path = out / "progress" / f"{PLAN.participant}.progress.jsonl"
    lines = path.read_text().splitlines()[1:] if path.exists() else []
    return [json.loads(line) for line in lines if line.endswith("}")]


def _announced(tmp: Path) -> int:
    """How many trial announcements the simulated operator has logged (restarts included)."""
    logs = list(tmp.glob("sc-rig-*/input.log"))
    return sum(len(re.findall(r"INFO trial \d+: grasp", p.read_text(errors="replace"))) for p in logs)


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _cell(value) -> str:
    return "" if value is None else ("true" if value else "false") if isinstance(value, bool) else str(value)


@pytest.mark.timeout(900)
def test_a_study_survives_each_service_killed_mid_trial_with_every_trial_once_and_each_fault_marked(tmp_path):
    out = tmp_path / "study"
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))
    cmd = [
        sys.executable,
        "-m",
        "rig",
        "study",
        "--participants",
        "1",
        "--rigs",
        "1",
        "--study-seed",
        str(SEED),
        "--objects",
        ",".join(OBJECTS),
        "--out",
        str(out),
    ]
    t0 = time.monotonic()
    with open(tmp_path / "study.out", "w") as stdout, open(tmp_path / "study.err", "w") as stderr:
        proc = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL, start_new_session=True
        )
    kills: list[tuple[str, int]] = []  # (service, wall ns of the kill)

    def completed() -> int:
        return sum(r["kind"] == "trial" for r in _progress(out))

    def wait(condition, what: str) -> None:
        end = time.monotonic() + 300
        while not condition():
            assert proc.poll() is None, (what, (tmp_path / "study.err").read_text()[-3000:])
            assert time.monotonic() < end, what
            time.sleep(0.05)

    def next_trial_announced(seen: list[int]) -> bool:
        """Whether a trial was completed since the last kill; ``seen`` keeps the announcements
        counted just before the last look that saw none."""
        now = _announced(tmp_path)
        if completed() > at_last_kill:
            return True
        seen[0] = now
        return False

    try:
        at_last_kill = -1
        for service in KILLS:
            # A trial completed since the last kill (its progress line is written before the next
            # trial is announced): the next announcement is then the next trial's. So the count of
            # announcements read just before a look that saw no completion yet excludes it.
            seen = [_announced(tmp_path)]
            wait(lambda: next_trial_announced(seen), f"no trial completed before killing {service}")
            wait(lambda: _announced(tmp_path) > seen[0], f"no new trial to kill {service} in")
            time.sleep(0.3)
            pid = _pid_of(proc.pid, service)
            assert pid is not None, (service, children(proc.pid))
            os.kill(pid, signal.SIGKILL)
            kills.append((service, time.time_ns()))
            at_last_kill = completed()
        code = proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    wall = time.monotonic() - t0
    err = (tmp_path / "study.err").read_text()
    stdout = (tmp_path / "study.out").read_text()
    print(f"study with {len(KILLS)} kills: {wall:.0f} s")  # shown with -rP
    assert code == 0, err[-4000:]
    assert "1 participants, 8 trials" in stdout, stdout
    assert (
        f"rig faults: {len(KILLS)} trials interrupted and run again, {len(KILLS)} service processes restarted" in stdout
    ), stdout
    for service in KILLS[:-1]:  # the launcher's restarts (the recorder is the study's own)
        assert re.search(rf"{service} exited with -9; restarting it", err), (service, err[-3000:])

    # Every trial once, in order, complete, as the runner saw it live.
    trials = _csv(out / "trials.csv")
    assert [(int(t["round"]), t["object"]) for t in trials] == [(r.index, o) for r, o in PLAN.trials()]
    assert all(t["complete"] == "true" for t in trials), trials
    records = _progress(out)
    live = {(r["round"], r["object"]): r["measures"] for r in records if r["kind"] == "trial"}
    assert [(r["round"], r["object"]) for r in records if r["kind"] == "trial"] == [
        (r.index, o) for r, o in PLAN.trials()
    ]
    for t in trials:
        measures = live[(int(t["round"]), t["object"])]
        assert {k: t[k] for k in EXACT} == {k: _cell(measures[k]) for k in EXACT}, t

    # Each kill: one fault, naming the service, of a trial that was running (its ids), none in a row.
    faults = _csv(out / "faults.csv")
    assert [f["service"] for f in faults] == list(KILLS), faults
    assert all(f["trial_ids"] for f in faults), faults
    in_rows = {int(i) for t in trials for i in t["trial_ids"].split(";")}
    interrupted = {int(i) for f in faults for i in f["trial_ids"].split(";")}
    assert not in_rows & interrupted
    assert [r["service"] for r in records if r["kind"] == "fault"] == list(KILLS)

    # The recording: cut by the recorder's kill and readable up to it, continued in a second segment.
    segments = segments_of(out / "recordings", PLAN.participant)
    assert [s.name for s in segments] == [
        f"participant-{PLAN.participant}.mcap",
        f"participant-{PLAN.participant}.2.mcap",
    ]
    first = SegmentInfo(segments[0])
    last_ns = max(rec.log_time for rec in read_segment(segments[0], None, first))
    assert not first.complete
    recorder_killed = dict(kills)["recorder"]
    # flushed at every trial boundary and every second: at most that lost (5 s: a starved writer)
    assert recorder_killed - 5e9 <= last_ns <= recorder_killed + 0.5e9, (recorder_killed - last_ns) / 1e9
    cut_trial = {int(i) for i in faults[-1]["trial_ids"].split(";")}
    starts = [m.trial_id for _, m in messages([segments[0]], ["/study/trial_event"]) if m.kind == "trial_start"]
    assert cut_trial & set(starts), (cut_trial, starts[-3:])  # the interrupted trial's start is in it
    second = SegmentInfo(segments[1])
    assert min(rec.log_time for rec in read_segment(segments[1], None, second)) > last_ns
    assert second.complete
    infos = [m for _, m in messages([segments[1]], ["/study/participant"])]
    assert infos and {(i.participant, i.seed) for i in infos} == {(PLAN.participant, PLAN.seed)}  # names whom it holds
