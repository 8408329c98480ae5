"""Throughput of the simulated study on the multi-process rig: simulated seconds per wall second
and trials per minute, with one rig and with several side by side (the ratio is what the extra
rigs buy on this machine), and the projected time of the full 27-participant study; with
``--inprocess``, the same study with the cores in process (``rig study --inprocess``), timed in
the same run, its ratio to the multi-process study, and whether the two wrote the same tables.

    .venv/bin/python bench/study.py [--participants 6] [--rigs 1,2] [--objects A,B,C,D] [--inprocess]
    .venv/bin/python bench/study.py --participants 27 --rigs 2 --inprocess   # the full study both ways, timed
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.table import Row  # noqa: E402
from common.runtime import one_zenoh_thread  # noqa: E402
from rig.inprocess_study import run_inprocess_study  # noqa: E402
from rig.study import StudyRun, StudySettings, run_study  # noqa: E402

FULL_STUDY_TRIALS = 27 * 4 * 4  # participants x rounds x objects
#: The full study's simulated time (s) on the default scene, as measured (docs/performance.md, Measured: the
#: rig's count, attempts' spans included), and the wall time it should take (s): 27 participants
#: in 15 minutes on this machine.
FULL_STUDY_SIM_S, FULL_STUDY_WALL_S = 4236.0, 900.0


def measure(
    participants: int,
    rigs: int,
    objects: tuple[str, ...],
    study_seed: int = 0,
    progress: Callable[[dict], None] | None = None,
    tables: dict[str, str] | None = None,
) -> StudyRun:
    """One simulated study, lockstep, into a temporary folder (the recordings are not kept);
    ``progress`` is called with each completed trial's row; ``tables`` gets the text of
    trials.csv and surveys.csv."""
    one_zenoh_thread()  # as `python -m rig study` does (before this process's first zenoh session)
    with tempfile.TemporaryDirectory() as tmp:
        run = run_study(
            StudySettings(participants=participants, study_seed=study_seed, rigs=rigs, objects=objects),
            Path(tmp),
            progress=progress,
        )
        _keep_tables(Path(tmp), tables)
        return run


def measure_inprocess(
    participants: int, objects: tuple[str, ...], study_seed: int = 0, tables: dict[str, str] | None = None
) -> StudyRun:
    """The same study with the cores in process (one worker per core), timed alike."""
    with tempfile.TemporaryDirectory() as tmp:
        run = run_inprocess_study(
            StudySettings(participants=participants, study_seed=study_seed, objects=objects), Path(tmp)
        )  # its wall_s counts the worker processes' start-up, as the rig's its own
        _keep_tables(Path(tmp), tables)
        return run


def _keep_tables(out: Path, tables: dict[str, str] | None) -> None:
    if tables is not None:
        for name in ("trials.csv", "surveys.csv"):
            tables[name] = (out / name).read_text() if (out / name).exists() else ""


def run(quick: bool) -> list[Row]:
    """The suite's rows: the in-process study of 27 participants (``rig study --inprocess
    --participants 27``, timed whole: workers, trials, tables, analysis and figure; with --quick
    the small study's time, projected), and simulated seconds per wall second of a short study on
    the multi-process rig (two rigs, each participant a recorder of its own), start-up included;
    the in-process study's ratio to it is of the two throughputs, measured in this run."""
    participants, rigs, objects = (1, 1, ("A",)) if quick else (2, 2, ("A", "B"))
    done_at: list[float] = []  # when each trial completed: the rate once the rigs are up
    rig_tables: dict[str, str] = {}
    ip_tables: dict[str, str] = {}
    run = measure(
        participants, rigs, objects, progress=lambda _row: done_at.append(time.monotonic()), tables=rig_tables
    )
    if run.trials == 0 or run.sim_s <= 0.0:
        raise RuntimeError(f"the study ran no trial ({run.note or 'no note'})")
    steady = 60.0 * (len(done_at) - 1) / (done_at[-1] - done_at[0]) if len(done_at) > 1 else run.trials_per_minute
    small = measure_inprocess(participants, objects, tables=ip_tables)
    same = "the same tables as the rig's" if ip_tables == rig_tables else "OTHER TABLES than the rig's"
    if quick:  # the small study's time per trial, over the full study's trials
        cores = os.cpu_count() or 1
        full, full_s, how = (
            small,
            small.wall_s * FULL_STUDY_TRIALS / small.trials * min(participants, cores) / cores,
            "projected from the small study (--quick)",
        )
    else:
        t0 = time.monotonic()
        full = measure_inprocess(27, ("A", "B", "C", "D"))
        full_s, how = time.monotonic() - t0, f"{full.trials} trials, {full.sim_s:.0f} sim s, timed whole"
    return [
        Row(
            "in-process study",
            full_s,
            "s (27 participants)",
            target=90.0,
            baseline=f"x{full.sim_per_wall / run.sim_per_wall:.1f} the rig's sim s / wall s (row below); "
            f"the row below's study in process: {same}",
            note=f"{how}; bench/study.py --participants 27 --rigs 2 --inprocess times the rig's full study too",
        ),
        Row(
            "lockstep study throughput",
            run.sim_per_wall,
            "sim s / wall s",
            target=round(FULL_STUDY_SIM_S / FULL_STUDY_WALL_S, 2),
            at_least=True,
            baseline=f"{run.trials_per_minute:.1f} trials/min, {steady:.1f} after the first trial: the full "
            f"study (432 trials) in ~{FULL_STUDY_TRIALS / steady:.0f} min (aim 15 min)",
            note=f"{rigs} rig(s), {participants} participant(s) x 4 rounds x {len(objects)} object(s): "
            f"{run.trials} trials, {run.sim_s:.0f} sim s in {run.wall_s:.0f} s, start-up included",
        ),
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--participants", type=int, default=6, help="participants per run (default 6)")
    ap.add_argument("--rigs", default="1,2", help="rig counts to compare (default 1,2)")
    ap.add_argument("--objects", default="A,B,C,D", help="objects per round (default A,B,C,D)")
    ap.add_argument("--study-seed", type=int, default=0)
    ap.add_argument(
        "--inprocess",
        action="store_true",
        help="also run the study with the cores in process, timed in the same run, and compare the tables",
    )
    args = ap.parse_args()
    objects = tuple(o for o in args.objects.split(",") if o)
    base = None
    rig_tables: dict[str, str] = {}
    print(f"simulated study, {args.participants} participants x 4 rounds x {len(objects)} objects, lockstep")
    for rigs in [int(r) for r in args.rigs.split(",")]:
        run = measure(args.participants, rigs, objects, args.study_seed, tables=rig_tables)
        base = base or run
        full_min = FULL_STUDY_TRIALS / run.trials_per_minute if run.trials_per_minute else float("inf")
        print(
            f"  {rigs} rig(s): {run.trials} trials in {run.wall_s:6.1f} s wall, {run.sim_s:7.1f} s simulated: "
            f"{run.sim_per_wall:5.2f} sim s / wall s, {run.trials_per_minute:5.1f} trials/min "
            f"({run.trials_per_minute / base.trials_per_minute:4.2f}x one rig); 27 participants would take "
            f"{full_min:5.1f} min"
        )
    if args.inprocess and base is not None:
        ip_tables: dict[str, str] = {}
        inproc = measure_inprocess(args.participants, objects, args.study_seed, tables=ip_tables)
        print(
            f"  in process: {inproc.trials} trials in {inproc.wall_s:6.1f} s wall "
            f"(x{run.wall_s / inproc.wall_s:.1f} the last rig run's speed); tables "
            f"{'identical to' if ip_tables == rig_tables else 'DIFFERENT from'} the rig's"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
