"""Does drawing studies from a pool give the power that fresh studies give? A small grid, both ways.

    .venv/bin/python -m bench.power_vs_fresh                 # N = 6, 60 fresh studies: ~10 min on 2 cores
    .venv/bin/python -m bench.power_vs_fresh --studies 20    # a quicker, rougher look

Fresh: each study's participants are new people (pool_plan of a seed no pool uses, so no two
studies share anyone), each run through the protocol in process, the study analysed by
``rig.power.outcome`` as rig power analyses a drawn one. Pool: ``rig power`` itself (pool of
``--pool`` per condition, the same N, objects and number of studies). Printed per paper test: both
powers with their 95 % intervals and the difference in units of its standard error (binomial
for the fresh studies, the pool's own error for the pool: rig/power/interval.py). The README
(docs/power.md) shows the table of the last run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.power.interval import wilson  # noqa: E402
from rig.power.outcome import PAPER_TESTS, significant, study_outcome  # noqa: E402
from rig.power.pool import PoolKey, run_pool_entry  # noqa: E402
from services.input.population import FITTED  # noqa: E402
from services.study.protocol import CONDITIONS  # noqa: E402

#: Fresh studies' seeds: far from any pool's (rig power's --seed is small), one per study.
FRESH_SEED = 7_000_000


def _fresh_study(job: tuple[int, int, tuple[str, ...]]) -> dict:
    n, study, objects = job
    entries = [
        run_pool_entry(FRESH_SEED + study, PoolKey(c, j), FITTED, objects, 60.0)
        for c in CONDITIONS
        for j in range(n // 3)
    ]
    return study_outcome(entries)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--participants", type=int, default=6)
    p.add_argument("--studies", type=int, default=60)
    p.add_argument("--pool", type=int, default=30)
    p.add_argument("--objects", default="A")
    args = p.parse_args()
    objects = tuple(args.objects.split(","))
    with ProcessPoolExecutor(os.cpu_count() or 1) as pool:
        fresh = list(pool.map(_fresh_study, [(args.participants, i, objects) for i in range(args.studies)]))
    with tempfile.TemporaryDirectory(prefix="sc-fresh-") as tmp:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "rig",
                "power",
                "--participants",
                str(args.participants),
                "--studies",
                str(args.studies),
                "--pool",
                str(args.pool),
                "--objects",
                args.objects,
                "--out",
                tmp,
            ],
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            check=True,
            stdout=sys.stderr,
        )
        drawn = {
            t["name"]: t["by_n"][str(args.participants)]
            for t in json.loads((Path(tmp) / "power.json").read_text())["tests"]
        }
    print(
        f"N = {args.participants}, {args.studies} studies each; pool {args.pool} per condition, "
        f"objects {args.objects}\n"
    )
    print("| test | fresh studies | drawn from the pool | difference / SE |\n|---|---|---|---|")
    for test in PAPER_TESTS:
        hits = sum(significant(o[test.name], 0.05) for o in fresh)
        pf = hits / len(fresh)
        lo, hi = wilson(hits, len(fresh))
        d = drawn[test.name]
        se = math.sqrt(pf * (1 - pf) / len(fresh) + d["mc_se"] ** 2 + d["pool_se"] ** 2)
        z = (d["power"] - pf) / se if se > 0 else 0.0
        print(
            f"| {test.name} | {pf:.2f} [{lo:.2f}, {hi:.2f}] "
            f"| {d['power']:.2f} [{d['lo']:.2f}, {d['hi']:.2f}] | {z:+.1f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
