"""The simulated study: N simulated participants through the paper's whole protocol on the real
multi-process rig (lockstep: deterministic, faster than real time), each participant recorded
to its own MCAP, then the tables from the recordings alone and the analysis.

Participants are dealt to ``rigs`` rigs that run side by side (each its own processes and
``--rig`` namespace), a participant at a time per rig; every rig has robot_sim, inference,
arbiter, the simulated operator, the viz bridge (no viewers: the operator sees its holograms) and
a recorder started for each participant. Progress files make a rerun with the same ``--out``
resume every participant where it stopped.

Layout of ``out``: ``recordings/participant-PNN.mcap``, ``progress/PNN.progress.jsonl``,
``trials.csv``, ``surveys.csv``, and the analysis' ``results.md``, ``results.json``,
``figure.png``, ``figure.pdf``.
"""

from __future__ import annotations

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

from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import ROOT, RigProcesses
from rig.orchestrator import Orchestrator
from services.study.protocol import ParticipantPlan, plan_study
from services.study.session import StudySession

__all__ = ["StudySettings", "StudyRun", "run_study"]


@dataclass(frozen=True)
class StudySettings:
    participants: int = 27
    study_seed: int = 0
    rigs: int = 2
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


@dataclass
class StudyRun:
    """What a run did: wall time, simulated time, trials, and the files it wrote."""

    wall_s: float = 0.0
    sim_s: float = 0.0
    trials: int = 0
    participants_done: list[str] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def sim_per_wall(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s else 0.0

    @property
    def trials_per_minute(self) -> float:
        return 60.0 * self.trials / self.wall_s if self.wall_s else 0.0


class _Recorder:
    """``python -m services.recorder`` for one participant on one rig (a separate process)."""

    def __init__(self, procs: RigProcesses, out: Path, participant: str) -> None:
        cmd = [sys.executable, "-m", "services.recorder", "--rig", procs.rig, "--connect", procs.endpoint,
               "--listen", "tcp/127.0.0.1:0", "--out", str(out), "--participant", participant]
        log = open(procs.log_dir / f"recorder-{participant}.log", "w")
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1"))
        log.close()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


def _recorder_alive(orch: Orchestrator, timeout: float) -> bool:
    """Wait for the recorder's liveliness token, on the orchestrator's own watch of the rig
    (one liveliness subscriber per rig, not one more per participant)."""
    end = time.monotonic() + timeout
    while "recorder" not in orch.alive:
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)
    return True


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
                    _serve_participants(node, orch, procs, todo, out, run, lock, on_trial, stop)
                finally:
                    with lock:  # the rig's clock: simulated seconds this rig ran
                        run.sim_s += (orch.state_stamp_ns() - first_ns) * 1e-9
    except BaseException as exc:  # reported by run_study
        errors.append(exc)
        stop.set()


def _serve_participants(node: Node, orch: Orchestrator, procs: RigProcesses, todo: "queue.Queue[ParticipantPlan]",
                        out: Path, run: StudyRun, lock: threading.Lock, on_trial: Callable[[dict], None],
                        stop: threading.Event) -> None:
    """Run participants from ``todo`` on this rig, each with its own recorder, until none is left."""
    while not stop.is_set():
        try:
            plan = todo.get_nowait()
        except queue.Empty:
            return
        recorder = _Recorder(procs, out / "recordings", plan.participant)
        try:
            if not _recorder_alive(orch, 30.0):
                raise RuntimeError(f"the recorder of {plan.participant} did not come up "
                                   f"(log in {procs.log_dir})")
            session = StudySession(node, orch, plan, out / "progress", on_trial=on_trial)
            complete = session.run(stop)
        finally:
            recorder.stop()
        if complete:
            with lock:
                run.participants_done.append(plan.participant)


def run_study(settings: StudySettings, out: Path, progress: Callable[[dict], None] | None = None,
              stop: threading.Event | None = None) -> StudyRun:
    """Run the simulated study into ``out``; then tables and analysis. ``progress`` is called
    with each completed trial's row."""
    stop = stop or threading.Event()
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_study(settings.study_seed, settings.participants, settings.objects)
    todo: "queue.Queue[ParticipantPlan]" = queue.Queue()
    for plan in plans:
        todo.put(plan)
    run, lock, errors = StudyRun(), threading.Lock(), []

    def on_trial(row: dict) -> None:
        with lock:
            run.trials += 1
        if progress:
            progress(row)

    t0 = time.monotonic()
    workers = [threading.Thread(target=_rig_worker, args=(i, settings, todo, out, run, lock, on_trial, stop, errors))
               for i in range(min(settings.rigs, len(plans)))]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    run.wall_s = time.monotonic() - t0
    if errors:
        raise errors[0]
    if stop.is_set():
        return run
    run.files = _tables_and_analysis(out)
    return run


def _tables_and_analysis(out: Path) -> dict[str, Path]:
    """trials.csv and surveys.csv from the recordings alone, then ``python -m analysis``."""
    from services.recorder.tables import tables_from_recordings

    recordings = sorted((out / "recordings").glob("participant-*.mcap"))
    trials, surveys = out / "trials.csv", out / "surveys.csv"
    tables_from_recordings(recordings, trials, surveys)
    subprocess.run([sys.executable, "-m", "analysis", str(trials), str(surveys), "--out", str(out)], cwd=ROOT,
                   check=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return {name: out / name for name in ("trials.csv", "surveys.csv", "results.md", "results.json",
                                          "figure.png", "figure.pdf")}
