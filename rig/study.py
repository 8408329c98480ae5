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
be whole and runs the trial again from its start (services/study/orchestrator.py). Whole includes the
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

import logging
import os
import queue
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.early_tables import EarlyTables, Fingerprint, fingerprint
from rig.launcher import ROOT, RigProcesses, spawn
from rig.study_recorder import Recorder, StudyError, run_recorded
from services.study.orchestrator import Orchestrator, RigNotReady
from services.study.progress import Progress
from services.study.protocol import CONDITIONS, ParticipantPlan, plan_study
from services.study.session import StudySession

__all__ = [
    "StudySettings",
    "StudyRun",
    "StudyError",
    "run_study",
    "completed",
    "write_tables",
    "analyse",
    "run_analysis",
]

log = logging.getLogger("sc.study")


def default_rigs() -> int:
    """One rig per core this process may use (1..8). A rig's lockstep pipeline keeps about one
    core busy; more rigs than cores only add context switches: on 2 cores, 6 participants took
    183 s on 2 rigs and 212 s on 3 (352 against 424 CPU seconds), the same trials."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return min(8, max(1, cores))


@dataclass(frozen=True)
class StudySettings:
    participants: int = 27
    study_seed: int = 0
    rigs: int = field(default_factory=default_rigs)
    objects: tuple[str, ...] = ("A", "B", "C", "D")
    max_attempt_s: float = 60.0
    scene: str | None = None
    #: A population file (services/input/population_file.py) to draw the participants from
    #: (None: the fitted population, services/input/population.py).
    population: str | None = None
    rig_prefix: str = "study"
    ready_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if not 1 <= self.participants <= 999:
            raise ValueError(f"participants: {self.participants} is outside 1..999")
        if not 1 <= self.rigs <= 8:
            raise ValueError(f"rigs: {self.rigs} is outside 1..8")
        if not self.objects or len(set(self.objects)) != len(self.objects):
            raise ValueError(f"objects: {','.join(self.objects)!r} must name at least one object, each once")
        if self.population:  # a bad file fails here, naming the file and the field, not in a rig's input service
            from services.input.population_file import load_population

            load_population(self.population)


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


def _rig_worker(
    index: int,
    settings: StudySettings,
    todo: "queue.Queue[ParticipantPlan]",
    out: Path,
    run: StudyRun,
    lock: threading.Lock,
    on_trial: Callable[[dict], None],
    stop: threading.Event,
    errors: list[BaseException],
    on_complete: Callable[[str], None],
) -> None:
    scene_args = ["--scene", settings.scene] if settings.scene else []
    services = ("robot_sim", "inference", "arbiter", "input", "viz_bridge")
    extra = {s: list(scene_args) for s in services}
    extra["input"] += ["--seed", "0", "--population"]  # each participant its own operator, from the fitted population
    if settings.population:
        extra["input"] += ["--population-file", str(Path(settings.population).resolve())]  # or from this one
    extra["viz_bridge"] += ["--foxglove-port", "-1", "--https-port", "-1", "--state-dir", str(out / "viz")]
    try:
        with RigProcesses(
            rig=f"{settings.rig_prefix}{index}x{os.getpid()}x{int(time.time()) % 100000}",
            lockstep=True,
            services=services,
            extra=extra,
        ) as procs:
            opts = SessionOptions(rig=procs.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
            with Node("study", opts) as node:
                orch = Orchestrator(
                    node,
                    load_scene(settings.scene) if settings.scene else load_scene(),
                    max_attempt_s=settings.max_attempt_s,
                )
                orch.wait_ready(settings.ready_timeout_s)
                first_ns = orch.state_stamp_ns()
                try:
                    _serve_participants(
                        node, orch, procs, todo, out, run, lock, on_trial, stop, settings.max_attempt_s, on_complete
                    )
                finally:
                    with lock:  # the rig's clock: simulated seconds this rig ran
                        run.sim_s += (orch.state_stamp_ns() - first_ns) * 1e-9
                        run.restarts += len(procs.restarts)
    except BaseException as exc:  # reported by run_study
        errors.append(exc)
        stop.set()


def _serve_participants(
    node: Node,
    orch: Orchestrator,
    procs: RigProcesses,
    todo: "queue.Queue[ParticipantPlan]",
    out: Path,
    run: StudyRun,
    lock: threading.Lock,
    on_trial: Callable[[dict], None],
    stop: threading.Event,
    max_attempt_s: float,
    on_complete: Callable[[str], None],
) -> None:
    """Run participants from ``todo`` on this rig, each with its own recorder, until none is left;
    ``on_complete(participant)`` once one is complete and its recorder stopped."""
    while not stop.is_set():
        try:
            plan = todo.get_nowait()
        except queue.Empty:
            return
        session = StudySession(node, orch, plan, out / "progress", on_trial=on_trial)
        recorders: list[Recorder] = []
        faults = len(orch.faults)
        try:
            complete = run_recorded(node, orch, procs, session, out / "recordings", stop, max_attempt_s, recorders)
        finally:
            with lock:
                run.faults += len(orch.faults) - faults
                run.restarts += sum(r.restarts for r in recorders)
        if complete:
            with lock:
                run.participants_done.append(plan.participant)
            on_complete(plan.participant)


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
        complete = all(progress.done_trial(r.index, o) for r in plan.rounds for o in r.objects) and all(
            r.index in progress.surveys for r in plan.rounds
        )
        done[plan.participant] = (len(progress.trials), complete)
    return done


def run_study(
    settings: StudySettings,
    out: Path,
    progress: Callable[[dict], object] | None = None,
    stop: threading.Event | None = None,
    on_trials_done: Callable[[], None] | None = None,
) -> StudyRun:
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
    errors: list[BaseException] = []
    run, lock = StudyRun(), threading.Lock()
    run.earlier_trials = sum(n for n, _ in before.values())
    run.participants_done = [p for p, (_, complete) in before.items() if complete]

    def on_trial(row: dict) -> None:
        with lock:
            run.trials += 1
        if progress:
            progress(row)

    early = EarlyTables(settings.max_attempt_s)
    try:
        _run_rigs(
            settings,
            todo,
            out,
            run,
            lock,
            on_trial,
            stop,
            errors,
            lambda participant: early.submit(out / "recordings", participant),
        )
        if on_trials_done:
            on_trials_done()
        if errors:
            if isinstance(errors[0], (StudyError, RigNotReady)):
                raise StudyError(
                    f"{errors[0]} (progress kept in {out / 'progress'}; run the same command again to resume)"
                ) from errors[0]
            raise errors[0]
        if stop.is_set():
            return run
        run.participants_done.sort(key=[p.participant for p in plans].index)
        trials, surveys, faults = out / "trials.csv", out / "surveys.csv", out / "faults.csv"
        write_tables(out / "recordings", trials, surveys, settings.max_attempt_s, faults, early=early.results())
    finally:
        early.close()
    run.files = {"trials.csv": trials, "surveys.csv": surveys, "faults.csv": faults}
    analyse(plans, out, run)
    return run


def _run_rigs(
    settings: StudySettings,
    todo: "queue.Queue[ParticipantPlan]",
    out: Path,
    run: StudyRun,
    lock: threading.Lock,
    on_trial: Callable[[dict], None],
    stop: threading.Event,
    errors: list[BaseException],
    on_complete: Callable[[str], None],
) -> None:
    """The rigs side by side, each a thread taking participants from ``todo``, until none is left."""
    t0 = time.monotonic()
    workers = [
        threading.Thread(
            target=_rig_worker, args=(i, settings, todo, out, run, lock, on_trial, stop, errors, on_complete)
        )
        for i in range(min(settings.rigs, todo.qsize()))
    ]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    run.wall_s = time.monotonic() - t0


def analyse(plans: list[ParticipantPlan], out: Path, run: StudyRun) -> None:
    """Run the analysis on ``out``'s trials.csv and surveys.csv (files and note into ``run``);
    with a condition nobody is in, only the note. StudyError if the analysis fails."""
    missing = [c for c in CONDITIONS if c not in {p.condition for p in plans}]
    code, message = run_analysis(out / "trials.csv", out / "surveys.csv", out)
    if code == 0:
        run.files.update({name: out / name for name in ("results.md", "results.json", "figure.png", "figure.pdf")})
    elif code == 2 and missing:  # too few participants: not a failure of the study
        n = len(plans)
        run.note = (
            f"not analysed: the analysis needs at least one participant in every condition, and "
            f"{n} participant{'s' if n > 1 else ''} leave{'' if n > 1 else 's'} "
            f"{' and '.join(repr(c) for c in missing)} without one. The analysis says:\n"
            f"  {message}\n"
            "Blocks of three participants hold each condition once: the same command with --participants 3 "
            "or more adds the participants to this --out and analyses them all."
        )
    else:
        raise StudyError(f"the analysis failed (exit {code}): {message}")


def write_tables(
    recordings: Path,
    trials: Path,
    surveys: Path,
    max_attempt_s: float = 60.0,
    faults: Path | None = None,
    workers: int | None = None,
    early: dict[str, tuple[Fingerprint, tuple[list, list, list]]] | None = None,
) -> list[str]:
    """trials.csv and surveys.csv (and, given ``faults``, faults.csv: the trials the rig
    interrupted) from the recordings in ``recordings`` alone (the replay of
    ``services.recorder.tables``), one row per (participant, round, object) and per
    (participant, round, item): of a trial or an answer recorded twice (run again after a kill
    that fell between its end and the progress file) the later is kept, in its place. Returns
    a line for each one dropped. Participants' recordings are read side by side in ``workers``
    processes (default: one per core): reading is most of the time it takes. ``early``: what
    ``rig.early_tables`` read while the study ran, taken for a participant whose segments are
    still the very files it read (paths, sizes, modification times)."""
    from services.recorder.segments import expand_recordings
    from services.recorder.measures import RecordedTrial
    from services.recorder.tables import read_participant, write_faults, write_surveys, write_trials

    kept_trials: dict[tuple, RecordedTrial] = {}
    kept_answers: dict[tuple, object] = {}
    dropped: list[str] = []
    groups = expand_recordings([recordings]) if recordings.is_dir() else {}
    interrupted: list = []
    early = early or {}
    ready = {p: early[p][1] for p, paths in groups.items() if p in early and early[p][0] == fingerprint(paths)}
    jobs = [(paths, max_attempt_s) for p, paths in groups.items() if p not in ready]
    with ProcessPoolExecutor(max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))) as pool:
        read = iter(pool.map(read_participant, jobs))
        for participant in groups:  # in the participants' order, however each was read
            found, answers, faulted = ready[participant] if participant in ready else next(read)
            interrupted += faulted
            for trial in found:
                key = (trial.participant, trial.round, trial.measures.object)
                if kept_trials.pop(key, None) is not None:
                    dropped.append(f"{key[0]} round {key[1]} object {key[2]}: recorded twice, the later kept")
                kept_trials[key] = trial
            for answer in answers:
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
    proc = spawn(
        [sys.executable, "-m", "analysis", str(trials), str(surveys), "--out", str(out)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdin=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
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
