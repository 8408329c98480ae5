"""A small simulated study whose services are SIGKILLed 20 times at random moments: robot_sim,
input, inference, arbiter, the viz bridge and the participant's recorder.

One participant, objects A and B (8 trials), one rig. The victims and the delays between kills
come from ``random.Random(seed)`` (``SC_FAULTS_SEED`` replays one; otherwise a new seed per run),
printed with the schedule; the kills fall wherever the delays put them, not at chosen points of
the protocol. Two limits of the rig are kept, so that what is tested is recovery and not giving
up: each service is killed at most 4 times (the launcher, and the study for its recorder, restart
a service at most 5 times), and a service is killed only once the last victim is back (a new
pid); at most 4 kills fall between two completed trials (the orchestrator runs a trial again
after at most 5 rig faults).

What must hold:

- the study exits 0 on its own;
- every (round, object) is in ``trials.csv`` exactly once, complete, and every measure column is
  the one the runner measured live (the progress file's trial line; a trial run again because
  the recording lacked it has a later line there, the one that counts);
- every survey item of every round is in ``surveys.csv`` once, with the progress file's answer;
- the rig faults: ``faults.csv`` has one row per fault recorded (and per fault line of the
  progress file), each fault follows a kill of the service it names (one kill, one fault at
  most), and every kill that fell inside a trial's run interrupted it: the run ends in a fault
  naming one of the services killed during it (a run that ended normally may have seen the kill
  less than ``MARGIN_S`` before its end: the orchestrator had not noticed yet). A kill of the
  recorder inside a run, whose end its recording cannot show, is followed by a fault of the
  recorder naming the run or, when the run ended first, no trial at all.

Random kills almost never fall between the recorder receiving a trial's end (or an answer) and
flushing it, nor leave a recorder hanging with its token gone: the two tests after it make
those on purpose (rig/study.py: the recording checked before a participant ends, and the
recorder killed when its token went while its process runs on).
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from rig.launcher import ROOT
from services.recorder.read import messages
from services.recorder.segments import segments_of
from services.recorder.tables import TRIAL_COLUMNS
from services.study.protocol import plan_study
from services.study.surveys import items_for
from tests.processes import children, recorder_pid

OBJECTS = ("A", "B")
VICTIMS = ("robot_sim", "input", "inference", "arbiter", "viz_bridge", "recorder")
KILLS, PER_SERVICE = 20, 4
TRIALS = 4 * len(OBJECTS)  # the participant's: four rounds of every object
#: Kills between two completed trials, at most: a trial is given up after 5 rig faults.
PER_TRIAL = 4
#: The wait (s) before each kill, drawn uniformly once the last victim is back.
DELAY_S = (0.1, 2.5)
#: How long (s) before a run's normal end a kill may fall without interrupting it.
MARGIN_S = 1.0
MEASURES = tuple(c for c in TRIAL_COLUMNS if c not in ("trial_ids", "complete"))


def _pids(root: int) -> dict[str, int]:
    """Victim -> the pid of its process now (those running)."""
    return {v: pid for pid, cmd in children(root).items() for v in VICTIMS if f"-m services.{v} " in cmd}


def _schedule(seed: int) -> list[tuple[str, float]]:
    rng = random.Random(seed)
    count: Counter[str] = Counter()
    plan = []
    for _ in range(KILLS):
        victim = rng.choice([v for v in VICTIMS if count[v] < PER_SERVICE])
        count[victim] += 1
        plan.append((victim, round(rng.uniform(*DELAY_S), 2)))
    return plan


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _cell(value) -> str:  # how the tables write a value
    return "" if value is None else ("true" if value else "false") if isinstance(value, bool) else str(value)


def _progress(out: Path, participant: str) -> list[dict]:
    path = out / "progress" / f"{participant}.progress.jsonl"
    lines = path.read_text().splitlines()[1:] if path.exists() else []
    return [json.loads(line) for line in lines if line.endswith("}")]


def _assert_tables_are_the_progress_files(out: Path, plan, records: list[dict], why: str = "") -> None:
    """Every trial once in trials.csv, complete, and as measured live (the progress file's last line
    for it); every survey item of every round once in surveys.csv, with the answer given."""
    live = {(r["round"], r["object"]): r["measures"] for r in records if r["kind"] == "trial"}
    trials = _csv(out / "trials.csv")
    assert sorted((int(t["round"]), t["object"]) for t in trials) == sorted((r.index, o) for r, o in plan.trials()), why
    assert all(t["complete"] == "true" for t in trials), (why, trials)
    for t in trials:
        measures = live[(int(t["round"]), t["object"])]
        assert set(measures) == set(MEASURES)
        assert {k: t[k] for k in MEASURES} == {k: _cell(measures[k]) for k in MEASURES}, (why, t, measures)
    answers = {r["round"]: r["answers"] for r in records if r["kind"] == "survey"}
    surveys = _csv(out / "surveys.csv")
    by_alpha = {r.alpha: r.index for r in plan.rounds}
    assert sorted((float(s["alpha"]), s["item"]) for s in surveys) == sorted(
        (r.alpha, item) for r in plan.rounds for item, _ in items_for(r.alpha)
    ), why
    for s in surveys:
        assert int(s["response"]) == answers[by_alpha[float(s["alpha"])]][s["item"]], (why, s)


@dataclass
class Run:
    """One run of a trial as recorded: its attempts' trial ids, when its first announcement was
    recorded, and how it ended: "end" (trial_end or skip), "fault" (a RigFault naming it, at its
    fault_ns), or None (the recording does not show it)."""

    trial: tuple[int, str]  # (round, object)
    ids: list[int]
    start_ns: int
    end: str | None = None
    end_ns: int | None = None
    fault: object = None


def _runs(paths: list[Path]) -> tuple[list[Run], list, dict[str, list[tuple[int, int]]]]:
    """The runs of the recording, its RigFaults in recorded order, and for each service when its
    liveliness token was seen up, as (from, to) log times (a segment's first look at the tokens
    counts as their start: the recorder cannot tell for how long they were up)."""
    runs: list[Run] = []
    faults = []
    up: dict[str, list[list[int]]] = {}
    seen: set[tuple[int, int]] = set()
    open_: Run | None = None
    segment = -1
    for rec, msg in messages(paths, ["/study/trial_event", "/study/rig_fault", "/alive"]):
        if rec.segment != segment:  # what was up at the end of the last segment is not known after it
            segment = rec.segment
            for spans in up.values():
                if spans[-1][1] is None:
                    spans[-1][1] = rec.log_time
        if rec.topic == "/alive":
            spans = up.setdefault(msg.service, [[0, 0]])
            if msg.alive and spans[-1][1] is not None:
                spans.append([rec.log_time, None])
            elif not msg.alive and spans[-1][1] is None:
                spans[-1][1] = rec.log_time
        elif rec.topic == "/study/rig_fault":
            faults.append(msg)
            for run in runs:
                if run.end is None and set(run.ids) & set(msg.trial_ids):
                    run.end, run.end_ns, run.fault = "fault", msg.fault_ns, msg
            if open_ is not None and open_.end is not None:
                open_ = None
        elif msg.kind == "trial_start":
            if (msg.trial_id, msg.stamp_ns) in seen:
                continue  # repeated until acknowledged
            seen.add((msg.trial_id, msg.stamp_ns))
            if open_ is not None and open_.end is None and msg.attempt > 0 and open_.trial == (msg.round, msg.object):
                open_.ids.append(msg.trial_id)
            else:
                open_ = Run((msg.round, msg.object), [msg.trial_id], rec.log_time)
                runs.append(open_)
        elif msg.kind in ("trial_end", "skip") and open_ is not None and msg.trial_id in open_.ids:
            if open_.end is None:
                open_.end, open_.end_ns = "end", rec.log_time
            open_ = None
    return runs, faults, {s: [(a, b if b is not None else 2**63) for a, b in spans] for s, spans in up.items()}


@dataclass
class Kill:
    service: str
    pid: int
    at_ns: int
    trials_done: int  # trial lines in the progress file at the kill
    fault: object = field(default=None, repr=False)


@pytest.mark.timeout(240)
def test_a_study_survives_20_kills_at_random_moments_with_every_trial_and_answer_recorded_once(tmp_path):
    seed = int(os.environ.get("SC_FAULTS_SEED") or random.SystemRandom().randrange(1_000_000))
    schedule = _schedule(seed)
    print(f"SC_FAULTS_SEED={seed} schedule (victim, delay s): {schedule}")
    plan = plan_study(seed, 1, OBJECTS)[0]
    out = tmp_path / "study"
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))
    cmd = [
        sys.executable,
        "-m",
        "rig",
        "study",
        "--participants",
        "1",
        "--objects",
        ",".join(OBJECTS),
        "--rigs",
        "1",
        "--study-seed",
        str(seed),
        "--out",
        str(out),
    ]
    t0 = time.monotonic()
    with open(tmp_path / "study.out", "w") as stdout, open(tmp_path / "study.err", "w") as stderr:
        proc = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL, start_new_session=True
        )
    kills: list[Kill] = []

    def err() -> str:
        return (tmp_path / "study.err").read_text()[-4000:]

    def trials_done() -> int:
        return sum(r["kind"] == "trial" for r in _progress(out, plan.participant))

    def wait(condition, what: str, timeout: float = 60.0) -> bool:
        """False when the study exited first."""
        end = time.monotonic() + timeout
        while not condition():
            if proc.poll() is not None:
                return False
            assert time.monotonic() < end, (f"seed {seed}: {what}", kills, err())
            time.sleep(0.02)
        return True

    try:
        started = wait(lambda: set(_pids(proc.pid)) == set(VICTIMS), "the rig and the recorder never all ran")
        for victim, delay in schedule if started else ():
            last = kills[-1] if kills else None
            if last is not None and not wait(
                lambda: _pids(proc.pid).get(last.service, last.pid) != last.pid,
                f"{last.service} not back after its kill",
            ):
                break
            if sum(k.trials_done == trials_done() for k in kills) >= PER_TRIAL and not wait(
                lambda: sum(k.trials_done == trials_done() for k in kills) < PER_TRIAL, "no trial completed"
            ):
                break
            # The schedule's delay, unless the study runs ahead of it (fewer kills than its share of
            # the trials done): then at once, so the 20 kills fit however fast the machine runs the
            # study (seed 108384 once ended its 8 trials after 19 kills)
            time.sleep(0.0 if len(kills) < KILLS * trials_done() / TRIALS else delay)
            if not wait(lambda: victim in _pids(proc.pid), f"no {victim} to kill"):
                break
            pid = _pids(proc.pid)[victim]
            done, at = trials_done(), time.time_ns()  # before: the study may see the kill before this process runs on
            os.kill(pid, signal.SIGKILL)
            kills.append(Kill(victim, pid, at, done))
        assert len(kills) == KILLS, (f"seed {seed}: the study ended after {len(kills)} kills", kills, err())
        code = proc.wait(timeout=max(1.0, 200 - (time.monotonic() - t0)))
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    wall = time.monotonic() - t0
    print(
        f"seed {seed}: {len(kills)} kills, study {wall:.0f} s:",
        ", ".join(f"{k.service}@{k.trials_done}" for k in kills),
    )
    assert code == 0, (f"seed {seed}", err())
    records = _progress(out, plan.participant)
    why = f"seed {seed}; kills {kills}"

    _assert_tables_are_the_progress_files(out, plan, records, why)

    # The faults: recorded, in the table and the progress file alike, each after a kill of its service.
    runs, faults, up = _runs(segments_of(out / "recordings", plan.participant))
    table = _csv(out / "faults.csv")
    key = lambda service, ids: (service, tuple(ids))  # noqa: E731
    assert (
        Counter(key(f["service"], [int(i) for i in f["trial_ids"].split(";") if i]) for f in table)
        == Counter(key(f.service, f.trial_ids) for f in faults)
        == Counter(key(r["service"], r["trial_ids"]) for r in records if r["kind"] == "fault")
    ), why
    for fault in sorted(faults, key=lambda f: f.fault_ns):
        kill = next(
            (k for k in kills if k.service == fault.service and k.fault is None and k.at_ns <= fault.fault_ns), None
        )
        assert kill is not None, (f"seed {seed}: a fault with no kill of its service before it", fault, kills)
        kill.fault = fault

    # Every kill inside a run interrupted it. The viz bridge only when it was up as the run began
    # (the orchestrator needs it then only: services/study/orchestrator.py, FOLLOWING_IF_ALIVE).
    margin = int(MARGIN_S * 1e9)
    for kill in kills:
        run = next((r for r in reversed(runs) if r.start_ns < kill.at_ns), None)
        if run is None or (run.end_ns is not None and run.end_ns <= kill.at_ns):
            continue  # before the first trial, between two runs, or while the rig recovered
        if kill.service == "viz_bridge" and not any(
            a < run.start_ns - margin and kill.at_ns <= b for a, b in up.get("viz_bridge", [])
        ):
            continue
        if run.end == "fault":  # (a kill just before the run's announcement is seen in the run)
            killed = {k.service for k in kills if run.start_ns - margin < k.at_ns <= run.end_ns}
            assert run.fault.service in killed, (why, kill, run)
        elif run.end == "end":
            assert run.end_ns - kill.at_ns < MARGIN_S * 1e9, (f"seed {seed}: a run went on after a kill", kill, run)
        elif kill.service == "recorder":  # the run ended before its loss was seen, its end not recorded
            assert kill.fault is not None and not kill.fault.trial_ids, (why, kill, run)


def _cut_before(path: Path, channel: str) -> None:
    """Cut the segment at the first chunk holding a message on ``channel``: the file a recorder
    leaves that received nothing from there on and was then killed (it flushes in chunks)."""
    import io

    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import breakup_chunk

    data = path.read_bytes()
    pos, topics = 8, {}
    while pos + 9 <= len(data):
        opcode, length = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
        if opcode == Opcode.CHUNK:
            for rec in breakup_chunk(Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9 : pos + 9 + length])))):
                if isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
                elif isinstance(rec, Message) and topics.get(rec.channel_id) == channel:
                    with open(path, "r+b") as f:
                        f.truncate(pos)
                    return
        pos += 9 + length
    raise AssertionError(f"no {channel} in {path}")


@pytest.mark.timeout(120)
def test_what_a_killed_recorder_had_not_flushed_is_run_or_published_again_before_the_participant_ends(tmp_path, caplog):
    """The loss a SIGKILL between receiving and flushing makes, made on purpose: as round 1's
    trial completes, the recorder is SIGKILLed and its segment cut back to before round 0's
    survey answers (as if it had received nothing from there on). The study restarts it and
    goes on; before the participant ends it finds the trial and the answers missing from the
    recording, runs the trial again and publishes the answers again: the tables are whole."""
    from rig.study import StudySettings, run_study

    seed = 3
    settings = StudySettings(participants=1, study_seed=seed, rigs=1, objects=("A",))
    plan = plan_study(seed, 1, settings.objects)[0]
    out = tmp_path / "study"
    cut: list[int] = []

    def on_trial(row: dict) -> None:
        if row["round"] != 1 or cut:
            return
        pid = recorder_pid(os.getpid())
        segment = segments_of(out / "recordings", plan.participant)[-1]
        os.kill(pid, signal.SIGKILL)
        end = time.monotonic() + 10
        while pid in children(os.getpid()) and time.monotonic() < end:
            time.sleep(0.01)
        _cut_before(segment, "/study/survey")
        cut.append(pid)

    caplog.set_level("WARNING", logger="sc.study")
    run = run_study(settings, out, progress=on_trial)
    assert cut and run.participants_done == [plan.participant]
    lost = [r.getMessage() for r in caplog.records if "a recorder that died lost" in r.getMessage()]
    assert len(lost) == 1 and "round 1 object A" in lost[0] and "round 0 item sus1" in lost[0], lost

    records = _progress(out, plan.participant)
    assert [(r["round"], r["object"]) for r in records if r["kind"] == "trial"].count((1, "A")) == 2  # run again
    _assert_tables_are_the_progress_files(out, plan, records)
    assert [f["service"] for f in _csv(out / "faults.csv")] == ["recorder"]


@pytest.mark.timeout(150)
def test_a_recorder_that_hangs_on_after_its_token_went_is_killed_and_the_study_goes_on(tmp_path, caplog):
    """As round 1's trial completes the recorder is SIGSTOPped: its process lives on but answers
    nothing, so its zenoh lease runs out (10 s) and its token goes, during a later trial or
    while the study checks the recording at the end. The study kills it, the watchdog starts the
    next, and what the stopped one never wrote (round 1's answers, at least) is run or published
    again before the participant ends."""
    from rig.study import StudySettings, run_study

    seed = 4
    settings = StudySettings(participants=1, study_seed=seed, rigs=1, objects=("A",))
    plan = plan_study(seed, 1, settings.objects)[0]
    out = tmp_path / "study"
    stopped: list[int] = []

    def on_trial(row: dict) -> None:
        if row["round"] == 1 and not stopped:
            pid = recorder_pid(os.getpid())
            os.kill(pid, signal.SIGSTOP)
            stopped.append(pid)

    caplog.set_level("WARNING", logger="sc.study")
    try:
        run = run_study(settings, out, progress=on_trial)
    finally:
        for pid in stopped:  # a failed run may leave it stopped
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert stopped and run.participants_done == [plan.participant]
    said = [r.getMessage() for r in caplog.records]
    assert any(f"process {stopped[0]} runs on; killed" in m for m in said), said
    assert any("a recorder that died lost" in m and "round 1 item sus1" in m for m in said), said
    # (whether a fault names it depends on whether the lease ran out during a trial or after the last)
    assert {f["service"] for f in _csv(out / "faults.csv")} <= {"recorder"}

    _assert_tables_are_the_progress_files(out, plan, _progress(out, plan.participant))
