"""The simulated study with the rig's cores wired in one process (``rig study --inprocess``).

The same protocol as ``rig/study.py`` (``plan_study``: conditions, round orders, object orders,
seeds), the same trials (``rig.inprocess.run_attempts``: the services' cores, the viz bridge's
included, stepped as the lockstep rig steps them, each attempt's operator from its own seed), the
same survey model (``round_answers``), the same participant-relative trial ids, the same tables
(``trials.csv``, ``surveys.csv``, ``faults.csv``: written by the recorder's table writers) and the
same analysis; but no zenoh, no processes per service and no recordings. With determinism as the
rig's contract (docs/simulated-studies.md, "Determinism, the contract"), its tables equal the
multi-process study's for the same study seed, which makes it the reference that study is checked
against, and the fast way to run many studies. Trials are independent (each a function of its
settings alone), so they run in ``workers`` processes side by side (default: one per core), and
are put back in protocol order.
"""

from __future__ import annotations

import functools
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

from common.messages import Scene
from common.scene import load_scene
from rig.inprocess import TrialRun, TrialSettings, run_attempts
from rig.study import StudyRun, StudySettings, analyse
from services.input import population
from services.input.population import Population
from services.recorder.measures import RecordedTrial
from services.recorder.tables import write_faults, write_surveys, write_trials
from services.study.protocol import ParticipantPlan, plan_study
from services.study.survey_model import round_answers

__all__ = ["run_inprocess_study", "run_participant"]


def run_participant(
    plan: ParticipantPlan,
    max_attempt_s: float = 60.0,
    scene_path: str | None = None,
    people: Population = population.FITTED,
) -> tuple[list[RecordedTrial], list[dict], float]:
    """One participant's whole session in this process: its trials in protocol order, its survey
    answers after each round (rows of ``write_surveys``), and the simulated seconds it took. The
    operator is participant ``plan.seed`` of ``people`` (default: the fitted population)."""
    runs = [_trial((plan, rnd, obj, max_attempt_s, scene_path, people)) for rnd, obj in plan.trials()]
    return _session(plan, runs)


def _trial(job: tuple) -> TrialRun:
    """One trial of a participant (its attempts numbered from 1: ``_session`` numbers them as the
    rig does): job = (plan, round, object, max_attempt_s, scene path[, population]). A trial is a
    function of its settings alone (the rig's determinism contract), so the trials of a study can
    run in any order, on any worker."""
    plan, rnd, obj, max_attempt_s, scene_path, *rest = job
    people: Population = rest[0] if rest else population.FITTED
    settings = TrialSettings(
        obj, rnd.alpha, plan.seed, plan.condition, max_attempt_s, round=rnd.index, operator=people.draw(plan.seed)
    )
    return run_attempts(_scene(scene_path), settings)


@functools.cache
def _scene(path: str | None) -> Scene:
    return load_scene(path) if path else load_scene()


def _session(plan: ParticipantPlan, runs: list[TrialRun]) -> tuple[list[RecordedTrial], list[dict], float]:
    """A participant's table rows from its trials' runs (in protocol order): trial ids from the
    participant's first on, one per attempt, as the rig numbers them; the survey answers after
    each round from that round's measures (``round_answers``, as the study runner asks them)."""
    trials: list[RecordedTrial] = []
    answers: list[dict] = []
    next_id = plan.first_trial_id
    runs_left = iter(runs)
    for rnd in plan.rounds:
        rows = []
        for _obj in rnd.objects:
            run = next(runs_left)
            ids = tuple(range(next_id, next_id + len(run.trial_ids)))
            next_id += len(ids)
            trials.append(RecordedTrial(plan.participant, plan.condition, rnd.index, ids, run.measures))
            rows.append(
                dict(run.measures.as_dict(), participant=plan.participant, condition=plan.condition, round=rnd.index)
            )
        for item, response in round_answers(plan.seed, rnd.index, rnd.alpha, rows).items():
            answers.append(
                dict(
                    participant=plan.participant,
                    condition=plan.condition,
                    alpha=rnd.alpha,
                    item=item,
                    response=response,
                )
            )
    return trials, answers, sum(r.sim_s for r in runs)


def run_inprocess_study(
    settings: StudySettings, out: Path, workers: int | None = None, progress: Callable[[dict], None] | None = None
) -> StudyRun:
    """Run the simulated study in process into ``out`` (tables, then the analysis). ``progress``
    is called with each trial's row, a participant at a time, as each participant completes."""
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_study(settings.study_seed, settings.participants, settings.objects)
    workers = max(1, min(workers or os.cpu_count() or 1, len(plans)))
    run = StudyRun()
    t0 = time.monotonic()
    results: dict[str, tuple[list[RecordedTrial], list[dict], float]] = {}
    # One job a trial, in protocol order (each participant's long alpha-0 round first): the
    # workers stay busy to the end, where whole participants as jobs left one core idle.
    people = population.FITTED
    if settings.population:  # rig study --population FILE
        from services.input.population_file import load_population

        people = load_population(settings.population)
    jobs = [
        (plan, rnd, obj, settings.max_attempt_s, settings.scene, people) for plan in plans for rnd, obj in plan.trials()
    ]
    with ProcessPoolExecutor(workers) as pool:
        runs = iter(pool.map(_trial, jobs, chunksize=2))
        for plan in plans:
            result = results[plan.participant] = _session(plan, [next(runs) for _ in plan.trials()])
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
