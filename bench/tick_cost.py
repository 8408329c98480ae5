"""CPU cost per simulated tick of each core in the in-process study (rig/inprocess.py).

    .venv/bin/python bench/tick_cost.py [--participants 3] [--study-seed 0] [--trials N]

Runs the first ``--participants`` participants of the study plan (``plan_study``; three give
one per condition), each with ``run_participant`` as ``rig study --inprocess`` runs it (its
first ``--trials`` trials if given), in this one process, and charges the CPU time (``time.thread_time_ns``) of every
call into a core
to that core: the simulator (``ArmSim.step`` and ``reset``), the arbiter, inference, the
simulated operator (``command`` and ``see``: the headset view is its input) and the viz core
(``IntentHolograms``'s inputs, ``changes`` and ``keyframe``). "loop" is the rest of
``run_attempts`` (message copies, TrialLog). The timers themselves cost about a microsecond
per call, 10-30 us a tick, charged partly to the cores; the "total (untimed)" row is the same
workload's process CPU time in a second run without them.

Prints one table: per core, CPU microseconds per tick and its share. CPU time, not wall time,
so a shared machine's load moves it little; run it before and after a change in the same
session (e.g. from a copy of the old tree) to compare.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: this checkout first

from rig.inprocess_study import run_participant  # noqa: E402
from services.arbiter.arbiter import Arbiter  # noqa: E402
from services.inference.estimator import GoalEstimator  # noqa: E402
from services.input.simulated import SimulatedOperator  # noqa: E402
from services.robot_sim.sim import ArmSim  # noqa: E402
from services.study.protocol import ParticipantPlan, Round, plan_study  # noqa: E402
from services.viz_bridge.holograms import IntentHolograms  # noqa: E402

#: (core, class, methods) charged to that core.
CORES = (
    ("robot_sim", ArmSim, ("step", "reset")),
    ("arbiter", Arbiter, ("step", "reset")),
    ("inference", GoalEstimator, ("observe", "reset")),
    ("operator", SimulatedOperator, ("command", "see", "instruct")),
    ("viz", IntentHolograms, ("on_trial", "on_state", "on_plan", "on_grasp", "changes", "keyframe")),
)


def _first_trials(plan: ParticipantPlan, trials: int | None) -> ParticipantPlan:
    """``plan`` cut to its first ``trials`` trials (None: all), rounds left empty dropped."""
    if trials is None:
        return plan
    rounds: list[Round] = []
    for rnd in plan.rounds:
        objects = rnd.objects[: max(0, trials - sum(len(r.objects) for r in rounds))]
        if objects:
            rounds.append(dataclasses.replace(rnd, objects=objects))
    return dataclasses.replace(plan, rounds=tuple(rounds))


def _workload(participants: int, study_seed: int, trials: int | None) -> None:
    """The study's first ``participants`` participants, each as ``rig study --inprocess`` runs one."""
    for plan in plan_study(study_seed, participants)[:participants]:
        run_participant(_first_trials(plan, trials))


def _instrument(spent: dict[str, int]) -> None:
    """Wrap every core method of CORES so that its CPU time adds to ``spent[core]`` (a call
    nested in another core's is charged to the inner core only); ``spent["ticks"]`` counts
    the simulator's steps and resets (each is one tick)."""
    stack: list[str] = []
    clock = time.thread_time_ns

    def timed(core: str, method):
        def wrapper(*args, **kwargs):
            start = clock()
            stack.append(core)
            try:
                return method(*args, **kwargs)
            finally:
                stack.pop()
                took = clock() - start
                spent[core] += took
                if stack:
                    spent[stack[-1]] -= took

        return wrapper

    def counted(method):
        def wrapper(*args, **kwargs):
            spent["ticks"] += 1
            return method(*args, **kwargs)

        return wrapper

    for core, cls, methods in CORES:
        for name in methods:
            setattr(cls, name, timed(core, getattr(cls, name)))
    # Methods wrapped to count the sim's calls (the bench's own instrumentation; mypy allows no method assignment).
    ArmSim.step, ArmSim.reset = counted(ArmSim.step), counted(ArmSim.reset)  # type: ignore[method-assign]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=3)
    ap.add_argument("--study-seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=None, help="first N trials of each participant (default: all 16)")
    args = ap.parse_args(argv)

    start = time.process_time_ns()
    _workload(args.participants, args.study_seed, args.trials)
    untimed = time.process_time_ns() - start

    spent: dict[str, int] = defaultdict(int)
    _instrument(spent)
    start = time.thread_time_ns()
    _workload(args.participants, args.study_seed, args.trials)
    timed_total = time.thread_time_ns() - start
    ticks = spent.pop("ticks")
    spent["loop"] = timed_total - sum(spent.values())

    print(f"{ticks} ticks ({args.participants} participants, study seed {args.study_seed})")
    print(f"{'core':<18}{'us/tick':>10}{'share':>8}")
    for core in [c[0] for c in CORES] + ["loop"]:
        print(f"{core:<18}{spent[core] / 1e3 / ticks:>10.1f}{spent[core] / timed_total:>8.1%}")
    print(f"{'total (timed)':<18}{timed_total / 1e3 / ticks:>10.1f}")
    print(f"{'total (untimed)':<18}{untimed / 1e3 / ticks:>10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
