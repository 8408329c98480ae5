"""Fit the simulated participants to the paper's alpha = 0 baseline, then predict every other cell.

    .venv/bin/python bench/fit_population.py --seed 0          # about 5 min on 2 cores (fit 3.5, prediction 1.5)

1. Surrogate. ``--participants`` participants (services/input/population.py: each has three
   standard normals, for beta, decision period and reaction delay) each grasp the four objects
   at alpha = 0 (in-process trials, rig/inprocess.py, seeded) at every beta of ``--grid``, with
   their own decision period and reaction delay. A participant's effort is the mean over its
   successful grasps.
2. Search. For each (median, sigma) of beta's lognormal on a fine grid, participant i gets
   beta_i = median exp(sigma z_i); its effort is interpolated between its grid runs in
   log effort against log beta (effort is close to a power of beta), linearly extrapolated from
   the end segments for a beta outside the grid; the population's mean and SD (across participants) are compared with
   the paper's
   M = 88.77, SD = 35.85; the (median, sigma) with the least squared relative error wins.
3. Check. The same participants at their exact fitted betas grasp the four objects at alpha 0:
   the achieved M and SD (recorded in population.FIT). At alpha 0 nothing moves the arm by
   itself, so no display changes what the operator does (tests/test_inprocess_headset.py checks
   it): this one row stands for all three conditions.
4. Prediction. The first ``--predict`` participants (9: the paper's group size) run every
   assisted cell (alpha 0.25 / 0.5 / 0.99 x condition none / goal / goal+trajectory) on the four
   objects. The paper had each participant in one condition; a simulation can put the same
   participants in all three, so the condition contrasts carry no between-group sampling noise
   (SDs are still across participants, as the paper's). Every number there is a prediction,
   printed beside the paper's value: the paper reports completion effort by alpha (pooled over
   conditions) and acceptance by condition (pooled over the three assisted controllers), so
   those are the values beside each cell, and the pooled rows compare like with like (effort
   pooled over the participant x condition units, 27 as the paper's participants).

Prints the fit, the table, and the constants to paste into services/input/population.py.
Deterministic for a given ``--seed`` (participant ids are seed * 10000 + i).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.scene import load_scene  # noqa: E402
from rig.inprocess import TrialSettings, run_trial  # noqa: E402
from services.input.population import FITTED, PAPER_BASELINE, Population, participant_seed  # noqa: E402

# Brooks & Szafir, "Visualization of Intended Assistance for Acceptance of Shared Control",
# Analysis and Results (Objective Results): completion effort (user actions per successful
# grasp) by controller, pooled over visualization conditions, M and SD ...
PAPER_EFFORT = {0.0: (88.77, 35.85), 0.25: (85.48, 38.70), 0.5: (65.07, 54.28), 0.99: (43.62, 45.17)}
# ... and acceptance of assistance (% of each successful grasp's trajectory without user
# input) by visualization condition, pooled over the three assisted controllers.
PAPER_ACCEPTANCE = {"none": (32.73, 18.32), "goal": (38.77, 19.59), "goal+trajectory": (58.19, 22.64)}
ALPHAS = (0.0, 0.25, 0.5, 0.99)
CONDITIONS = ("none", "goal", "goal+trajectory")
OBJECTS = 4

_SCENE = None


def _trial(job: tuple) -> tuple:
    """(key, effort or None, acceptance or None) of one grasp."""
    global _SCENE
    key, obj, alpha, seed, condition, config = job
    if _SCENE is None:
        _SCENE = load_scene()
    m = run_trial(_SCENE, TrialSettings(obj, alpha, seed, condition, operator=config))
    return key, (m.completion_effort if m.success else None), (m.acceptance_pct if m.success else None)


def _run(jobs: list[tuple], workers: int) -> list[tuple]:
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(_trial, jobs, chunksize=2))


def _means(results: list[tuple]) -> dict:
    """key -> (mean effort, mean acceptance) over the key's successful grasps (nan if none)."""
    by: dict = {}
    for key, effort, accept in results:
        by.setdefault(key, []).append((effort, accept))
    out = {}
    for key, rows in by.items():
        ok = [r for r in rows if r[0] is not None]
        out[key] = (
            float(np.mean([r[0] for r in ok])) if ok else float("nan"),
            float(np.mean([r[1] for r in ok])) if ok else float("nan"),
            len(rows) - len(ok),
        )
    return out


def surrogate(ids: list[int], grid: list[float], workers: int) -> tuple[np.ndarray, np.ndarray]:
    """z (n, 3) and effort (n, len(grid)) of each participant at each grid beta, alpha = 0."""
    objects = [o.id for o in load_scene().objects][:OBJECTS]
    zs = np.array([FITTED.normals(p) for p in ids])
    jobs = []
    for b_i, beta in sorted(enumerate(grid), key=lambda x: x[1]):  # slowest (low beta) first
        for p_i, p in enumerate(ids):
            config = replace(FITTED.config(zs[p_i]), beta=beta)
            for k, obj in enumerate(objects):
                jobs.append(((p_i, b_i), obj, 0.0, participant_seed(p, k), "none", config))
    means = _means(_run(jobs, workers))
    effort = np.array([[means[(p_i, b_i)][0] for b_i in range(len(grid))] for p_i in range(len(ids))])
    return zs, effort


def _piecewise(x: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Row i of ``ys`` (n, k) over the shared ``xs`` (k,), piecewise linear at x[i], extrapolated
    from the end segments."""
    j = np.clip(np.searchsorted(xs, x) - 1, 0, len(xs) - 2)
    rows = np.arange(len(x))
    slope = (ys[rows, j + 1] - ys[rows, j]) / (xs[j + 1] - xs[j])
    return ys[rows, j] + (x - xs[j]) * slope


def search(zs: np.ndarray, effort: np.ndarray, grid: list[float]) -> dict:
    target_m, target_sd = PAPER_BASELINE
    log_grid = np.log(grid)
    # A participant with no successful grasp at some beta gets the largest effort seen (it was
    # at least that hard): rare, reported.
    log_effort = np.log(np.where(np.isnan(effort), np.nanmax(effort), np.maximum(effort, 1.0)))
    best = None
    for median in np.geomspace(grid[0], grid[-1], 161):
        for sigma in np.linspace(0.0, 0.8, 81):
            lb = np.log(median) + sigma * zs[:, 0]
            e = np.exp(_piecewise(lb, log_grid, log_effort))
            m, sd = float(np.mean(e)), float(np.std(e, ddof=1))
            loss = ((m - target_m) / target_m) ** 2 + ((sd - target_sd) / target_sd) ** 2
            if best is None or loss < best["loss"]:
                clamped = int(np.sum((lb < log_grid[0]) | (lb > log_grid[-1])))
                best = {
                    "median": float(median),
                    "sigma": float(sigma),
                    "mean": m,
                    "sd": sd,
                    "loss": loss,
                    "outside_grid": clamped,
                    "failed": int(np.sum(np.isnan(effort))),
                }
    assert best is not None  # the grids are not empty
    return best


def check_alpha0(pop: Population, ids: list[int], workers: int) -> dict:
    """Each participant's (effort, acceptance, failures) at alpha 0, at its exact fitted beta."""
    objects = [o.id for o in load_scene().objects][:OBJECTS]
    jobs = [
        (p_i, obj, 0.0, participant_seed(p, k), "none", pop.draw(p))
        for p_i, p in enumerate(ids)
        for k, obj in enumerate(objects)
    ]
    return _means(_run(jobs, workers))


def predict(pop: Population, ids: list[int], workers: int) -> dict:
    """(participant index, alpha, condition) -> (effort, acceptance, failures), alpha > 0."""
    objects = [o.id for o in load_scene().objects][:OBJECTS]
    jobs = [
        ((p_i, alpha, c), obj, alpha, participant_seed(p, k), c, pop.draw(p))
        for alpha in ALPHAS[1:]
        for c in CONDITIONS
        for p_i, p in enumerate(ids)
        for k, obj in enumerate(objects)
    ]
    return _means(_run(jobs, workers))


def _ms(values) -> tuple[float, float]:
    v = np.asarray([x for x in values if not np.isnan(x)], float)
    return (float(np.mean(v)) if len(v) else float("nan"), float(np.std(v, ddof=1)) if len(v) > 1 else float("nan"))


def table(base: dict, cells: dict, n: int) -> tuple[str, dict]:
    """The prediction table: ``base`` from check_alpha0, ``cells`` from predict (first n participants)."""
    out: dict = {"cells": [], "effort_by_alpha": {}, "acceptance_by_condition": {}}
    f = lambda ms: f"{ms[0]:6.1f} ± {ms[1]:<6.1f}"  # noqa: E731
    lines = [
        f"{'alpha':>5}  {'condition':<16} {'n':>2}  {'effort M ± SD':>15}  {'paper (pooled)':>15}  "
        f"{'accept % M ± SD':>15}  {'paper (pooled)':>15}  failed"
    ]
    e0, a0 = _ms(v[0] for v in base.values()), _ms(v[1] for v in base.values())
    lines.append(
        f"{0.0:5.2f}  {'(every display)':<16} {len(base):2d}  {f(e0)}  {f(PAPER_EFFORT[0.0])}  {f(a0)}  "
        f"{'-':>15}  {sum(v[2] for v in base.values()):6d}"
    )
    out["cells"].append(
        {
            "alpha": 0.0,
            "condition": "all",
            "participants": len(base),
            "effort": e0,
            "acceptance": a0,
            "paper_effort_pooled": PAPER_EFFORT[0.0],
        }
    )
    for alpha in ALPHAS[1:]:
        for c in CONDITIONS:
            e, a = _ms(cells[(p, alpha, c)][0] for p in range(n)), _ms(cells[(p, alpha, c)][1] for p in range(n))
            failed = sum(cells[(p, alpha, c)][2] for p in range(n))
            lines.append(
                f"{alpha:5.2f}  {c:<16} {n:2d}  {f(e)}  {f(PAPER_EFFORT[alpha])}  {f(a)}  "
                f"{f(PAPER_ACCEPTANCE[c])}  {failed:6d}"
            )
            out["cells"].append(
                {
                    "alpha": alpha,
                    "condition": c,
                    "participants": n,
                    "effort": e,
                    "acceptance": a,
                    "failed_grasps": failed,
                    "paper_effort_pooled": PAPER_EFFORT[alpha],
                    "paper_acceptance_pooled": PAPER_ACCEPTANCE[c],
                }
            )
    lines.append("")
    lines.append("pooled as the paper reports them (M ± SD across participants' means):")
    out["effort_by_alpha"][0.0] = e0
    lines.append(
        f"  effort alpha 0.00: {f(e0)}  paper {f(PAPER_EFFORT[0.0])}  ({len(base)} participants: the fit's check)"
    )
    for alpha in ALPHAS[1:]:
        e = _ms(cells[(p, alpha, c)][0] for p in range(n) for c in CONDITIONS)
        lines.append(
            f"  effort alpha {alpha:4.2f}: {f(e)}  paper {f(PAPER_EFFORT[alpha])}  "
            f"({n} participants x {len(CONDITIONS)} conditions)"
        )
        out["effort_by_alpha"][alpha] = e
    for c in CONDITIONS:
        a = _ms(float(np.nanmean([cells[(p, al, c)][1] for al in ALPHAS[1:]])) for p in range(n))
        lines.append(f"  acceptance {c:<16}: {f(a)}  paper {f(PAPER_ACCEPTANCE[c])}  (alpha > 0)")
        out["acceptance_by_condition"][c] = a
    return "\n".join(lines), out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0, help="participant ids are seed * 10000 + i (default 0)")
    p.add_argument("--participants", type=int, default=20, help="participants of the fit and its check (default 20)")
    p.add_argument("--grid", default="1.6,2.0,2.5", help="betas of the surrogate (default 1.6,2.0,2.5)")
    p.add_argument(
        "--predict",
        type=int,
        default=9,
        help="participants (the first of the fit's) in every assisted cell (default 9)",
    )
    p.add_argument("--check", type=int, default=3, help="participants whose alpha-0 effort is recorded for the test")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--no-table", action="store_true", help="fit and check only")
    p.add_argument(
        "--no-fit",
        action="store_true",
        help="skip the surrogate and search: check and predict with population.py's FITTED",
    )
    p.add_argument("--json", action="store_true", help="also print the results as JSON")
    args = p.parse_args(argv)
    grid = sorted(float(b) for b in args.grid.split(","))
    if len(grid) < 2:
        p.error("--grid: at least two betas")
    t0 = time.monotonic()
    ids = [args.seed * 10000 + i for i in range(args.participants)]
    if args.no_fit:
        median, sigma, fit = FITTED.beta.median, FITTED.beta.sigma, None
        print(f"population.py's FITTED: beta ~ lognormal(median {median}, sigma {sigma})")
    else:
        zs, effort = surrogate(ids, grid, args.workers)
        fit = search(zs, effort, grid)
        print(
            f"surrogate: {len(ids)} participants x {len(grid)} betas x {OBJECTS} grasps at alpha 0 "
            f"({time.monotonic() - t0:.0f} s)"
        )
        for b_i, beta in enumerate(grid):
            print(
                f"  beta {beta:4.2f}: participants' effort M {np.nanmean(effort[:, b_i]):6.1f}, "
                f"SD {np.nanstd(effort[:, b_i], ddof=1):5.1f}"
            )
        median, sigma = float(f"{fit['median']:.3g}"), float(f"{fit['sigma']:.2g}")
        print(
            f"fit: beta ~ lognormal(median {median}, sigma {sigma}); surrogate alpha-0 effort M {fit['mean']:.1f}, "
            f"SD {fit['sd']:.1f} (paper {PAPER_BASELINE[0]}, {PAPER_BASELINE[1]}); "
            f"{fit['outside_grid']} participants' beta outside the grid (extrapolated), "
            f"{fit['failed']} grid runs without a successful grasp"
        )
    t1 = time.monotonic()
    pop = FITTED.with_beta(median, sigma)
    result: dict = {"fit": {"median": median, "sigma": sigma, "surrogate": fit}}
    base = check_alpha0(pop, ids, args.workers)
    achieved = _ms(v[0] for v in base.values())
    t2 = time.monotonic()
    print(
        f"check at the exact betas: alpha-0 effort M {achieved[0]:.1f}, SD {achieved[1]:.1f} over {len(ids)} "
        f"participants ({t2 - t1:.0f} s)"
    )
    check = [round(base[i][0], 2) for i in range(min(args.check, len(ids)))]
    if not args.no_table:
        n = min(args.predict, len(ids))
        cells = predict(pop, ids[:n], args.workers)
        text, result["table"] = table(base, cells, n)
        print(
            f"\nprediction: {n} participants x {len(ALPHAS) - 1} alphas x {len(CONDITIONS)} conditions x {OBJECTS} "
            f"grasps ({time.monotonic() - t2:.0f} s)"
        )
        print(text)
    print("\nconstants for services/input/population.py:")
    print(f"FITTED = Population(beta=Lognormal(median={median}, sigma={sigma}, lo=0.5, hi=50.0))")
    print(
        f'FIT = {{"command": ".venv/bin/python bench/fit_population.py --seed {args.seed}", '
        f'"target": PAPER_BASELINE, "achieved": ({achieved[0]:.2f}, {achieved[1]:.2f}), '
        f'"participants": {len(ids)}, "check": {{"ids": {ids[: len(check)]}, "effort": {check}}}}}'
    )
    print(f"total {time.monotonic() - t0:.0f} s")
    if args.json:
        print(json.dumps(result, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
