"""The per-trial measures from a recording alone, by the live orchestrator's rules.

``TrialReplay`` is fed the recorded messages in recorded order and hands them to the same
``rig.measures.TrialLog`` that ``rig.orchestrator.Orchestrator`` uses, under the same conditions:

- a trial (one ``run_trial``: one object until it is grasped or skipped) opens with a
  ``trial_start`` of ``attempt`` 0; each further attempt is a ``trial_start`` with a new
  trial_id and ``attempt`` = the failed grasps so far (an announcement repeated unchanged, same
  trial_id and stamp, is the same one); it ends with ``trial_end`` or ``skip``, whose
  ``attempt`` is the final failure count (this is how a failure the orchestrator counted for
  an attempt that ran out of time, which no message says, is recovered);
- RobotStates of the attempt's trial_id go to ``on_state``; Beliefs and GraspEvents of the
  attempt's trial_id go to ``on_belief`` / ``on_grasp``, in recorded order; after the trial's end
  nothing does, except the success grasp the end reports if it is recorded after the end;
- a UserCommand that answers a state (``state_seq``: the simulated operator, lockstep) goes to
  ``on_user`` iff that state is one of the attempt's (its trial_id), and only once a later state
  has been recorded: robot_sim publishes a state's grasp events before its next state, so by
  then the success it may follow is known (``TrialLog`` counts nothing after the success). A
  command with no ``state_seq`` (a person's gamepad or keyboard) goes to ``on_user`` once a
  state of the attempt has been recorded, as the orchestrator does.

So the replay decides by what the messages say, not by which of two publishers' messages reached
the recorder first. The live orchestrator decides by arrival: it counts a UserCommand iff it
arrives after the attempt's first state and before the success grasp event. Where those agree
(almost every tick), live and recorded measures are equal field by field; where they do not, the
live count is off by the boundary command: the answer to the attempt's first state arriving
before that state (not counted live), or the answer to the success state arriving before the
grasp event (counted live), one input tick each, both seen on the 2-core development machine in
about one trial in three (tests/test_recorder_live.py checks that every difference is exactly
one of those). Between attempts of one trial (after a failed grasp) the orchestrator likewise
counts by arrival the few commands sent while it announces the next attempt.

``TrialMeasures.seed`` is not in any trial message: the replay takes ParticipantInfo's ``seed``
when the recording holds one, else ``seed`` (0, what ``run_trial`` defaults to).
A trial is ``complete`` when every message from its first trial_start to its end is in the
recording: False when a segment boundary (a recorder restart) or a cut falls inside it.
A trial without an end (the recording or the orchestrator stopped first) is not reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from common import messages as m
from common.keys import Topic
from rig.measures import TrialLog, TrialMeasures
from services.recorder.read import SegmentInfo, messages
from services.recorder.recording import channel_of

__all__ = ["RecordedTrial", "TrialReplay", "recorded_trials", "MEASURE_TOPICS"]

_ParticipantInfo = getattr(m, "ParticipantInfo", None)
#: The channels the replay reads.
MEASURE_TOPICS = tuple(channel_of(t) for t in (Topic.TRIAL_EVENT, Topic.ROBOT_STATE, Topic.USER_COMMAND,
                                                Topic.BELIEF, Topic.GRASP_EVENT)) + tuple(
    channel_of(t) for t in Topic if t.name == "PARTICIPANT")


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


class TrialReplay:
    """Feeds recorded messages to TrialLogs as the orchestrator does (see the module docstring).
    ``trace``: keep (trial_id, seq) of every UserCommand handed to a TrialLog in ``fed``."""

    def __init__(self, participant: str = "", seed: int = 0, trace: bool = False) -> None:
        self.participant, self.seed = participant, seed
        self.trials: list[RecordedTrial] = []
        self.unfinished = 0  # trials opened and never ended (abandoned, or cut off)
        self.fed: list[tuple[int, int]] | None = [] if trace else None
        self._log: TrialLog | None = None
        self._start: m.TrialEvent | None = None
        self._end: m.TrialEvent | None = None  # the trial ended, waiting for its grasp event
        self._trial_id = 0
        self._ids: list[int] = []
        self._started = False  # a state of the attempt's trial_id has been seen
        self._state_trial: dict[int, int] = {}  # seq -> trial_id of the states seen during this trial
        self._held: list[m.UserCommand] = []  # commands answering a state, until their fate is known
        self._complete = True
        self._announcement: tuple[int, int] | None = None

    def gap(self) -> None:
        """Messages may be missing here (a new segment starts, or the last one was cut)."""
        if self._log is not None:
            self._complete = False

    def feed(self, msg: object) -> None:
        if isinstance(msg, m.TrialEvent):
            self._on_event(msg)
        elif _ParticipantInfo is not None and isinstance(msg, _ParticipantInfo):
            self.participant, self.seed = msg.participant, msg.seed
        elif self._log is None:
            return
        elif self._end is not None:  # ended: only the grasp the end reports may still be on its way
            if isinstance(msg, m.GraspEvent) and msg.trial_id == self._trial_id:
                self._log.on_grasp(msg)
                if self._log.done:
                    self._close()
        elif isinstance(msg, m.RobotState):
            self._state_trial[msg.seq] = msg.trial_id
            self._release(msg.seq)
            if msg.trial_id == self._trial_id:
                self._log.on_state(msg)
                self._started = True
        elif isinstance(msg, m.UserCommand):
            if msg.state_seq > 0:
                self._held.append(msg)
            elif self._started:
                self._user(msg)
        elif isinstance(msg, m.Belief):
            if msg.trial_id == self._trial_id:
                self._log.on_belief(msg)
        elif isinstance(msg, m.GraspEvent):
            if msg.trial_id == self._trial_id:
                self._log.on_grasp(msg)

    def _user(self, cmd: m.UserCommand) -> None:
        self._log.on_user(cmd)  # type: ignore[union-attr]
        if self.fed is not None and self._log.success_ns is None:  # type: ignore[union-attr]
            self.fed.append((self._trial_id, cmd.seq))

    def _release(self, before_seq: int | None = None) -> None:
        """Hand over the held commands answering states older than ``before_seq`` (all if None).
        A command that answers a state counts iff that state is of the attempt (its trial_id);
        it is handed over once a later state has been
        seen, because robot_sim publishes a state's grasp events before the next state, so by
        then the success it may come after is known (TrialLog ignores commands after it)."""
        keep = []
        for cmd in self._held:
            if before_seq is not None and cmd.state_seq >= before_seq:
                keep.append(cmd)
            elif self._state_trial.get(cmd.state_seq) == self._trial_id:
                self._user(cmd)
        self._held = keep

    def _on_event(self, event: m.TrialEvent) -> None:
        if event.kind == "trial_start":
            announcement = (event.trial_id, event.stamp_ns)
            if announcement == self._announcement:
                return  # the orchestrator repeated it until every service acknowledged
            self._announcement = announcement
            if self._end is not None:
                self._close()
            log, start = self._log, self._start
            same_trial = (log is not None and start is not None and event.attempt > 0
                          and (event.object, event.round, event.alpha) == (start.object, start.round, start.alpha))
            if not same_trial:
                if log is not None:
                    self.unfinished += 1
                self._log = TrialLog(event.object or "", event.alpha, self.seed)  # type: ignore[arg-type]
                self._start, self._ids, self._complete = event, [], True
                self._state_trial, self._held = {}, []
            else:
                self._release()  # what arrived before the next attempt was announced is the last one's
            self._log.failures = event.attempt  # type: ignore[union-attr]
            self._trial_id, self._started = event.trial_id, False
            self._ids.append(event.trial_id)
        elif event.kind in ("trial_end", "skip") and self._log is not None and self._end is None:
            self._release()
            self._end = event
            if not event.success or self._log.done:
                self._close()
        elif self._end is not None:
            self._close()

    def _close(self) -> None:
        """Finish the ended trial: its measures with the failures the end event reports."""
        log, end, start = self._log, self._end, self._start
        assert log is not None and end is not None and start is not None
        log.failures = end.attempt
        if end.success is not None and end.success != log.done:
            self._complete = False  # the recording lacks the grasp the orchestrator saw
        self.trials.append(RecordedTrial(self.participant, start.condition, start.round, tuple(self._ids),
                                         log.measures(), self._complete))
        self._log, self._start, self._end, self._held, self._state_trial = None, None, None, [], {}

    def finish(self) -> list[RecordedTrial]:
        if self._end is not None:
            self._close()
        if self._log is not None:
            self.unfinished += 1
            self._log = None
        return self.trials


def recorded_trials(paths: Iterable[Path | str], participant: str = "", seed: int = 0,
                    infos: list[SegmentInfo] | None = None) -> list[RecordedTrial]:
    """The finished trials of one participant's segments ``paths`` (in order), by replay.
    ``participant`` defaults to the one the first segment was recorded for."""
    infos = infos if infos is not None else []
    replay = TrialReplay(participant, seed)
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
    return replay.trials
