"""The paper's manipulation check in simulation: completion effort falls as alpha rises.

Runs ``trials`` seeded in-process trials per alpha (trial i grasps object i mod 4 with operator
seed ``seed + i``; the same seeds at every alpha, so levels are compared on the same operators,
as the paper's within-subjects design does), then reports mean and SD of each measure and a
Dunnett test of completion effort against the alpha = 0 baseline (scipy.stats.dunnett).

The operator sees the condition's holograms (rig/inprocess.py runs the viz bridge's core) and
hands over from what they show (services/input/simulated.py). By default every trial's operator
has the default OperatorConfig (one skilled, decisive user); with ``population`` trial i's
operator is participant ``seed + i`` of the fitted population (services/input/population.py),
whose alpha = 0 effort is fitted to the paper's.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import stats

from common.messages import Scene
from rig.inprocess import TrialSettings, run_trial
from services.input.operator_config import OperatorConfig
from services.input.population import draw

__all__ = ["manipulation_check", "PAPER_EFFORT"]

#: The paper's completion effort (mean user actions per successful grasp) by alpha.
PAPER_EFFORT = {0.0: 88.77, 0.25: 85.48, 0.5: 65.07, 0.99: 43.62}


def _one(job: tuple[Scene, TrialSettings]) -> dict:
    scene, settings = job
    return run_trial(scene, settings).as_dict()


def manipulation_check(
    scene: Scene,
    alphas: list[float],
    trials: int,
    condition: str,
    seed: int = 0,
    workers: int | None = None,
    population: bool = False,
) -> dict:
    objects = [o.id for o in scene.objects]
    operator = (lambda i: draw(seed + i)) if population else (lambda i: OperatorConfig())  # noqa: E731
    jobs = [
        (scene, TrialSettings(objects[i % len(objects)], a, seed + i, condition, operator=operator(i)))
        for a in alphas
        for i in range(trials)
    ]
    workers = workers or min(2, os.cpu_count() or 1)
    with ProcessPoolExecutor(workers) as pool:
        results = list(pool.map(_one, jobs))
    by_alpha = {a: [r for r in results if r["alpha"] == a] for a in alphas}
    efforts = {a: np.array([r["completion_effort"] for r in rs if r["success"]], float) for a, rs in by_alpha.items()}
    pvalues: dict[float, float] = {}
    base = 0.0 if 0.0 in alphas else None
    others = [a for a in alphas if a != base and len(efforts[a]) > 1]
    if base is not None and len(efforts[base]) > 1 and others:
        res = stats.dunnett(*[efforts[a] for a in others], control=efforts[base])
        pvalues = {a: float(p) for a, p in zip(others, res.pvalue)}
    rows = []
    for a, rs in by_alpha.items():
        ok = [r for r in rs if r["success"]]
        col = lambda k: np.array([r[k] for r in ok if r[k] is not None], float)  # noqa: E731
        rows.append(
            {
                "alpha": a,
                "trials": len(rs),
                "success_pct": 100.0 * len(ok) / len(rs),
                "effort_mean": float(np.mean(efforts[a])) if len(ok) else None,
                "effort_sd": float(np.std(efforts[a], ddof=1)) if len(ok) > 1 else None,
                "acceptance_mean": float(np.mean(col("acceptance_pct"))) if len(ok) else None,
                "time_mean_s": float(np.mean(col("time_to_grasp_s"))) if len(ok) else None,
                "failures": int(sum(r["failures"] for r in rs)),
                "dunnett_p_vs_alpha0": pvalues.get(a),
                "paper_effort": PAPER_EFFORT.get(a),
            }
        )
    return {
        "condition": condition,
        "population": population,
        "rows": rows,
        "trials": results,
        "text": _text(rows, condition, trials, population),
    }


def _text(rows: list[dict], condition: str, trials: int, population: bool = False) -> str:
    f = lambda v, fmt: "-" if v is None else fmt.format(v)  # noqa: E731
    who = "fitted population's participants" if population else "default operators"
    out = [
        f"manipulation check: {trials} seeded trials per alpha ({who}), condition {condition}",
        "alpha  success %  effort (M ± SD)   paper  accept %  time s  failures  Dunnett p vs 0",
    ]
    for r in rows:
        out.append(
            f"{r['alpha']:5.2f}  {r['success_pct']:9.0f}  {f(r['effort_mean'], '{:6.1f}')} ± "
            f"{f(r['effort_sd'], '{:<6.1f}')}  {f(r['paper_effort'], '{:6.2f}')}  "
            f"{f(r['acceptance_mean'], '{:8.1f}')}  {f(r['time_mean_s'], '{:6.1f}')}  {r['failures']:8d}  "
            f"{f(r['dunnett_p_vs_alpha0'], '{:.4f}')}"
        )
    return "\n".join(out)
