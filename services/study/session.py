"""One participant's session on a live rig: the protocol's rounds, trials and surveys, resumable.

The session announces the participant (``ParticipantInfo`` on ``study/participant``, so the
recorder knows whom it records), then for each round: ``round_start`` (with the round's alpha),
each object of the round in its order through the Orchestrator (the trial's letter, the
four-failure skip, the reset after a success), ``round_end``, and the surveys, each answer a
``SurveyResponse`` on ``study/survey``. Who answers: the simulated participant's model (no
``answer`` and no ``survey``), an ``Answerer`` (the terminal prompt), or a ``RoundSurvey`` that
may wait and be stopped (the web page: services/study/web_survey.py); a survey stopped before it
was answered records nothing, and the resumed session asks it again. Each completed trial and
survey goes to the progress file before the next begins, so a session killed at any point resumes
at the first trial it had not completed, and no trial is recorded twice or lost in its tables.
A rig fault (a service went away: services/study/orchestrator.py runs the trial again once the rig is back)
is a ``fault`` line of the progress file; the survey's answers are published only once every
service the study needs (its recorder included) is there.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Callable, Protocol

from common.context import RigFault
from common.keys import Topic
from common.messages import ParticipantInfo, SurveyResponse, TrialEvent
from common.service import Node
from services.study.experimenter import Experimenter
from services.study.orchestrator import SKIPPED_BY_EXPERIMENTER, Orchestrator
from services.study.progress import Progress
from services.study.protocol import ParticipantPlan, Round
from services.study.status import StatusBoard
from services.study.survey_model import round_answers

__all__ = ["StudySession", "Answerer", "RoundSurvey"]

log = logging.getLogger("sc.study")

#: Asks the surveys of one round: (alpha, the round's trial measures) -> item -> response 1..5,
#: or None when stopped first.
Answerer = Callable[[float, list[dict]], dict[str, int] | None]


class RoundSurvey(Protocol):
    """Asks the surveys of one round, waiting as long as it takes: (the round, its trial
    measures, the session's stop event) -> item -> response 1..5, or None when stopped first."""

    def __call__(self, rnd: Round, trials: list[dict], stop: threading.Event, /) -> dict[str, int] | None: ...


class StudySession:
    """Runs ``plan`` on the rig of ``orchestrator``; progress kept in ``out_dir``."""

    def __init__(
        self,
        node: Node,
        orchestrator: Orchestrator,
        plan: ParticipantPlan,
        out_dir: Path,
        answer: Answerer | None = None,
        on_trial: Callable[[dict], None] | None = None,
        survey: RoundSurvey | None = None,
        experimenter: Experimenter | None = None,
        board: StatusBoard | None = None,
        practice_s: float = 0.0,
        confirm_trials: bool = False,
    ) -> None:
        if answer is not None and survey is not None:
            raise ValueError("survey: give either answer or survey, not both")
        self.node, self.orch, self.plan = node, orchestrator, plan
        self.simulated = answer is None and survey is None
        self.answer: Answerer | None = answer
        self.survey: RoundSurvey = survey or self._answer_round

        self.on_trial = on_trial
        #: A person's session: the experimenter's console paces it (tutorial and practice first,
        #: each round on their word) and ``board`` tells the console and the pages where it is.
        self.experimenter, self.board = experimenter, board
        self.practice_s, self.confirm_trials = practice_s, confirm_trials
        self._phase = "starting"  # the phase a resume returns to
        if experimenter is not None:
            experimenter.on_hold = lambda paused: self._show(phase="paused" if paused else self._phase)
        self.progress = Progress.open(out_dir / f"{plan.participant}.progress.jsonl", plan)
        self._info = node.publisher(Topic.PARTICIPANT)
        self._surveys = node.publisher(Topic.SURVEY)
        self._events = node.publisher(Topic.TRIAL_EVENT)
        orchestrator.condition = plan.condition
        orchestrator.participant = self.info()
        orchestrator.on_fault = self._on_fault
        if board is not None:
            orchestrator.on_progress = lambda pr: board.update(
                publish=False, attempt=pr.attempt, elapsed_s=round(pr.sim_time_s, 2)
            )

    def _on_fault(self, fault: RigFault) -> None:
        """A trial (or the time between two) the rig interrupted: in the progress file too."""
        again = fault.trial_ids and not fault.reason.startswith(SKIPPED_BY_EXPERIMENTER)
        log.warning(
            "%s: rig fault (%s); %s",
            self.plan.participant,
            fault.reason,
            "the trial runs again from its start" if again else "the session goes on",
        )
        self.progress.add_fault(
            {
                "round": fault.round,
                "object": fault.object,
                "trial_ids": fault.trial_ids,
                "attempt": fault.attempt,
                "service": fault.service,
                "reason": fault.reason,
            }
        )

    def _answer_round(self, rnd, trials: list[dict], _stop: threading.Event) -> dict[str, int] | None:
        if self.answer is not None:
            return self.answer(rnd.alpha, trials)
        # The simulated participant: seeded per round, so a resumed session answers exactly as
        # an uninterrupted one would.
        return round_answers(self.plan.seed, rnd.index, rnd.alpha, trials)

    def info(self) -> ParticipantInfo:
        p = self.plan
        return ParticipantInfo(
            participant=p.participant,
            condition=p.condition,
            alphas=p.alphas,
            seed=p.seed,
            study_seed=p.study_seed,
            simulated=self.simulated,
        )

    def _show(self, **fields) -> None:
        if fields.get("phase", "paused") != "paused":
            self._phase = fields["phase"]
        if self.board is not None:
            last = self.experimenter.last_action if self.experimenter is not None else ""
            self.board.update(trials_done=len(self.progress.trials), last_action=last, **fields)

    def _await(self, kind: str, stop: threading.Event, **fields) -> bool:
        """Wait for the experimenter's ``kind`` press (none without a console); False when stopped."""
        if self.experimenter is None:
            return not stop.is_set()
        self._show(**{"phase": "waiting", **fields, "waiting_for": kind})
        ok = self.experimenter.wait_for(kind) and self.experimenter.wait_resumed()
        self._show(waiting_for="")
        return ok

    def _practice(self, stop: threading.Event) -> bool:
        """The tutorial, then the practice period (once: a resumed session goes on to the rounds)."""
        if self.experimenter is None or self.practice_s <= 0 or self.progress.practice_s is not None:
            return True
        self._show(phase="tutorial")
        if not self._await("start_practice", stop, phase="tutorial"):
            return False
        self._show(phase="practice", practice_left_s=self.practice_s)
        board = self.board
        practised = self.orch.run_practice(
            self.practice_s,
            stop,
            self.experimenter.practice_ended,
            on_tick=(lambda left: board.update(publish=False, practice_left_s=round(left, 1))) if board else None,
        )
        if stop.is_set():
            return False  # practice again on resume
        self.progress.add_practice(practised)
        self._show(phase="waiting", practice_left_s=0.0)
        log.info("%s: practice over after %.0f s", self.plan.participant, practised)
        return True

    def run(self, stop: threading.Event | None = None) -> bool:
        """Run what is left of the plan; True when the participant is complete (False: stopped)."""
        stop = stop or threading.Event()
        p = self.plan
        self.orch.number_trials_from(p.first_trial_id)
        self._info.put(self.info())
        done = len(self.progress.trials)
        if done:
            log.info("%s: resuming after %d completed trials", p.participant, done)
        if not self._practice(stop):
            return False
        for rnd in p.rounds:
            if stop.is_set():
                return False
            if all(self.progress.done_trial(rnd.index, o) for o in rnd.objects) and rnd.index in self.progress.surveys:
                continue
            if not self._await("start_round", stop, round=rnd.index, alpha=rnd.alpha, object=""):
                return False
            self._round_event("round_start", rnd.index, rnd.alpha)
            for obj in rnd.objects:
                if self.progress.done_trial(rnd.index, obj):
                    continue
                if self.confirm_trials and not self._await("start_trial", stop, object=obj):
                    return False
                if self.experimenter is not None and not self.experimenter.wait_resumed():
                    return False
                self._show(phase="trial", round=rnd.index, alpha=rnd.alpha, object=obj, attempt=1, elapsed_s=0.0)
                measures = self.orch.run_trial(obj, rnd.alpha, p.seed, rnd.index, stop)
                if stop.is_set():
                    return False  # interrupted mid-grasp: not a completed trial; it runs again
                row = dict(measures.as_dict(), participant=p.participant, condition=p.condition, round=rnd.index)
                self.progress.add_trial(rnd.index, obj, row)
                if self.on_trial:
                    self.on_trial(row)
            self._round_event("round_end", rnd.index, rnd.alpha)
            if rnd.index not in self.progress.surveys:
                trials = [self.progress.trials[(rnd.index, o)] for o in rnd.objects]
                self._show(phase="survey", object="", attempt=0, elapsed_s=0.0)
                answers = self.survey(rnd, trials, stop)
                if answers is None or not self.orch.ensure_whole(stop, "before the survey's answers"):
                    return False  # stopped before the survey was answered: it is asked again on resume
                for item, response in answers.items():
                    self._surveys.put(
                        SurveyResponse(
                            participant=p.participant,
                            condition=p.condition,
                            alpha=rnd.alpha,
                            round=rnd.index,
                            item=item,
                            response=response,
                            simulated=self.simulated,
                        )
                    )
                self.progress.add_survey(rnd.index, answers)
        self._show(phase="done", object="", attempt=0, elapsed_s=0.0)
        return True

    def _round_event(self, kind: str, round_: int, alpha: float) -> None:
        self._events.put(TrialEvent(kind=kind, round=round_, alpha=alpha, condition=self.plan.condition))  # type: ignore[arg-type]
