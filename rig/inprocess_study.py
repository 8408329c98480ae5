"""The simulated study with the rig's cores wired in one process (``rig study --inprocess``).

The same protocol as ``rig/study.py`` (``plan_study``: conditions, round orders, object orders,
seeds), the same trials (``rig.inprocess.run_attempts``: the services' cores, the viz bridge's
included, stepped as the lockstep rig steps them, each attempt's operator from its own seed), the
same survey model (``round_answers``), the same participant-relative trial ids, the same tables
(``trials.csv``, ``surveys.csv``, ``faults.csv``: written by the recorder's table writers) and the
same analysis; but no zenoh, no processes per service and no recordings. With determinism as the
rig's contract (README, "Determinism"), its tables equal the multi-process study's for the same
study seed, which makes it the reference that study is checked against, and the fast way to run
many studies. Participants are independent, so they run in ``workers`` processes side by side
(default: one per core).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

from common.scene import load_scene
from rig.inprocess import TrialSettings, run_attempts
from rig.study import StudyRun, StudySettings, analyse
from services.input import population
from services.recorder.measures import RecordedTrial
from services.recorder.tables import write_faults, write_surveys, write_trials
from services.study.protocol import ParticipantPlan, plan_study
from services.study.survey_model import round_answers

__all__ = ["run_inprocess_study", "run_participant"]


def run_participant(plan: ParticipantPlan, max_attempt_s: float = 60.0,
                    scene_path: str | None = None) -> tuple[list[RecordedTrial], list[dict], float]:
    """One participant's whole session: its trials in protocol order, its survey answers after
    each round (rows of ``write_surveys``), and the simulated seconds it took."""
    scene = load_scene(scene_path) if scene_path else load_scene()
    operator = population.draw(plan.seed)
    trials: list[RecordedTrial] = []
    answers: list[dict] = []
    next_id, sim_s = plan.first_trial_id, 0.0
    for rnd in plan.rounds:
        rows = []
        for obj in rnd.objects:
            settings = TrialSettings(obj, rnd.alpha, plan.seed, plan.condition, max_attempt_s, round=rnd.index,
                                     operator=operator)
            run = run_attempts(scene, settings, next_id)
            next_id += len(run.trial_ids)
            sim_s += run.sim_s
            trials.append(RecordedTrial(plan.participant, plan.condition, rnd.index, run.trial_ids, run.measures))
            rows.append(dict(run.measures.as_dict(), participant=plan.participant, condition=plan.condition,
                             round=rnd.index))
        for item, response in round_answers(plan.seed, rnd.index, rnd.alpha, rows).items():
            answers.append(dict(participant=plan.participant, condition=plan.condition, alpha=rnd.alpha,
                                item=item, response=response))
    return trials, answers, sim_s


def _job(args: tuple[ParticipantPlan, float, str | None]) -> tuple[list[RecordedTrial], list[dict], float]:
    return run_participant(*args)


def run_inprocess_study(settings: StudySettings, out: Path, workers: int | None = None,
                        progress: Callable[[dict], None] | None = None) -> StudyRun:
    """Run the simulated study in process into ``out`` (tables, then the analysis). ``progress``
    is called with each participant's trial rows as the participant completes."""
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_study(settings.study_seed, settings.participants, settings.objects)
    workers = max(1, min(workers or os.cpu_count() or 1, len(plans)))
    run = StudyRun()
    t0 = time.monotonic()
    results: dict[str, tuple[list[RecordedTrial], list[dict], float]] = {}
    jobs = [(plan, settings.max_attempt_s, settings.scene) for plan in plans]
    with ProcessPoolExecutor(workers) as pool:
        for plan, result in zip(plans, pool.map(_job, jobs)):
            results[plan.participant] = result
            run.trials += len(result[0])
            run.sim_s += result[2]
            run.participants_done.append(plan.participant)
            if progress:
                for trial in result[0]:
                    progress(dict(trial.measures.as_dict(), participant=trial.participant, round=trial.round))
    run.wall_s = time.monotonic() - t0
    # Rows in the order the recordings' tables have them: participants by name, each in run order.
    order = sorted(results)
    trials, surveys, faults = out / "trials.csv", out / "surveys.csv", out / "faults.csv"
    write_trials(trials, [t for p in order for t in results[p][0]])
    write_surveys(surveys, [a for p in order for a in results[p][1]])
    write_faults(faults, [])
    run.files = {"trials.csv": trials, "surveys.csv": surveys, "faults.csv": faults}
    analyse(plans, out, run)
    return run
