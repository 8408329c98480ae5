"""Calibrate the Boltzmann rationality beta of the inference on the default scene.

    .venv/bin/python bench/calibrate_beta.py [--seeds 6] [--rates 50,100] [--aim-period 0.02] [--dt 0.02]

Simulated modal operators (services.inference.approach.noisy_approach) approach every grasp
of the scene from its start pose, rotating first or last, with a noisy stick direction and an
occasional wrong press: careful (direction noise 0.15, a wrong press in 2 % of steps),
typical (0.3, 5 %) and sloppy (0.5, 10 %) operators in equal numbers, since how noisy real
operators are is not known. The approaches are sampled at each command rate of ``--rates``
(default the rig's two: 50 Hz, the gamepad and keyboard; 100 Hz, the simulated operator
answering every state), one command per period. The operator re-aims (and may slip) every
``--aim-period`` (default 0.02 s: every command at 50 Hz, as the calibration always did;
every other command at 100 Hz) and holds the stick in between, so every rate samples the
same operator and only the sampling differs; ``--aim-period 0`` re-aims every command (at
100 Hz a hand twice as jittery, whose independent errors average out faster: more reliable
evidence per second, a property of that operator, not of the rate). Each observed twist is matched to its nearest action of U and weighed as the
estimator weighs it (GoalEstimator): it covers one period, so its log-likelihood is taken
times period / dt and the transition runs over period / dt nominal steps (dt = the
estimator's nominal period, 0.02 s); the first command of an approach covers dt. For every
beta of a grid the script runs the HMM (study T_grasp, T_goal) over the same approaches and
prints, over all operators and rates:

- log score: mean over all steps of log p(true goal | observations so far), averaged over the
  rates (each rate counts equally, whatever its number of steps). A proper scoring rule: it
  rewards confident belief in the right goal and punishes confident belief in a wrong one
  hard, so it balances fast inference against overconfidence. THE CRITERION.
- <rate> Hz: the log score at that rate alone (equal across rates when the evidence per
  second does not depend on the rate).
- action ll: mean log p(u_t | true grasp) per command, the Boltzmann model's own fit.
- by half: share of approaches whose goal is above 0.5 before halfway and stays there.
- median at: median fraction of the way at which the goal first passes 0.5 for good.
- wrong: share of steps at which some other goal is above 0.5 (assistance toward it).

and the best beta of each operator kind and of each rate alone. The best log score is
marked; the default beta (services.inference.config.DEFAULT_BETA) is that value. Rewards do
not depend on beta, so they are computed once.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

from common.scene import load_scene  # noqa: E402
from services.inference.approach import ModalOperator, noisy_approach  # noqa: E402
from services.inference.config import DEFAULT_BETA, InferenceConfig  # noqa: E402
from services.inference.estimator import GoalEstimator  # noqa: E402
from services.inference.hmm import GraspHMM  # noqa: E402

BETAS = (1.0, 10.0, 30.0, 100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 1000.0, 2000.0)
#: (name, stick direction noise, chance of a wrong press per step)
OPERATORS = (("careful", 0.15, 0.02), ("typical", 0.3, 0.05), ("sloppy", 0.5, 0.1))


def simulate(seeds: int, dt: float, rates: list[float], aim_period: float) -> tuple[GoalEstimator, list[dict]]:
    """Every (rate, grasp, operator, seed) approach: rewards (T, N, U), chosen (T,), progress
    (T,) and steps (T,), the nominal steps each command covers."""
    est = GoalEstimator(load_scene(), InferenceConfig(dt=dt))
    cfg = est.config
    runs = []
    for rate, grasp, (kind, (name, noise, lapse)), orient_first, seed in itertools.product(
            rates, range(len(est.grasp_ids)), enumerate(OPERATORS), (True, False), range(seeds)):
        period = 1.0 / rate
        goal = est.goal_ids.index(est.grasp_ids[grasp].split("/")[0])
        op = ModalOperator(orient_first=orient_first, direction_noise=noise, lapse=lapse)
        rng = np.random.default_rng([grasp, kind, int(orient_first), seed])   # as before: 50 Hz unchanged
        rewards, chosen, progress = [], [], []
        # Every simulated twist is at full speed, so every command matches an action of U.
        for step in noisy_approach(est.scene, grasp, op, est.actions, period, rng, max_steps=round(40 * rate),
                                   aim_period=aim_period):
            action = est.actions.nearest(step.twist, cfg.min_fraction)
            if action is None:
                continue
            rewards.append(est.rewards.rewards(step.p, step.q))
            chosen.append(action)
            progress.append(step.progress)
        steps = np.full(len(chosen), period / cfg.dt)
        steps[:1] = 1.0                                                   # the first covers dt
        runs.append({"rate": rate, "grasp": grasp, "goal": goal, "kind": name, "rewards": np.array(rewards),
                     "chosen": np.array(chosen), "progress": np.array(progress), "steps": steps})
    return est, runs


def score(est: GoalEstimator, runs: list[dict], beta: float) -> dict[str, float]:
    cfg = est.config
    hmm = GraspHMM(est.hmm.grasps_per_goal, cfg.t_grasp, cfg.t_goal, floor=cfg.belief_floor)
    rates = sorted({run["rate"] for run in runs})
    log_goal: dict[float, list] = {rate: [] for rate in rates}
    action_ll, wrong, by_half, first_at = [], [], [], []
    for run in runs:
        z = beta * run["rewards"]                                         # (T, N, U)
        top = z.max(axis=2, keepdims=True)
        ll = np.take_along_axis(z, run["chosen"][:, None, None], axis=2)[..., 0] - \
            (top[..., 0] + np.log(np.exp(z - top).sum(axis=2)))          # (T, N)
        action_ll.extend(ll[:, run["grasp"]])
        hmm.reset()
        goals = np.array([np.bincount(hmm.goal_of, weights=hmm.update_log(row * k, steps=k), minlength=hmm.n_goals)
                          for row, k in zip(ll, run["steps"].tolist())])  # (T, G)
        true = goals[:, run["goal"]]
        log_goal[run["rate"]].extend(np.log(np.maximum(true, 1e-300)))
        others = np.delete(goals, run["goal"], axis=1)
        wrong.extend(others.max(axis=1) > 0.5)
        below = np.flatnonzero(true <= 0.5)
        settle = 0 if not len(below) else below[-1] + 1                   # above 0.5 from here on
        first = run["progress"][settle] if settle < len(true) else 1.0
        first_at.append(first)
        by_half.append(first < 0.5)
    per_rate = {f"{rate:g} Hz": float(np.mean(log_goal[rate])) for rate in rates}
    return {"log score": float(np.mean(list(per_rate.values()))), **(per_rate if len(rates) > 1 else {}),
            "action ll": float(np.mean(action_ll)), "by half": float(np.mean(by_half)),
            "median at": float(np.median(first_at)), "wrong": float(np.mean(wrong))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=6,
                        help="approaches per grasp, operator kind, rotation order and rate (default 6)")
    parser.add_argument("--rates", default="50,100",
                        help="command rates to sample the approaches at, Hz, comma separated (default 50,100)")
    parser.add_argument("--aim-period", type=float, default=0.02,
                        help="how often the operator re-aims the stick, s (default 0.02; 0: every command)")
    parser.add_argument("--dt", type=float, default=InferenceConfig.dt,
                        help="the estimator's nominal period dt, s (default 0.02)")
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    t0 = time.perf_counter()
    est, runs = simulate(args.seeds, args.dt, rates, args.aim_period)
    steps = sum(len(r["chosen"]) for r in runs)
    print(f"default scene, {len(est.grasp_ids)} grasps, {len(runs)} approaches at {', '.join(f'{r:g}' for r in rates)} Hz, "
          f"{steps} observations; re-aim every {args.aim_period:g} s, dt {est.config.dt} s, T_grasp {est.config.t_grasp}, T_goal {est.config.t_goal}")
    rows = [(beta, score(est, runs, beta)) for beta in BETAS]
    best = max(rows, key=lambda r: r[1]["log score"])[0]
    names = list(rows[0][1])
    print(f"{'beta':>7} " + " ".join(f"{n:>10}" for n in names))
    for beta, row in rows:
        mark = "  <- best log score" if beta == best else ""
        mark += "  (default)" if beta == DEFAULT_BETA else ""
        print(f"{beta:7g} " + " ".join(f"{row[n]:10.3f}" for n in names) + mark)
    groups = [(f"{name} operators", [r for r in runs if r["kind"] == name]) for name, _n, _l in OPERATORS]
    if len(rates) > 1:
        groups += [(f"{rate:g} Hz", [r for r in runs if r["rate"] == rate]) for rate in rates]
    for label, alone in groups:
        scores = [(score(est, alone, beta)["log score"], beta) for beta in BETAS]
        print(f"best for {label} alone: beta {max(scores)[1]:g}")
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
