"""A simulated study SIGKILLed mid-trial and run again with the same --out: no process of the rig
outlives the kill, and the resumed study has every trial and every survey answer exactly once.

One small study (three participants, one per condition, so the analysis runs; objects A and B;
one rig, so the participants run one after another) is killed, process group and all, one
second into the second trial of P01; the same command then resumes it. What "the same" means
for the killed participant, whose recording is now two segments (participant-P01.mcap cut by
the kill, participant-P01.2.mcap written by the resumed run):

- the trials table's rows of P01 are exactly the rows its segments give together, in order,
  every one ``complete``; they are those of the first segment's finished trials followed by
  those of the second segment, read alone;
- the first segment's finished trials are the ones the progress file had at the kill, and it
  holds the start of exactly one more, the trial killed: that trial is in the table once, from
  the second segment (the resumed run ran it again from its start);
- every row is the trial the runner saw live (its progress file): same participant, condition,
  round, object, alpha, seed, success, failures and grasp (the measures counted from streams
  that drop on congestion are printed where they differ, not compared).

The rest of the file reuses that study: a study with a condition nobody is in (two of its
participants) writes the tables and exits 0 with the analysis' message; a trial recorded twice
is in the tables once; and the launcher's children die with a parent that was SIGKILLed alone.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from rig.launcher import ROOT
from rig.study import write_tables
from services.recorder.measures import MEASURE_TOPICS, TrialReplay, recorded_trials
from services.recorder.read import SegmentInfo, decode, messages, read_segment
from services.recorder.segments import segments_of
from services.recorder.tables import TRIAL_COLUMNS, trial_row
from services.study.protocol import plan_study
from services.study.surveys import items_for

SEED, PARTICIPANTS, OBJECTS = 0, 3, ("A", "B")
STUDY = [
    "-m",
    "rig",
    "study",
    "--participants",
    str(PARTICIPANTS),
    "--study-seed",
    str(SEED),
    "--rigs",
    "1",
    "--objects",
    ",".join(OBJECTS),
]
PLANS = plan_study(SEED, PARTICIPANTS, OBJECTS)
KILLED = PLANS[0]  # one rig: P01 runs first
#: What a trial's row says that comes from trial and grasp events alone (the rest count stream samples).
EXACT = ("participant", "condition", "round", "object", "alpha", "seed", "success", "failures", "grasp")


# --- processes, from /proc ---
def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, process group) of ``pid``, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    state, ppid, pgrp = text.rsplit(")", 1)[1].split()[:3]
    return state, int(ppid), int(pgrp)


def _pids() -> list[int]:
    return [int(d) for d in os.listdir("/proc") if d.isdigit()]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _running(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"  # a zombie is dead, waiting for whoever reaps it


def _descendants(root: int) -> dict[int, str]:
    """Every process below ``root`` now: pid -> command line."""
    children: dict[int, list[int]] = {}
    for pid in _pids():
        if (st := _stat(pid)) is not None:
            children.setdefault(st[1], []).append(pid)
    found, todo = {}, [root]
    while todo:
        for child in children.get(todo.pop(), []):
            found[child] = _cmdline(child)
            todo.append(child)
    return found


def _left_running(pids, group: int | None = None, mention: str | None = None, timeout: float = 10.0) -> dict[int, str]:
    """Of ``pids``, and of every process in process group ``group`` or whose command line
    mentions ``mention``, those still running after up to ``timeout`` s."""
    end = time.monotonic() + timeout
    while True:
        left = {p: _cmdline(p) for p in pids if _running(p)}
        for pid in _pids():
            st = _stat(pid)
            if (
                st is not None
                and st[0] != "Z"
                and pid != os.getpid()
                and (st[2] == group or (mention and mention in _cmdline(pid)))
            ):
                left[pid] = _cmdline(pid)
        if not left or time.monotonic() >= end:
            return left
        time.sleep(0.1)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def _study(out: Path, tmp: Path, name: str, *extra: str) -> subprocess.Popen:
    """``python -m rig study`` in its own process group (its pid is the group's id), output to files."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp))
    with open(tmp / f"{name}.out", "w") as stdout, open(tmp / f"{name}.err", "w") as stderr:
        return subprocess.Popen(
            [sys.executable, *STUDY, "--out", str(out), *extra],
            cwd=ROOT,
            env=env,
            stdout=stdout,
            stderr=stderr,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )


# --- the study's files ---
def _progress(out: Path, participant: str) -> list[dict]:
    path = out / "progress" / f"{participant}.progress.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()[1:]] if path.exists() else []


def _trial_keys(records: list[dict]) -> list[tuple[int, str]]:
    return [(r["round"], r["object"]) for r in records if r["kind"] == "trial"]


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _cell(value) -> str:  # how the tables write a value
    return "" if value is None else ("true" if value else "false") if isinstance(value, bool) else str(value)


def _trial_starts(path: Path) -> list[tuple[int, str]]:
    """(round, object) of each trial's first announcement in a segment (readable while written)."""
    return [
        (msg.round, msg.object)
        for _, msg in messages([path], ["/study/trial_event"])
        if msg.kind == "trial_start" and msg.attempt == 0
    ]


def _replay(path: Path) -> tuple[list, int, SegmentInfo]:
    """The finished trials of one segment read alone, how many it opened and never ended, and what
    reading it found."""
    info = SegmentInfo(path)
    replay = TrialReplay()
    for rec in read_segment(path, MEASURE_TOPICS, info):
        replay.feed(decode(rec))
    replay.finish()
    return replay.trials, replay.unfinished, info


@dataclass
class Killed:
    out: Path
    tmp: Path
    done_at_kill: list[tuple[int, str]]  # P01's trials in its progress file when it was killed
    killed_trial: tuple[int, str]
    at_kill: dict[int, str]  # the processes below rig study just before the kill
    left_after_kill: dict[int, str]
    left_after_resume: dict[int, str]
    resumed: subprocess.CompletedProcess


@pytest.fixture(scope="module")
def killed(tmp_path_factory) -> Killed:
    """The study: started, SIGKILLed (the whole process group) one second into P01's second trial,
    run again to the end."""
    tmp = tmp_path_factory.mktemp("killed")
    out = tmp / "study"
    first_segment = out / "recordings" / f"participant-{KILLED.participant}.mcap"
    second = KILLED.trials()[1]
    second_key = (second[0].index, second[1])
    proc = _study(out, tmp, "killed")
    try:
        end = time.monotonic() + 420
        while proc.poll() is None and time.monotonic() < end:
            if (
                _trial_keys(_progress(out, KILLED.participant))
                and first_segment.exists()
                and second_key in _trial_starts(first_segment)
            ):
                break
            time.sleep(0.25)
        assert proc.poll() is None, (tmp / "killed.err").read_text()[-3000:]
        assert time.monotonic() < end, "P01's second trial never started"
        time.sleep(1.0)  # well into the trial: an alpha-0 trial takes several seconds
        at_kill = _descendants(proc.pid)
        done_at_kill = _trial_keys(_progress(out, KILLED.participant))
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        left = _left_running(at_kill, group=proc.pid, mention=str(out))
    finally:
        _kill_group(proc)
    todo = [(r.index, o) for r, o in KILLED.trials() if (r.index, o) not in done_at_kill]

    again = _study(out, tmp, "resumed")
    try:
        again.wait(timeout=600)
        left_after_resume = _left_running([], group=again.pid, mention=str(out), timeout=5.0)
    finally:
        _kill_group(again)
    resumed = subprocess.CompletedProcess(
        again.args, again.returncode, (tmp / "resumed.out").read_text(), (tmp / "resumed.err").read_text()
    )
    return Killed(out, tmp, done_at_kill, todo[0], at_kill, left, left_after_resume, resumed)


@pytest.mark.timeout(1200)
def test_a_study_killed_mid_trial_leaves_no_process_and_resumes_with_every_trial_once(killed):
    # The kill: every process of the rig was running just before it, and none is after.
    commands = " ".join(killed.at_kill.values())
    for module in ("robot_sim", "inference", "arbiter", "input", "viz_bridge", "recorder"):
        assert f"services.{module}" in commands, (module, killed.at_kill)
    assert killed.left_after_kill == {}
    plan_order = [(r.index, o) for r, o in KILLED.trials()]
    n = len(killed.done_at_kill)
    assert n >= 1 and killed.done_at_kill == plan_order[:n] and killed.killed_trial == plan_order[n]

    run = killed.resumed
    assert run.returncode == 0, run.stderr[-3000:]
    assert killed.left_after_resume == {}
    assert (
        f"{PARTICIPANTS} participants, {PARTICIPANTS * 4 * len(OBJECTS) - len(killed.done_at_kill)} trials"
        in run.stdout
        and f"; {len(killed.done_at_kill)} more were done before" in run.stdout
    ), run.stdout

    # Every (participant, round, object) exactly once, in the protocol's order; every survey item
    # exactly once per participant and round (the survey table's round is its alpha).
    trials = _csv(killed.out / "trials.csv")
    assert [(t["participant"], int(t["round"]), t["object"]) for t in trials] == [
        (p.participant, r.index, o) for p in PLANS for r, o in p.trials()
    ]
    assert all(t["complete"] == "true" for t in trials)
    surveys = _csv(killed.out / "surveys.csv")
    got = sorted((s["participant"], float(s["alpha"]), s["item"]) for s in surveys)
    assert got == sorted(
        (p.participant, r.alpha, item) for p in PLANS for r in p.rounds for item, _ in items_for(r.alpha)
    )

    # The recorded trials are the ones the runner saw live (its progress file), by what the trial
    # and grasp events say: they block rather than drop. What is counted from the streams (states,
    # commands, beliefs) is not compared: those drop on congestion, and on this loaded 2-core
    # machine the live orchestrator's counts were seen off by up to 3 % (30 of 898 input ticks)
    # either way, while the recordings' replay gave the same count in two runs. That the killed
    # trial's row holds nothing of the killed attempt is the next test's exact comparison.
    differ = []
    for plan in PLANS:
        records = _progress(killed.out, plan.participant)
        assert _trial_keys(records) == [(r.index, o) for r, o in plan.trials()]  # no trial twice in the file
        live = {(r["round"], r["object"]): r["measures"] for r in records if r["kind"] == "trial"}
        for t in (t for t in trials if t["participant"] == plan.participant):
            measures = live[(int(t["round"]), t["object"])]
            assert set(measures) == set(TRIAL_COLUMNS) - {"trial_ids", "complete"}
            assert {k: t[k] for k in EXACT} == {k: _cell(measures[k]) for k in EXACT}, t
            differ += [
                (plan.participant, t["round"], t["object"], k, t[k], v) for k, v in measures.items() if t[k] != _cell(v)
            ]
        answers = {r["round"]: r["answers"] for r in records if r["kind"] == "survey"}
        alpha_round = {r.alpha: r.index for r in plan.rounds}
        for s in (s for s in surveys if s["participant"] == plan.participant):
            assert int(s["response"]) == answers[alpha_round[float(s["alpha"])]][s["item"]]
    assert (killed.out / "results.json").exists() and (killed.out / "figure.png").exists()
    if differ:  # shown with -rP: (participant, round, object, measure, recorded, live)
        print("recorded != live:", *differ, sep="\n  ")


@pytest.mark.timeout(1200)
def test_the_killed_participants_segments_give_its_table_rows_and_the_killed_trial_once(killed):
    recordings = killed.out / "recordings"
    p = KILLED.participant
    segments = segments_of(recordings, p)
    assert [s.name for s in segments] == [f"participant-{p}.mcap", f"participant-{p}.2.mcap"]
    for other in PLANS[1:]:  # not started when the kill came: one segment, by the resumed run
        assert [s.name for s in segments_of(recordings, other.participant)] == [f"participant-{other.participant}.mcap"]

    infos: list[SegmentInfo] = []
    together = [trial_row(t) for t in recorded_trials(segments, infos=infos)]
    assert [i.complete for i in infos] == [False, True]  # the first cut by the SIGKILL, the second finished
    table = [row for row in _csv(killed.out / "trials.csv") if row["participant"] == p]
    assert together == table
    assert list(table[0]) == list(TRIAL_COLUMNS)

    first, unfinished, _ = _replay(segments[0])
    assert [(t.round, t.measures.object) for t in first] == killed.done_at_kill
    assert unfinished == 1 and _trial_starts(segments[0])[-1] == killed.killed_trial  # cut mid-trial
    second, unfinished, _ = _replay(segments[1])
    assert unfinished == 0
    assert (second[0].round, second[0].measures.object) == killed.killed_trial  # run again from its start
    assert together == [trial_row(t) for t in first + second]


@pytest.mark.timeout(1200)
def test_with_a_condition_nobody_is_in_the_study_writes_the_tables_and_exits_0_with_the_analysis_message(
    killed, tmp_path
):
    """Two participants of the study (the third's condition has nobody): already complete, so no
    rig starts; the tables are written, the analysis says why it cannot run, the run succeeds."""
    out = tmp_path / "two"
    (out / "progress").mkdir(parents=True)
    (out / "recordings").mkdir()
    two = PLANS[:2]
    for plan in two:
        shutil.copy(killed.out / "progress" / f"{plan.participant}.progress.jsonl", out / "progress")
        for seg in segments_of(killed.out / "recordings", plan.participant):
            shutil.copy(seg, out / "recordings")
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))
    cmd = [sys.executable, *STUDY, "--out", str(out)]
    cmd[cmd.index("--participants") + 1] = "2"
    run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Traceback" not in run.stderr
    missing = PLANS[2].condition
    assert f"no participant in condition {missing!r}" in run.stderr  # the analysis' own message
    assert "the analysis needs at least one participant in every condition" in run.stderr
    assert f"2 participants, all {2 * 4 * len(OBJECTS)} trials done before" in run.stdout
    names = {plan.participant for plan in two}
    assert _csv(out / "trials.csv") == [r for r in _csv(killed.out / "trials.csv") if r["participant"] in names]
    assert _csv(out / "surveys.csv") == [r for r in _csv(killed.out / "surveys.csv") if r["participant"] in names]
    assert not (out / "results.json").exists()
    assert not list(tmp_path.glob("sc-rig-*"))  # nobody left to run: no rig was started


@pytest.mark.timeout(1200)
def test_a_trial_and_a_survey_recorded_twice_are_in_the_tables_once(killed, tmp_path):
    """What a kill between a trial's end (recorded) and its progress line leaves: the trial run
    again in the next segment. Made here by copying a participant's recording as its next segment."""
    p = PLANS[1].participant
    (tmp_path / "rec").mkdir()
    shutil.copy(killed.out / "recordings" / f"participant-{p}.mcap", tmp_path / "rec")
    shutil.copy(killed.out / "recordings" / f"participant-{p}.mcap", tmp_path / "rec" / f"participant-{p}.2.mcap")
    dropped = write_tables(tmp_path / "rec", tmp_path / "trials.csv", tmp_path / "surveys.csv")
    assert _csv(tmp_path / "trials.csv") == [r for r in _csv(killed.out / "trials.csv") if r["participant"] == p]
    assert _csv(tmp_path / "surveys.csv") == [r for r in _csv(killed.out / "surveys.csv") if r["participant"] == p]
    assert len(dropped) == 4 * len(OBJECTS) + 10 * 4 + 2 * 3


def test_tables_take_a_result_read_early_only_for_the_very_files_it_was_read_from(killed, tmp_path):
    """rig.early_tables: write_tables takes what was read while the study ran for a participant
    whose segments are still those files (paths, sizes, mtimes), and reads any other itself."""
    from rig.early_tables import fingerprint

    p = PLANS[1].participant
    (tmp_path / "rec").mkdir()
    seg = tmp_path / "rec" / f"participant-{p}.mcap"
    shutil.copy(killed.out / "recordings" / f"participant-{p}.mcap", seg)
    nothing = ([], [], [])  # what a read of an empty recording gives: no trials, no answers, no faults
    write_tables(tmp_path / "rec", tmp_path / "t1.csv", tmp_path / "s1.csv", early={p: (fingerprint([seg]), nothing)})
    assert _csv(tmp_path / "t1.csv") == [] and _csv(tmp_path / "s1.csv") == []  # the early result, taken
    stale = ((str(seg), seg.stat().st_size - 1, seg.stat().st_mtime_ns),)  # read from a shorter file
    write_tables(tmp_path / "rec", tmp_path / "t2.csv", tmp_path / "s2.csv", early={p: (stale, nothing)})
    assert _csv(tmp_path / "t2.csv") == [r for r in _csv(killed.out / "trials.csv") if r["participant"] == p]
    assert _csv(tmp_path / "s2.csv") == [r for r in _csv(killed.out / "surveys.csv") if r["participant"] == p]


_PARENT = """
import sys, threading, time
from rig.launcher import RigProcesses
procs = RigProcesses(rig=sys.argv[1], services=("robot_sim", "arbiter"))
starter = threading.Thread(target=procs.start)  # started from a thread that then ends
starter.start()
starter.join()
print(" ".join(str(p.pid) for p in procs.procs.values()), flush=True)
time.sleep(600)
"""


@pytest.mark.timeout(120)
def test_the_rigs_processes_die_with_a_parent_killed_alone(rig, tmp_path):
    """SIGKILL of the launching process alone (the OOM killer, kill -9): its services get SIGTERM
    from the kernel and exit; while it lives they run, though the thread that started them ended."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT, rig],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        text=True,
    )
    try:
        line: list[str] = []
        reader = threading.Thread(target=lambda: line.append(parent.stdout.readline()), daemon=True)
        reader.start()
        reader.join(60)
        children = [int(pid) for pid in line[0].split()] if line else []
        assert len(children) == 2, line
        time.sleep(1.5)
        assert all(_running(pid) for pid in children)
        assert {_stat(pid)[1] for pid in children} == {parent.pid}
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        assert _left_running(children, timeout=10.0) == {}
    finally:
        _kill_group(parent)
        parent.stdout.close()
