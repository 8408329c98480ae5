"""Throughput of the simulated study on the multi-process rig: simulated seconds per wall second
and trials per minute, with one rig and with several side by side (the ratio is what the extra
rigs buy on this machine), and the projected time of the full 27-participant study.

    .venv/bin/python bench/study.py [--participants 6] [--rigs 1,2] [--objects A,B,C,D]
    .venv/bin/python bench/study.py --participants 27 --rigs 3      # the full study, timed
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.table import Row  # noqa: E402
from common.runtime import one_zenoh_thread  # noqa: E402
from rig.study import StudyRun, StudySettings, run_study  # noqa: E402

FULL_STUDY_TRIALS = 27 * 4 * 4  # participants x rounds x objects
#: The full study's simulated time (s) on the default scene, as measured (README, Measured), and
#: the wall time it should take (s): 27 participants in 15 minutes on this machine.
FULL_STUDY_SIM_S, FULL_STUDY_WALL_S = 4644.0, 900.0


def measure(participants: int, rigs: int, objects: tuple[str, ...], study_seed: int = 0,
            progress: Callable[[dict], None] | None = None) -> StudyRun:
    """One simulated study, lockstep, into a temporary folder (the recordings are not kept);
    ``progress`` is called with each completed trial's row."""
    one_zenoh_thread()  # as `python -m rig study` does (before this process's first zenoh session)
    with tempfile.TemporaryDirectory() as tmp:
        return run_study(StudySettings(participants=participants, study_seed=study_seed, rigs=rigs, objects=objects),
                         Path(tmp), progress=progress)


def run(quick: bool) -> list[Row]:
    """The suite's row: simulated seconds per wall second of a short study on the study's own
    settings (two rigs, each participant a recorder of its own), start-up included."""
    participants, rigs, objects = (1, 1, ("A",)) if quick else (2, 2, ("A", "B"))
    done_at: list[float] = []  # when each trial completed: the rate once the rigs are up
    run = measure(participants, rigs, objects, progress=lambda _row: done_at.append(time.monotonic()))
    if run.trials == 0 or run.sim_s <= 0.0:
        raise RuntimeError(f"the study ran no trial ({run.note or 'no note'})")
    steady = 60.0 * (len(done_at) - 1) / (done_at[-1] - done_at[0]) if len(done_at) > 1 else run.trials_per_minute
    return [Row("lockstep study throughput", run.sim_per_wall, "sim s / wall s",
                target=round(FULL_STUDY_SIM_S / FULL_STUDY_WALL_S, 2), at_least=True,
                baseline=f"{run.trials_per_minute:.1f} trials/min, {steady:.1f} after the first trial: the full "
                         f"study (432 trials) in ~{FULL_STUDY_TRIALS / steady:.0f} min (aim 15 min)",
                note=f"{rigs} rig(s), {participants} participant(s) x 4 rounds x {len(objects)} object(s): "
                     f"{run.trials} trials, {run.sim_s:.0f} sim s in {run.wall_s:.0f} s, start-up included")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--participants", type=int, default=6, help="participants per run (default 6)")
    ap.add_argument("--rigs", default="1,2", help="rig counts to compare (default 1,2)")
    ap.add_argument("--objects", default="A,B,C,D", help="objects per round (default A,B,C,D)")
    ap.add_argument("--study-seed", type=int, default=0)
    args = ap.parse_args()
    objects = tuple(o for o in args.objects.split(",") if o)
    base = None
    print(f"simulated study, {args.participants} participants x 4 rounds x {len(objects)} objects, lockstep")
    for rigs in [int(r) for r in args.rigs.split(",")]:
        run = measure(args.participants, rigs, objects, args.study_seed)
        base = base or run.trials_per_minute
        full_min = FULL_STUDY_TRIALS / run.trials_per_minute if run.trials_per_minute else float("inf")
        print(f"  {rigs} rig(s): {run.trials} trials in {run.wall_s:6.1f} s wall, {run.sim_s:7.1f} s simulated: "
              f"{run.sim_per_wall:5.2f} sim s / wall s, {run.trials_per_minute:5.1f} trials/min "
              f"({run.trials_per_minute / base:4.2f}x one rig); 27 participants would take {full_min:5.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
