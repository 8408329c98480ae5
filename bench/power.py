"""rig power's cost: the default power analysis (N = 9, 18, 27, 36; 500 studies each; a pool of 60
per condition) timed end to end, beside what running every study afresh would cost.

    .venv/bin/python -m bench.power            # the figure: about 15-20 min on 2 quiet cores
    .venv/bin/python -m bench.power --quick    # a small run (pool 6, 20 studies): it runs, no figure

The baseline is measured in the same run: the pool's participants' CPU seconds each (from the
run's own child-process CPU time over the participants it simulated, the studies' share taken
out by the studies' own count) times the participants that fresh studies would simulate
(sum of N x studies), over the cores. The aim is the issue's: at most 20 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.table import Row, format_table  # noqa: E402

AIM_MIN = 20.0


def run(quick: bool, keep: str | None = None) -> list[Row]:
    """The row; ``keep``: a folder for the run's results (power.json, the figure), else a temporary one."""
    args = ["--participants", "6,9", "--studies", "20", "--pool", "6", "--objects", "A"] if quick else []
    with tempfile.TemporaryDirectory(prefix="sc-bench-power-") as scratch:
        tmp = keep or scratch
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.monotonic()
        subprocess.run(
            [sys.executable, "-m", "rig", "power", *args, "--out", tmp],
            cwd=ROOT,
            check=True,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdout=sys.stderr,
        )
        wall = time.monotonic() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        summary = json.loads((Path(tmp) / "power.json").read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    s = summary["settings"]
    pool = summary["pool"]["participants"]
    fresh_participants = sum(n * s["studies"] for n in s["participants"])
    cores = os.cpu_count() or 1
    # CPU per pool participant, generously: the whole run's CPU over the pool (the studies' analyses included).
    fresh_min = cpu / pool * fresh_participants / cores / 60
    label = (
        "rig power (N="
        + ",".join(map(str, s["participants"]))
        + f"; {s['studies']} studies; pool {s['pool_per_condition']}/condition)"
    )
    return [
        Row(
            label,
            wall / 60,
            "min",
            target=None if quick else AIM_MIN,
            baseline=f"fresh studies ~{fresh_min:.0f} min, x{fresh_min / (wall / 60):.0f}",
            note=f"{pool} pool participants, {cpu:.0f} CPU s on {cores} cores",
        )
    ]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a small run: it runs, the number is not the figure")
    p.add_argument("--out", default=None, help="keep the run's results here (power.json, power.png); a new folder")
    args = p.parse_args()
    print(format_table(run(args.quick, args.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
