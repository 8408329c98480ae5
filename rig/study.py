"""The simulated study: N simulated participants through the paper's whole protocol on the real
multi-process rig (lockstep: deterministic, faster than real time), each participant recorded
to its own MCAP, then the tables from the recordings alone and the analysis.

Participants are dealt to ``rigs`` rigs that run side by side (each its own processes and
``--rig`` namespace), a participant at a time per rig; every rig has robot_sim, inference,
arbiter, the simulated operator, the viz bridge (no viewers: the operator sees its holograms) and
a recorder started for each participant. Progress files make a rerun with the same ``--out``
resume every participant where it stopped: a participant already complete is not run again (no
rig is started for nobody, and no empty recording segment is added), one stopped or killed part
way resumes at the first trial it had not completed, in a new segment of its recording.

The tables come from the recordings alone, one row per (participant, round, object) and per
(participant, round, item): a kill that falls after a trial's end reached the recorder but
before the progress file had it runs that trial again on resume, so the recording holds it
twice; the tables keep the later one, which is the one the progress file (and the round's
survey) has. The analysis needs every condition: with fewer participants than that (fewer than
three), the tables are written, the analysis' own message is printed with a note, and the run
still succeeds. Every process it starts dies with it (``rig.launcher.spawn``).

Faults: the launcher restarts a rig service that dies (rig/launcher.py). A participant's
recorder is the study's own: a watchdog thread restarts its process whenever it exits unasked
(at most the launcher's ``max_restarts`` times, after its backoff), and each new process writes
the next segment. The orchestrator pauses the trial such a death interrupts, waits for the rig to
be whole and runs the trial again from its start (rig/orchestrator.py). Whole includes the
recorder recording every peer, which its liveliness token does not tell: the orchestrator's
``repair``, called as it starts to recover and again once every service is back, returns only
when the recorder's process (the one found recording before, or the watchdog's next) has
recorded a sample of every peer's stream and a ParticipantInfo of the study since the call,
however its token going and its process exiting interleaved; one whose token went while its
process hangs on is killed. The interrupted run is a rig fault: a ``RigFault`` in the recording,
a ``fault`` line in the progress file and a row of ``faults.csv``, never a failed grasp;
``trials.csv`` still has every trial once.

What a killed recorder had not flushed: it flushes at each trial event, survey answer and rig
fault, but a SIGKILL between receiving one and flushing it loses it, though the progress file
has it (a trial's end, say, the trial then missing from the tables). So before a participant is
finished, once everything the study published has reached the recorder (a ParticipantInfo
published after it is in the running process' segment: one session's messages reach it in
order), and if one of the participant's recorder processes died, its segments are read against
the progress file (``services.recorder.measures.recorded_trials``,
``services.recorder.tables.survey_rows``): a trial the recording lacks, or holds only in part,
is run again (its new line in the progress file, the later, is the one that counts, as the
later of a trial recorded twice is the one in the tables); a survey answer it lacks is
published again (the progress file's: the simulated participant's answers follow from the
round), and so is a rig fault of this session it lacks; and so on until no recorder died since
the last look.

Layout of ``out``: ``recordings/participant-PNN.mcap``, ``progress/PNN.progress.jsonl``,
``trials.csv``, ``surveys.csv``, ``faults.csv``, and the analysis' ``results.md``,
``results.json``, ``figure.png``, ``figure.pdf``.
"""

from __future__ import annotations

import io
import logging
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from common.context import fault_key
from common.keys import Topic
from common.messages import SurveyResponse
from common.scene import load_scene
from common.service import Node, Publisher
from common.session import SessionOptions
from rig.launcher import NOT_RESTARTED, ROOT, RigProcesses, spawn
from rig.orchestrator import Orchestrator, RigNotReady
from services.study.progress import Progress
from services.study.protocol import CONDITIONS, ParticipantPlan, plan_study
from services.study.session import StudySession

__all__ = ["StudySettings", "StudyRun", "StudyError", "run_study", "completed", "write_tables", "analyse", "run_analysis"]

log = logging.getLogger("sc.study")


class StudyError(RuntimeError):
    """The study cannot go on (a rig that does not come up, a progress file of another study, an
    analysis that fails): its message is for the person running it; progress is kept."""


@dataclass(frozen=True)
class StudySettings:
    participants: int = 27
    study_seed: int = 0
    rigs: int = 3
    objects: tuple[str, ...] = ("A", "B", "C", "D")
    max_attempt_s: float = 60.0
    scene: str | None = None
    rig_prefix: str = "study"
    ready_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if not 1 <= self.participants <= 999:
            raise ValueError(f"participants: {self.participants} is outside 1..999")
        if not 1 <= self.rigs <= 8:
            raise ValueError(f"rigs: {self.rigs} is outside 1..8")
        if not self.objects or len(set(self.objects)) != len(self.objects):
            raise ValueError(f"objects: {','.join(self.objects)!r} must name at least one object, each once")


@dataclass
class StudyRun:
    """What a run did: wall time, simulated time, trials run (``earlier_trials``: completed by
    an earlier run of the same ``out``), the participants complete, the files it wrote,
    ``note``: why the analysis did not run (None when it did), and the rig faults and service
    restarts it recovered from."""

    wall_s: float = 0.0
    sim_s: float = 0.0
    trials: int = 0
    earlier_trials: int = 0
    participants_done: list[str] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)
    note: str | None = None
    faults: int = 0  # rig faults (trials run again) in this run
    restarts: int = 0  # service processes restarted in this run (by the launcher, and recorders)

    @property
    def sim_per_wall(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s else 0.0

    @property
    def trials_per_minute(self) -> float:
        return 60.0 * self.trials / self.wall_s if self.wall_s else 0.0


class _Recorder:
    """``python -m services.recorder`` for one participant on one rig (a separate process), kept
    running by a watchdog thread: whenever the process exits before ``stop`` (a crash, a SIGKILL;
    not an exit 0 or 2, ``rig.launcher.NOT_RESTARTED``) it is started again, after the launcher's
    backoff and at most its ``max_restarts`` times, and writes the participant's next segment.
    The watchdog is the only thread that waits for the process (``Popen.poll`` answers None while
    another thread waits): the others read ``returncode``. Whether the process running now records
    every peer is ``_recorder_ready``'s to find out (``recording``)."""

    def __init__(self, procs: RigProcesses, out: Path, participant: str) -> None:
        self.out, self.participant = out, participant
        self.log = procs.log_dir / f"recorder-{participant}.log"
        self._cmd = [sys.executable, "-m", "services.recorder", "--rig", procs.rig, "--connect", procs.endpoint,
                     "--listen", "tcp/127.0.0.1:0", "--out", str(out), "--participant", participant]
        self.policy = procs.restart
        self.restarts = 0
        self.exit_code: int | None = None  # the last process' exit, once the watchdog leaves it down
        self.recording: int | None = None  # the pid of the process last found recording every peer
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._tail: tuple[int, _SegmentTail] | None = None
        self.proc, self.earlier = self._spawn("w")
        self._watchdog = threading.Thread(target=self._watch, name=f"recorder-{participant}", daemon=True)
        self._watchdog.start()

    def _spawn(self, mode: str) -> tuple[subprocess.Popen, set[Path]]:
        """A new process, and the segments there were before it: its own is the first after them."""
        from services.recorder.segments import segments_of

        earlier = set(segments_of(self.out, self.participant))
        log = open(self.log, mode)
        try:
            return spawn(self._cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                         env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")), earlier
        finally:
            log.close()

    def current(self) -> tuple[subprocess.Popen, set[Path]]:
        """The process running now (or the last one) and the segments from before it."""
        with self._lock:
            return self.proc, self.earlier

    def tail(self) -> _SegmentTail | None:
        """The reader of the current process' segment, kept while it runs (None before it made one)."""
        from services.recorder.segments import segments_of

        proc, earlier = self.current()
        if self._tail is None or self._tail[0] != proc.pid:
            new = [p for p in segments_of(self.out, self.participant) if p not in earlier]
            self._tail = (proc.pid, _SegmentTail(new[0])) if new else None
        return self._tail[1] if self._tail is not None else None

    def _watch(self) -> None:
        while True:
            code = self.proc.wait()
            if self._stopping.is_set():
                return
            if code in NOT_RESTARTED or self.restarts >= self.policy.max_restarts:
                self.exit_code = code
                return
            if self._stopping.wait(self.policy.backoff_s(self.restarts + 1)):
                return
            with self._lock:  # under the lock: stop() sees either no new process or the new one
                if self._stopping.is_set():
                    return
                with open(self.log, "a") as f:
                    f.write(f"--- rig study: the recorder exited with {code}; restarted ---\n")
                self.restarts += 1
                self.proc, self.earlier = self._spawn("a")

    def stop(self) -> int:
        with self._lock:
            self._stopping.set()
            proc = self.proc
        if proc.returncode is None:
            proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        self._watchdog.join()
        return code


class _SegmentTail:
    """What a segment being written gained since the last look: (channel, log time, publish
    time) of each new message, read on from the end of the last complete record the last look
    read (the channels it defined kept), so that a look costs what was written since, not a read
    of the whole segment (0.3 s of CPU for every 15 s recorded); the messages of a chunk that
    ended before ``since_ns`` (log time) are skipped unread. A record is read whole or not yet:
    the last one may be being written, or cut by a kill."""

    def __init__(self, path: Path) -> None:
        self.path, self._offset, self._topics = path, 0, {}

    def read(self, since_ns: int = 0) -> list[tuple[str, int, int]]:
        from mcap.data_stream import ReadDataStream
        from mcap.opcode import Opcode
        from mcap.records import Channel, Chunk, Message
        from mcap.stream_reader import MAGIC_SIZE, get_chunk_data_stream

        with open(self.path, "rb") as f:
            f.seek(self._offset)
            data = f.read()
        pos = MAGIC_SIZE if self._offset == 0 else 0
        if len(data) < pos:
            return []
        got: list[tuple[str, int, int]] = []
        while pos + 9 <= len(data):  # a record: opcode (1 byte), length (8), content
            opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
            end = pos + 9 + length
            if end > len(data):
                break
            if opcode == Opcode.CHUNK:  # every message and channel is in a chunk (the recorder's writer)
                try:
                    chunk = Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9:end])))
                    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
                except Exception:  # noqa: BLE001 - not written in full yet: the next look reads it
                    break
                old = chunk.message_end_time < since_ns
                while stream.count < size:
                    kind, n = stream.read1(), stream.read8()
                    if kind == Opcode.CHANNEL:
                        channel = Channel.read(stream)
                        self._topics[channel.id] = channel.topic
                    elif kind == Opcode.MESSAGE and not old:
                        msg = Message.read(stream, n)
                        if msg.log_time >= since_ns:
                            got.append((self._topics.get(msg.channel_id, ""), msg.log_time, msg.publish_time))
                    else:
                        stream.read(n)
            pos = end
        self._offset += pos
        return got


#: What a recorder must have recorded before a participant starts: a sample from each of the
#: rig's peers that publish all the time (robot_sim, input, inference, arbiter), so that it is
#: linked to each of them. Its liveliness token, seen here, says nothing of its links to the
#: others: the peers find each other through robot_sim (gossip), and on a loaded machine the
#: streams reached it only 0.02-0.16 s before the participant started (one of them 0.00 s).
#: The study itself publishes nothing all the time: ``_recorder_ready`` publishes the
#: participant's ParticipantInfo at every look and waits for one of those too.
_RECORDER_HEARS = (Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.BELIEF, Topic.ROBOT_COMMAND)
#: How long (s) a recorder whose liveliness token went away may run on before it is killed (and
#: the watchdog starts the next): a SIGKILLed process' links close, and its token goes, just
#: before its exit can be seen; one that hangs (stopped, say) loses its token once its zenoh
#: lease runs out.
RECORDER_HANG_S = 2.0


def _wait(condition: Callable[[], bool], timeout: float, every: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= end:
            return False
        time.sleep(every)
    return True


def _recorder_ready(orch: Orchestrator, recorder: _Recorder, timeout: float, stop: threading.Event,
                    announce: Callable[[], None], since_ns: int = 0) -> None:
    """Wait until the recorder's process (the one running now, or the watchdog's next) is up and
    records every peer of the rig (see ``_RECORDER_HEARS``) and the study: its liveliness token,
    on the orchestrator's own watch of the rig (one liveliness subscriber per rig, not one more
    per participant), then its own segment holding a sample of each received after ``since_ns``
    (wall clock) and one of the ParticipantInfos ``announce`` publishes at every look published
    after it (flushed at once, with everything before it; the streams are flushed at least once
    a second). Notes the process as ``recorder.recording``. That process, should its token go
    while it runs on, gets ``RECORDER_HANG_S`` to exit, then is killed, and the watchdog starts
    the next (a new process is not: the last one's token may linger a moment after it died, and
    the new one takes a second or more to declare its own). StudyError if no process records
    within ``timeout`` s, or the watchdog left the recorder down; returns at once when ``stop``
    is set."""
    from services.recorder.recording import channel_of

    wanted = {channel_of(t) for t in _RECORDER_HEARS} | {channel_of(Topic.PARTICIPANT)}
    end = time.monotonic() + timeout
    pid, seen, gone_at = 0, set(), None
    while not stop.is_set():
        proc, _ = recorder.current()
        if recorder.exit_code is not None:
            raise StudyError(f"the recorder of {recorder.participant} exited with {recorder.exit_code} and was "
                             f"not restarted ({recorder.restarts} restarts already; log in {recorder.log})")
        if proc.pid != pid:
            pid, seen, gone_at = proc.pid, set(), None
        token = "recorder" in orch.alive
        if proc.returncode is None and token:
            gone_at = None
            announce()
            tail = recorder.tail()
            if tail is not None:
                seen.update(topic for topic, _, publish_ns in tail.read(since_ns)
                            if topic in wanted and (topic != channel_of(Topic.PARTICIPANT) or publish_ns >= since_ns))
            if seen >= wanted:
                recorder.recording = pid
                return
        elif proc.returncode is None and pid == recorder.recording:  # its token went: exiting (SIGKILL), or hung
            gone_at = gone_at or time.monotonic()
            if time.monotonic() - gone_at > RECORDER_HANG_S:
                log.warning("%s: the recorder's token went away %g s ago and its process %d runs on; killed",
                            recorder.participant, RECORDER_HANG_S, proc.pid)
                proc.kill()
                gone_at = None
        if time.monotonic() >= end:
            missing = ", ".join(sorted(wanted - seen))
            raise StudyError(f"the recorder of {recorder.participant} did not come up within {timeout:g} s"
                             + (f" (nothing recorded on {missing})" if token else "")
                             + f" (log in {recorder.log})")
        time.sleep(0.1)


def _rig_worker(index: int, settings: StudySettings, todo: "queue.Queue[ParticipantPlan]", out: Path,
                run: StudyRun, lock: threading.Lock, on_trial: Callable[[dict], None], stop: threading.Event,
                errors: list[BaseException]) -> None:
    scene_args = ["--scene", settings.scene] if settings.scene else []
    services = ("robot_sim", "inference", "arbiter", "input", "viz_bridge")
    extra = {s: list(scene_args) for s in services}
    extra["input"] += ["--seed", "0", "--population"]  # each participant its own operator, from the fitted population
    extra["viz_bridge"] += ["--foxglove-port", "-1", "--https-port", "-1", "--state-dir", str(out / "viz")]
    try:
        with RigProcesses(rig=f"{settings.rig_prefix}{index}x{int(time.time()) % 100000}", lockstep=True,
                          services=services, extra=extra) as procs:
            opts = SessionOptions(rig=procs.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
            with Node("study", opts) as node:
                orch = Orchestrator(node, load_scene(settings.scene) if settings.scene else load_scene(),
                                    max_attempt_s=settings.max_attempt_s)
                orch.wait_ready(settings.ready_timeout_s)
                first_ns = orch.state_stamp_ns()
                try:
                    _serve_participants(node, orch, procs, todo, out, run, lock, on_trial, stop, settings.max_attempt_s)
                finally:
                    with lock:  # the rig's clock: simulated seconds this rig ran
                        run.sim_s += (orch.state_stamp_ns() - first_ns) * 1e-9
                        run.restarts += len(procs.restarts)
    except BaseException as exc:  # reported by run_study
        errors.append(exc)
        stop.set()


def _serve_participants(node: Node, orch: Orchestrator, procs: RigProcesses, todo: "queue.Queue[ParticipantPlan]",
                        out: Path, run: StudyRun, lock: threading.Lock, on_trial: Callable[[dict], None],
                        stop: threading.Event, max_attempt_s: float) -> None:
    """Run participants from ``todo`` on this rig, each with its own recorder, until none is left."""
    participant_pub = node.publisher(Topic.PARTICIPANT)
    while not stop.is_set():
        try:
            plan = todo.get_nowait()
        except queue.Empty:
            return
        # The last participant's recorder gone from the watch first, or its token would pass for this one's.
        _wait(lambda: "recorder" not in orch.alive, 10.0)
        recorder = _Recorder(procs, out / "recordings", plan.participant)
        session = StudySession(node, orch, plan, out / "progress", on_trial=on_trial)
        announce = lambda session=session: participant_pub.put(session.info())  # noqa: E731

        def repair(recorder: _Recorder = recorder, announce: Callable[[], None] = announce) -> None:
            """Return once the recorder's process records every peer of the rig as it is now and
            has everything the study published before (or it is lost with a process that died):
            the one found recording before or the watchdog's next, whichever came first, its
            token going or its process exiting (``_recorder_ready``). The orchestrator calls it
            as it starts to recover from a fault and again once every service is back
            (rig/orchestrator.py): its own check of the recorder is the token, and one that died
            and came back while it waited for the others would pass for one that records. A
            recorder that lived on is checked too: a restarted peer links to it on its own."""
            _recorder_ready(orch, recorder, orch.recover_timeout_s, stop, announce, time.time_ns())

        faults = len(orch.faults)
        try:
            _recorder_ready(orch, recorder, 60.0, stop, announce)
            orch.needed.add("recorder")  # from now on the trials cannot go on without it
            orch.repair = repair
            complete = session.run(stop) and _fill_recording(orch, session, recorder, node, repair,
                                                             faults, stop, max_attempt_s)
        finally:
            orch.needed.discard("recorder")
            orch.repair = None
            recorder.stop()
            with lock:
                run.faults += len(orch.faults) - faults
                run.restarts += recorder.restarts
        if complete:
            with lock:
                run.participants_done.append(plan.participant)


def _fill_recording(orch: Orchestrator, session: StudySession, recorder: _Recorder, node: Node,
                    repair: Callable[[], None], first_fault: int, stop: threading.Event, max_attempt_s: float) -> bool:
    """Before a participant is finished: everything its progress file has (trials, survey answers)
    and the orchestrator's rig faults from ``first_fault`` on are in its recording too, or
    the trial is run again and the answer or fault published again (see the module docstring).
    True when the recording holds them all; False when ``stop`` came first."""
    from services.recorder.measures import RecordedFault, recorded_trials
    from services.recorder.segments import segments_of
    from services.recorder.tables import survey_rows

    plan, progress = session.plan, session.progress
    rounds = {r.index: r for r in plan.rounds}
    looked = 0  # recorder restarts when the recording was last read
    while not stop.is_set():
        repair()  # everything published so far in the recording, or lost with a recorder that died
        if recorder.restarts == looked:
            return True  # no recorder died since the last look: nothing more can be missing
        looked = recorder.restarts
        paths = segments_of(recorder.out, plan.participant)
        found: list[RecordedFault] = []
        trials = {(t.round, t.measures.object): t
                  for t in recorded_trials(paths, max_attempt_s=max_attempt_s, faults=found)}
        answers = {(a.round, a.item): a.response for a in survey_rows(paths)}  # the later of one recorded twice
        known = {(tuple(f.fault.trial_ids), f.fault.service, f.fault.fault_ns) for f in found}
        rerun = [key for key in progress.trials if key not in trials or not trials[key].complete]
        resend = [(r, item, response) for r, items in progress.surveys.items() for item, response in items.items()
                  if answers.get((r, item)) != response]
        lost = [f for f in orch.faults[first_fault:] if (tuple(f.trial_ids), f.service, f.fault_ns) not in known]
        if not (rerun or resend or lost):
            continue
        log.warning("%s: a recorder that died lost %s; %s", plan.participant,
                    ", ".join([f"round {r} object {o}" for r, o in rerun]
                              + [f"round {r} item {item}" for r, item, _ in resend]
                              + [f"the fault {f.reason!r}" for f in lost]),
                    "running the trials again, publishing the rest again")
        for r, o in rerun:
            measures = orch.run_trial(o, rounds[r].alpha, plan.seed, r, stop)
            if stop.is_set():
                return False
            progress.add_trial(r, o, dict(measures.as_dict(), participant=plan.participant, condition=plan.condition,
                                          round=r))
        survey_pub, fault_pub = node.publisher(Topic.SURVEY), Publisher(node.session, fault_key(node.rig), block=True)
        for r, item, response in resend:
            survey_pub.put(SurveyResponse(participant=plan.participant, condition=plan.condition,  # type: ignore[arg-type]
                                          alpha=rounds[r].alpha, round=r, item=item, response=response,
                                          simulated=session.simulated))
        for fault in lost:
            fault_pub.put(fault)
    return False


def completed(plans: list[ParticipantPlan], progress_dir: Path) -> dict[str, tuple[int, bool]]:
    """Participant -> (trials completed, whether the participant is complete), from the progress
    files an earlier run left in ``progress_dir``; StudyError if one holds another plan."""
    done: dict[str, tuple[int, bool]] = {}
    for plan in plans:
        path = progress_dir / f"{plan.participant}.progress.jsonl"
        if not path.exists():
            done[plan.participant] = (0, False)
            continue
        try:
            progress = Progress.open(path, plan)
        except ValueError as exc:
            raise StudyError(str(exc)) from None
        complete = (all(progress.done_trial(r.index, o) for r in plan.rounds for o in r.objects)
                    and all(r.index in progress.surveys for r in plan.rounds))
        done[plan.participant] = (len(progress.trials), complete)
    return done


def run_study(settings: StudySettings, out: Path, progress: Callable[[dict], None] | None = None,
              stop: threading.Event | None = None, on_trials_done: Callable[[], None] | None = None) -> StudyRun:
    """Run the simulated study into ``out``; then tables and analysis. ``progress`` is called
    with each completed trial's row, ``on_trials_done`` once the trials are over (before the
    tables and the analysis, which print)."""
    stop = stop or threading.Event()
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_study(settings.study_seed, settings.participants, settings.objects)
    before = completed(plans, out / "progress")
    todo: "queue.Queue[ParticipantPlan]" = queue.Queue()
    for plan in plans:
        if not before[plan.participant][1]:
            todo.put(plan)
    run, lock, errors = StudyRun(), threading.Lock(), []
    run.earlier_trials = sum(n for n, _ in before.values())
    run.participants_done = [p for p, (_, complete) in before.items() if complete]

    def on_trial(row: dict) -> None:
        with lock:
            run.trials += 1
        if progress:
            progress(row)

    t0 = time.monotonic()
    workers = [threading.Thread(target=_rig_worker, args=(i, settings, todo, out, run, lock, on_trial, stop, errors))
               for i in range(min(settings.rigs, todo.qsize()))]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    run.wall_s = time.monotonic() - t0
    if on_trials_done:
        on_trials_done()
    if errors:
        if isinstance(errors[0], (StudyError, RigNotReady)):
            raise StudyError(f"{errors[0]} (progress kept in {out / 'progress'}; run the same command again "
                             "to resume)") from errors[0]
        raise errors[0]
    if stop.is_set():
        return run
    run.participants_done.sort(key=[p.participant for p in plans].index)
    trials, surveys, faults = out / "trials.csv", out / "surveys.csv", out / "faults.csv"
    write_tables(out / "recordings", trials, surveys, settings.max_attempt_s, faults)
    run.files = {"trials.csv": trials, "surveys.csv": surveys, "faults.csv": faults}
    analyse(plans, out, run)
    return run


def analyse(plans: list[ParticipantPlan], out: Path, run: StudyRun) -> None:
    """Run the analysis on ``out``'s trials.csv and surveys.csv (files and note into ``run``);
    with a condition nobody is in, only the note. StudyError if the analysis fails."""
    missing = [c for c in CONDITIONS if c not in {p.condition for p in plans}]
    code, message = run_analysis(out / "trials.csv", out / "surveys.csv", out)
    if code == 0:
        run.files.update({name: out / name for name in ("results.md", "results.json", "figure.png", "figure.pdf")})
    elif code == 2 and missing:  # too few participants: not a failure of the study
        n = len(plans)
        run.note = (f"not analysed: the analysis needs at least one participant in every condition, and "
                    f"{n} participant{'s' if n > 1 else ''} leave{'' if n > 1 else 's'} "
                    f"{' and '.join(repr(c) for c in missing)} without one. The analysis says:\n"
                    f"  {message}\n"
                    "Blocks of three participants hold each condition once: the same command with --participants 3 "
                    "or more adds the participants to this --out and analyses them all.")
    else:
        raise StudyError(f"the analysis failed (exit {code}): {message}")


def write_tables(recordings: Path, trials: Path, surveys: Path, max_attempt_s: float = 60.0,
                 faults: Path | None = None) -> list[str]:
    """trials.csv and surveys.csv (and, given ``faults``, faults.csv: the trials the rig
    interrupted) from the recordings in ``recordings`` alone (the replay of
    ``services.recorder.tables``), one row per (participant, round, object) and per
    (participant, round, item): of a trial or an answer recorded twice (run again after a kill
    that fell between its end and the progress file) the later is kept, in its place. Returns
    a line for each one dropped."""
    from services.recorder.measures import RecordedFault, recorded_trials
    from services.recorder.segments import expand_recordings
    from services.recorder.tables import survey_rows, write_faults, write_surveys, write_trials

    kept_trials: dict[tuple, object] = {}
    kept_answers: dict[tuple, object] = {}
    dropped: list[str] = []
    groups = expand_recordings([recordings]) if recordings.is_dir() else {}
    interrupted: list[RecordedFault] = []
    for participant, paths in groups.items():
        for trial in recorded_trials(paths, max_attempt_s=max_attempt_s, faults=interrupted):
            key = (trial.participant, trial.round, trial.measures.object)
            if kept_trials.pop(key, None) is not None:
                dropped.append(f"{key[0]} round {key[1]} object {key[2]}: recorded twice, the later kept")
            kept_trials[key] = trial
        for answer in survey_rows(paths):
            key = (answer.participant, answer.round, answer.item)
            if kept_answers.pop(key, None) is not None:
                dropped.append(f"{key[0]} round {key[1]} survey item {key[2]}: recorded twice, the later kept")
            kept_answers[key] = answer
    write_trials(trials, kept_trials.values())
    write_surveys(surveys, kept_answers.values())
    if faults is not None:
        write_faults(faults, interrupted)
    for line in dropped:
        print(f"rig study: {line}", file=sys.stderr)
    return dropped


def run_analysis(trials: Path, surveys: Path, out: Path) -> tuple[int, str]:
    """``python -m analysis TRIALS SURVEYS --out OUT``: its results table goes to standard output,
    its notes (and a traceback, if it crashed) to standard error. Returns (its exit status, its
    error message: the analysis' own line when it exited 2 on its input, e.g. a condition with
    nobody in it; "" when it succeeded)."""
    sys.stdout.flush()  # what this process printed comes before the analysis' table
    proc = spawn([sys.executable, "-m", "analysis", str(trials), str(surveys), "--out", str(out)], cwd=ROOT,
                 env=dict(os.environ, PYTHONPATH=str(ROOT)), stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate()
    prefix = "analysis: error: "
    lines = err.splitlines()
    errors = [line.removeprefix(prefix) for line in lines if line.startswith(prefix)]
    for line in lines:  # the error line is the caller's to show, in its own words around it
        if proc.returncode != 2 or not line.startswith(prefix):
            print(line, file=sys.stderr)
    sys.stderr.flush()
    if proc.returncode == 0:
        return 0, ""
    last = next((line for line in reversed(lines) if line.strip()), "")
    return proc.returncode, (errors[-1] if errors else last) or f"python -m analysis exited {proc.returncode}"
