"""The per-trial measures from a recording alone, by the live orchestrator's rules.

``TrialReplay`` is fed the recorded messages in recorded order and hands them to the same
``common.measures.TrialLog`` that ``services.study.orchestrator.Orchestrator`` uses, under the same conditions:

- a trial (one ``run_trial``: one object until it is grasped or skipped) opens with a
  ``trial_start`` of ``attempt`` 0; each further attempt is a ``trial_start`` with a new
  trial_id and ``attempt`` = the failed grasps so far (an announcement repeated unchanged, same
  trial_id and stamp, is the same one); it ends with ``trial_end`` or ``skip``, whose
  ``attempt`` is the final failure count (this is how a failure the orchestrator counted for
  an attempt that ran out of time, which no message says, is recovered);
- RobotStates of the attempt's trial_id go to ``on_state``; GraspEvents of the attempt's trial_id
  to ``on_grasp``, Beliefs of any of the trial's attempts to ``on_belief``, in recorded order; after the trial's end
  nothing does, except the success grasp the end reports if it is recorded after the end;
- UserCommands go through the orchestrator's own ``common.measures.CommandGate``, fed every state,
  command and grasp event of the trial: a command that answers a state (``state_seq``: the
  simulated operator) counts iff that state is one of an attempt's and before the attempt's end
  (its success or failure, or its timeout, ``max_attempt_s`` after its first state: give the
  study's ``--max-attempt`` when it was not the default 60 s), decided once a later state has
  been recorded; one with no ``state_seq`` (a person's gamepad or keyboard) counts by arrival,
  after the attempt's first state and before its end, as the orchestrator counts it.

So the replay, like the orchestrator, decides by what the messages say, not by which of two
publishers' messages reached it first: the answer to an attempt's first state recorded before
that state (counted), the answer to the last state before a reset recorded after the first state
of the new attempt (not counted), the answer to the success state recorded before the grasp
event (not counted) are decided exactly as live, and so are the ticks between a failed attempt
and the next (an attempt's ticks end at its failed grasp or timeout, not when the orchestrator
gets round to announcing the next one). Live and recorded measures are equal field by field
(tests/test_recorder_live.py).
What the two can still disagree on is a command that reaches the orchestrator only after it
ended the trial (it is not counted live) yet reaches the recorder before the trial_end.

``TrialMeasures.seed`` is not in any trial message: the replay takes ParticipantInfo's ``seed``
when the recording holds one, else ``seed`` (0, what ``run_trial`` defaults to).
A trial is ``complete`` when every message from its first trial_start to its end is in the
recording: False when a segment boundary (a recorder restart) or a cut falls inside it.
A trial without an end (the recording or the orchestrator stopped first) is not reported.

A ``RigFault`` (common/context.py: the rig failed during a trial, which the orchestrator then
runs again from its start) ends the open trial without a row: it is kept in ``faults`` as a
``RecordedFault``, and the trial's row is the one of its run again. The fault is published once
the rig is whole again, so a recorder that was itself the service lost records it in its new
segment, after the cut.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from common import messages as m
from common.context import RigFault
from common.keys import Topic
from common.measures import CommandGate, TrialLog, TrialMeasures
from services.recorder.read import SegmentInfo, messages
from services.recorder.recording import EXTRA_CHANNELS, channel_of

__all__ = ["RecordedTrial", "RecordedFault", "TrialReplay", "recorded_trials", "MEASURE_TOPICS"]

_ParticipantInfo = getattr(m, "ParticipantInfo", None)
#: The channels the replay reads.
MEASURE_TOPICS = (
    tuple(
        channel_of(t)
        for t in (Topic.TRIAL_EVENT, Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.BELIEF, Topic.GRASP_EVENT)
    )
    + tuple(channel_of(t) for t in Topic if t.name == "PARTICIPANT")
    + tuple(c for c, cls in EXTRA_CHANNELS.items() if cls is RigFault)
)


@dataclass(frozen=True)
class RecordedTrial:
    """One finished trial of a recording: who, in which condition and round, its trial ids
    (one per attempt), and its measures."""

    participant: str
    condition: str
    round: int
    trial_ids: tuple[int, ...]
    measures: TrialMeasures
    complete: bool = True


@dataclass(frozen=True)
class RecordedFault:
    """A trial the rig interrupted (a ``RigFault``): who, and the fault as recorded."""

    participant: str
    fault: RigFault


class TrialReplay:
    """Feeds recorded messages to TrialLogs as the orchestrator does (see the module docstring).
    ``trace``: keep (trial_id, seq) of every UserCommand handed to a TrialLog in ``fed``
    (trial_id: the attempt running when it was counted). ``max_attempt_s``: the orchestrator's."""

    def __init__(
        self, participant: str = "", seed: int = 0, trace: bool = False, max_attempt_s: float | None = 60.0
    ) -> None:
        self.participant, self.seed, self.max_attempt_s = participant, seed, max_attempt_s
        self.trials: list[RecordedTrial] = []
        self.faults: list[RecordedFault] = []  # trials the rig interrupted (each run again)
        self.unfinished = 0  # trials opened and never ended (abandoned, or cut off)
        self.fed: list[tuple[int, int]] | None = [] if trace else None
        self._log: TrialLog | None = None
        self._start: m.TrialEvent | None = None
        self._end: m.TrialEvent | None = None  # the trial ended, waiting for its grasp event
        self._trial_id = 0
        self._ids: list[int] = []
        self._gate = CommandGate(max_attempt_s)
        self._complete = True
        self._announcement: tuple[int, int] | None = None

    def gap(self) -> None:
        """Messages may be missing here (a new segment starts, or the last one was cut)."""
        if self._log is not None:
            self._complete = False

    def feed(self, msg: object) -> None:
        if isinstance(msg, m.TrialEvent):
            self._on_event(msg)
        elif isinstance(msg, RigFault):
            self._on_fault(msg)
        elif _ParticipantInfo is not None and isinstance(msg, _ParticipantInfo):
            self.participant, self.seed = msg.participant, msg.seed
        elif self._log is None:
            return
        elif self._end is not None:  # ended: only the grasp the end reports may still be on its way
            if isinstance(msg, m.GraspEvent) and msg.trial_id == self._trial_id:
                self._gate.on_grasp(msg)
                self._log.on_grasp(msg)
                if self._log.done:
                    self._close()
        elif isinstance(msg, m.RobotState):
            released = self._gate.on_state(msg)
            if msg.trial_id == self._trial_id:
                self._log.on_state(msg)
            self._count(released)
        elif isinstance(msg, m.UserCommand):
            self._count(self._gate.on_user(msg))
        elif isinstance(msg, m.Belief):
            if msg.trial_id in self._ids:  # any attempt's: TrialLog decides by stamps
                self._log.on_belief(msg)
        elif isinstance(msg, m.GraspEvent):
            self._gate.on_grasp(msg)
            if msg.trial_id == self._trial_id:
                self._log.on_grasp(msg)

    def _count(self, cmds: list[m.UserCommand]) -> None:
        for cmd in cmds:
            self._log.on_counted_user(cmd)  # type: ignore[union-attr]
            if self.fed is not None:
                self.fed.append((self._trial_id, cmd.seq))

    def _on_event(self, event: m.TrialEvent) -> None:
        if event.kind == "trial_start":
            announcement = (event.trial_id, event.stamp_ns)
            if announcement == self._announcement:
                return  # the orchestrator repeated it until every service acknowledged
            self._announcement = announcement
            if self._end is not None:
                self._close()
            log, start = self._log, self._start
            same_trial = (
                log is not None
                and start is not None
                and event.attempt > 0
                and (event.object, event.round, event.alpha) == (start.object, start.round, start.alpha)
            )
            if not same_trial:
                if log is not None:
                    self.unfinished += 1
                self._log = TrialLog(event.object or "", event.alpha, self.seed)  # type: ignore[arg-type]
                self._start, self._ids, self._complete = event, [], True
                self._gate = CommandGate(self.max_attempt_s, pauses=self._log.pauses)
            self._log.failures = event.attempt  # type: ignore[union-attr]
            self._trial_id = event.trial_id
            self._gate.start(event.trial_id)
            self._ids.append(event.trial_id)
        elif event.kind in ("trial_end", "skip") and self._log is not None and self._end is None:
            self._end = event
            if not event.success or self._log.done:
                self._close()
        elif event.kind in ("pause", "resume"):
            if self._log is not None and self._end is None:  # the experimenter held the trial: its clock stops
                pauses = self._log.pauses
                (pauses.pause if event.kind == "pause" else pauses.resume)(event.stamp_ns)
        elif self._end is not None:
            self._close()

    def _on_fault(self, fault: RigFault) -> None:
        """The open trial was interrupted by the rig: no row for it (its run again has one)."""
        if self._end is not None:  # it ended before the fault: a trial of its own
            self._close()
        self.faults.append(RecordedFault(self.participant, fault))
        self._log, self._start, self._end, self._announcement = None, None, None, None

    def _close(self) -> None:
        """Finish the ended trial: its measures with the failures the end event reports."""
        log, end, start = self._log, self._end, self._start
        assert log is not None and end is not None and start is not None
        self._count(self._gate.release_all())  # as the orchestrator does once it ends the trial
        log.failures = end.attempt
        if end.success is not None and end.success != log.done:
            self._complete = False  # the recording lacks the grasp the orchestrator saw
        self.trials.append(
            RecordedTrial(
                self.participant, start.condition, start.round, tuple(self._ids), log.measures(), self._complete
            )
        )
        self._log, self._start, self._end = None, None, None

    def finish(self) -> list[RecordedTrial]:
        if self._end is not None:
            self._close()
        if self._log is not None:
            self.unfinished += 1
            self._log = None
        return self.trials


def recorded_trials(
    paths: Iterable[Path | str],
    participant: str = "",
    seed: int = 0,
    infos: list[SegmentInfo] | None = None,
    max_attempt_s: float | None = 60.0,
    faults: list[RecordedFault] | None = None,
) -> list[RecordedTrial]:
    """The finished trials of one participant's segments ``paths`` (in order), by replay.
    ``participant`` defaults to the one the first segment was recorded for; ``max_attempt_s``
    is the orchestrator's (the study's ``--max-attempt``); ``faults`` gets the rig faults."""
    infos = infos if infos is not None else []
    replay = TrialReplay(participant, seed, max_attempt_s=max_attempt_s)
    segment = -1
    for rec, msg in messages(paths, MEASURE_TOPICS, infos):
        if rec.segment != segment:
            if segment >= 0:
                replay.gap()
            segment = rec.segment
            if not replay.participant:
                replay.participant = infos[-1].metadata.get("sc.recording", {}).get("participant", "")
        replay.feed(msg)
    replay.finish()
    if faults is not None:
        faults.extend(replay.faults)
    return replay.trials
