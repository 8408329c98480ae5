"""The participant's recorder on a study's rig: kept running, checked to be recording, and its
recording made whole (rig/study.py's "Faults" paragraph says why each part is there).

- ``Recorder``: ``python -m services.recorder`` for one participant, restarted by a watchdog
  whenever its process exits unasked;
- ``recorder_ready``: wait until the process running now (or the watchdog's next) records every
  peer of the rig and the study, however its liveliness token going and its process exiting
  interleave; a process whose token went while it hangs on is killed;
- ``fill_recording``: before a participant is finished, run again or publish again what a killed
  recorder lost.
"""

from __future__ import annotations

import io
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from common.context import fault_key
from common.keys import Topic
from common.messages import SurveyResponse
from common.service import Node, Publisher
from rig.launcher import NOT_RESTARTED, ROOT, RigProcesses, spawn

if TYPE_CHECKING:
    from services.study.orchestrator import Orchestrator
    from services.study.session import StudySession

__all__ = ["StudyError", "Recorder", "recorder_ready", "fill_recording", "run_recorded", "wait", "RECORDER_HANG_S"]

log = logging.getLogger("sc.study")


class StudyError(RuntimeError):
    """The study cannot go on (a rig that does not come up, a progress file of another study, an
    analysis that fails): its message is for the person running it; progress is kept."""


class Recorder:
    """``python -m services.recorder`` for one participant on one rig (a separate process), kept
    running by a watchdog thread: whenever the process exits before ``stop`` (a crash, a SIGKILL;
    not an exit 0 or 2, ``rig.launcher.NOT_RESTARTED``) it is started again, after the launcher's
    backoff and at most its ``max_restarts`` times, and writes the participant's next segment.
    The watchdog is the only thread that waits for the process (``Popen.poll`` answers None while
    another thread waits): the others read ``returncode``. Whether the process running now records
    every peer is ``recorder_ready``'s to find out (``recording``)."""

    def __init__(self, procs: RigProcesses, out: Path, participant: str) -> None:
        self.out, self.participant = out, participant
        self.log = procs.log_dir / f"recorder-{participant}.log"
        self._cmd = [
            sys.executable,
            "-m",
            "services.recorder",
            "--rig",
            procs.rig,
            "--connect",
            procs.endpoint,
            "--listen",
            "tcp/127.0.0.1:0",
            "--out",
            str(out),
            "--participant",
            participant,
        ]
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
            return spawn(
                self._cmd,
                cwd=ROOT,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1"),
            ), earlier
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
        self._topics: dict[int, str] = {}
        self.path, self._offset = path, 0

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
            opcode, length = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
            end = pos + 9 + length
            if end > len(data):
                break
            if opcode == Opcode.CHUNK:  # every message and channel is in a chunk (the recorder's writer)
                try:
                    chunk = Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9 : end])))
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
#: The study itself publishes nothing all the time: ``recorder_ready`` publishes the
#: participant's ParticipantInfo at every look and waits for one of those too.
RECORDER_HEARS = (Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.BELIEF, Topic.ROBOT_COMMAND)
#: How long (s) a recorder whose liveliness token went away may run on before it is killed (and
#: the watchdog starts the next): a SIGKILLed process' links close, and its token goes, just
#: before its exit can be seen; one that hangs (stopped, say) loses its token once its zenoh
#: lease runs out.
RECORDER_HANG_S = 2.0


def wait(condition: Callable[[], bool], timeout: float, every: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= end:
            return False
        time.sleep(every)
    return True


def recorder_ready(
    orch: Orchestrator,
    recorder: Recorder,
    timeout: float,
    stop: threading.Event,
    announce: Callable[[], object],
    since_ns: int = 0,
) -> None:
    """Wait until the recorder's process (the one running now, or the watchdog's next) is up and
    records every peer of the rig (see ``RECORDER_HEARS``) and the study: its liveliness token,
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

    wanted = {channel_of(t) for t in RECORDER_HEARS} | {channel_of(Topic.PARTICIPANT)}
    end = time.monotonic() + timeout
    seen: set[str] = set()
    pid, gone_at = 0, None
    while not stop.is_set():
        proc, _ = recorder.current()
        if recorder.exit_code is not None:
            raise StudyError(
                f"the recorder of {recorder.participant} exited with {recorder.exit_code} and was "
                f"not restarted ({recorder.restarts} restarts already; log in {recorder.log})"
            )
        if proc.pid != pid:
            pid, seen, gone_at = proc.pid, set(), None
        token = "recorder" in orch.alive
        if proc.returncode is None and token:
            gone_at = None
            announce()
            tail = recorder.tail()
            if tail is not None:
                seen.update(
                    topic
                    for topic, _, publish_ns in tail.read(since_ns)
                    if topic in wanted and (topic != channel_of(Topic.PARTICIPANT) or publish_ns >= since_ns)
                )
            if seen >= wanted:
                recorder.recording = pid
                return
        elif proc.returncode is None and pid == recorder.recording:  # its token went: exiting (SIGKILL), or hung
            gone_at = gone_at or time.monotonic()
            if time.monotonic() - gone_at > RECORDER_HANG_S:
                log.warning(
                    "%s: the recorder's token went away %g s ago and its process %d runs on; killed",
                    recorder.participant,
                    RECORDER_HANG_S,
                    proc.pid,
                )
                proc.kill()
                gone_at = None
        if time.monotonic() >= end:
            missing = ", ".join(sorted(wanted - seen))
            raise StudyError(
                f"the recorder of {recorder.participant} did not come up within {timeout:g} s"
                + (f" (nothing recorded on {missing})" if token else "")
                + f" (log in {recorder.log})"
            )
        time.sleep(0.1)


def fill_recording(
    orch: Orchestrator,
    session: StudySession,
    recorder: Recorder,
    node: Node,
    repair: Callable[[], None],
    first_fault: int,
    stop: threading.Event,
    max_attempt_s: float,
) -> bool:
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
        trials = {
            (t.round, t.measures.object): t for t in recorded_trials(paths, max_attempt_s=max_attempt_s, faults=found)
        }
        answers = {(a.round, a.item): a.response for a in survey_rows(paths)}  # the later of one recorded twice
        known = {(tuple(f.fault.trial_ids), f.fault.service, f.fault.fault_ns) for f in found}
        rerun = [key for key in progress.trials if key not in trials or not trials[key].complete]
        resend = [
            (r, item, response)
            for r, items in progress.surveys.items()
            for item, response in items.items()
            if answers.get((r, item)) != response
        ]
        lost = [f for f in orch.faults[first_fault:] if (tuple(f.trial_ids), f.service, f.fault_ns) not in known]
        if not (rerun or resend or lost):
            continue
        log.warning(
            "%s: a recorder that died lost %s; %s",
            plan.participant,
            ", ".join(
                [f"round {r} object {o}" for r, o in rerun]
                + [f"round {r} item {item}" for r, item, _ in resend]
                + [f"the fault {f.reason!r}" for f in lost]
            ),
            "running the trials again, publishing the rest again",
        )
        for r, o in rerun:
            measures = orch.run_trial(o, rounds[r].alpha, plan.seed, r, stop)
            if stop.is_set():
                return False
            progress.add_trial(
                r, o, dict(measures.as_dict(), participant=plan.participant, condition=plan.condition, round=r)
            )
        survey_pub, fault_pub = node.publisher(Topic.SURVEY), Publisher(node.session, fault_key(node.rig), block=True)
        for r, item, response in resend:
            survey_pub.put(
                SurveyResponse(
                    participant=plan.participant,
                    condition=plan.condition,
                    alpha=rounds[r].alpha,
                    round=r,
                    item=item,
                    response=response,
                    simulated=session.simulated,
                )
            )
        for fault in lost:
            fault_pub.put(fault)
    return False


def run_recorded(
    node: Node,
    orch: Orchestrator,
    procs: RigProcesses,
    session: StudySession,
    out: Path,
    stop: threading.Event,
    max_attempt_s: float,
    recorders: list | None = None,
) -> bool:
    """Run ``session`` with its participant's own recorder (writing into ``out``), kept whole as
    the module docstring says: the orchestrator cannot go on without it, waits for it to record
    again after a fault (``repair``), and before the participant is finished, what a recorder
    that died lost is run or published again. True when the participant is complete; the
    recorder (for its restarts) goes into ``recorders`` as soon as it is started."""
    participant_pub = node.publisher(Topic.PARTICIPANT)
    announce = lambda: participant_pub.put(session.info())  # noqa: E731
    # The last participant's recorder gone from the watch first, or its token would pass for this one's.
    wait(lambda: "recorder" not in orch.alive, 10.0)
    recorder = Recorder(procs, out, session.plan.participant)
    if recorders is not None:
        recorders.append(recorder)

    def repair() -> None:
        """Return once the recorder's process records every peer of the rig as it is now and
        has everything the study published before (or it is lost with a process that died):
        the one found recording before or the watchdog's next, whichever came first, its
        token going or its process exiting (``recorder_ready``). The orchestrator calls it
        as it starts to recover from a fault and again once every service is back
        (services/study/orchestrator.py): its own check of the recorder is the token, and one that died
        and came back while it waited for the others would pass for one that records. A
        recorder that lived on is checked too: a restarted peer links to it on its own."""
        recorder_ready(orch, recorder, orch.recover_timeout_s, stop, announce, time.time_ns())

    faults = len(orch.faults)
    try:
        recorder_ready(orch, recorder, 60.0, stop, announce)
        orch.needed.add("recorder")  # from now on the trials cannot go on without it
        orch.repair = repair
        complete = session.run(stop) and fill_recording(
            orch, session, recorder, node, repair, faults, stop, max_attempt_s
        )
    finally:
        orch.needed.discard("recorder")
        orch.repair = None
        recorder.stop()
    return complete
