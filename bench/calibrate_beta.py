"""Choose the inference defaults (observation model, relative rewards, beta, keypoint lag, hold
weight, T_grasp, T_goal, floor, lapse) by held-out log-likelihood on the default scene.

    .venv/bin/python bench/calibrate_beta.py [--small] [--top 12] [--cache FILE]

(~3 min on two quiet cores, most of it generating the approaches: ``--cache`` keeps them.)

The calibration approaches are bench/inference_quality.py's two generated families on seeds
disjoint from its evaluation (the simulated operator through the in-process rig, seeds
1000-1009 per object; noisy straight-line approaches to every grasp pose, seeds 100-101).
For every setting of a grid the HMM runs over all of them (a batched forward pass, the same
arithmetic as GraspHMM and GoalEstimator: tests/test_inference_quality.py checks it against
GoalEstimator) and the score is

- log p: the time-weighted mean of log p(true goal | commands so far), averaged over the two
  families (each counts equally, whatever its length). A proper scoring rule: it rewards
  confident belief in the right goal and punishes confident belief in a wrong one hard, so
  it balances fast inference against overconfidence. THE CRITERION;

printed beside each family's log p, share of time a wrong goal is above 0.5 and mean time
until the true goal is above 0.5 for good. Two stages: every observation model x beta x hold
weight (x keypoint lag) at STAGE1_REST, then T_grasp x T_goal x floor x lapse for the best
three, the best grasp-model setting and the best three that keep a wrong goal above 0.5 under
5 % of every family's time. The best rows and the best of those constrained ones are printed. Rewards do not depend
on the setting, so they are
computed once per approach: toward every grasp pose and toward every grasp's next unreached
keypoint (services/inference/progress.py, the config's keypoint tolerances).
"""

from __future__ import annotations

import argparse
import itertools
import os
import pickle
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

from common.scene import load_scene  # noqa: E402
from inference_quality import Approach, families  # noqa: E402
from services.inference.config import InferenceConfig  # noqa: E402
from services.inference.estimator import GoalEstimator  # noqa: E402

#: (observation, keypoint weight (-1: "either"), relative rewards, the betas to try)
MODELS = tuple(
    (name, weight, relative, (1.0, 2.0, 3.0, 4.0, 8.0, 16.0) if relative else (200.0, 400.0, 800.0, 1600.0, 3200.0))
    for name, weight in (("grasp", 0.0), ("keypoint", 1.0), ("mixture", 0.5), ("either", -1.0))
    for relative in (False, True)
)
LAGS = (0.2,)
HOLDS = (1.0, 0.3, 0.1, 0.03, 0.01)
T_GRASPS = (0.01, 0.03, 0.1)
T_GOALS = (0.0, 0.001, 0.01)
FLOORS = (1e-9, 1e-4)
LAPSES = (0.0, 0.03, 0.1)
STAGE1_REST = (0.01, 0.0, 1e-4, 0.03)
WRONG_BELOW = 0.05


class Prepared:
    """One family's approaches, padded to (B, T): steps k, observed mask, repeats, rewards;
    what GoalEstimator.observe computes per command, by its own methods (``lag``: its
    keypoint_lag_s)."""

    def __init__(self, scene, approaches: list[Approach], lag: float) -> None:
        est = GoalEstimator(scene, InferenceConfig(observation="keypoint", keypoint_lag_s=lag))
        cfg, progress, kmodel = est.config, est.progress, est.keypoint_rewards
        assert progress is not None and kmodel is not None  # the keypoint model has both
        b, t_max = len(approaches), max(len(a) for a in approaches)
        n, u = len(est.grasp_ids), len(est.actions)
        self.steps = np.zeros((b, t_max))
        self.observed = np.zeros((b, t_max), bool)
        self.repeat = np.zeros((b, t_max), bool)
        self.held = np.zeros((b, t_max))  # steps the action was held before
        self.rg = np.zeros((b, t_max, n, u), np.float32)  # rewards toward each grasp pose
        self.rk = np.zeros((b, t_max, n, u), np.float32)  # ... toward its next keypoint
        self.chosen = np.zeros((b, t_max), int)
        self.weights = np.zeros((b, t_max))
        self.goal = np.array([a.goal for a in approaches])
        self.length = np.array([len(a) for a in approaches])
        for i, a in enumerate(approaches):
            est.reset()
            self.weights[i, : len(a)] = a.weights()
            previous, held = None, 0.0
            for t in range(len(a)):
                covered = est.covered_s(int(a.stamps[t]))
                self.steps[i, t] = covered / cfg.dt
                action = est.actions.nearest(a.twists[t], cfg.min_fraction) if a.active[t] else None
                if covered == 0.0:
                    continue
                self.repeat[i, t] = action == previous
                previous = action
                if action is None:
                    continue
                held = held if self.repeat[i, t] else 0.0
                self.held[i, t], held = held, held + self.steps[i, t]
                self.observed[i, t] = True
                self.chosen[i, t] = action
                index = progress.advance(*est.lagged_pose(a.p[t], a.q[t], int(a.stamps[t])))
                r = kmodel.rewards(a.p[t], a.q[t])  # (M, U)
                self.rk[i, t], self.rg[i, t] = r[index], r[progress.last]
        self.goal_of = est.hmm.goal_of
        self.counts = np.array(est.hmm.grasps_per_goal)
        # "either": states (grasp, keypoint follower) and (grasp, straight to the grasp), goal by goal
        n = len(self.goal_of)
        self.either_order = np.concatenate(
            [
                np.concatenate([np.flatnonzero(self.goal_of == g), n + np.flatnonzero(self.goal_of == g)])
                for g in range(len(self.counts))
            ]
        )

    def log_likelihood(
        self, beta: float, weight: float, relative: bool = False, least: float = 0.001, lapse: float = 0.0
    ) -> np.ndarray:
        """(B, T, N) log p(chosen | x) of the model, not yet times k."""

        def boltzmann(r: np.ndarray) -> np.ndarray:
            z = r.astype(float)
            if relative:
                z /= np.maximum(z.max(axis=3, keepdims=True), max(least, 1e-12))
            z *= beta
            top = z.max(axis=3, keepdims=True)
            lse = top[..., 0] + np.log(np.exp(z - top).sum(axis=3))
            ll = np.take_along_axis(z, self.chosen[:, :, None, None], axis=3)[..., 0] - lse
            if lapse:
                ll = np.logaddexp(np.log1p(-lapse) + ll, np.log(lapse / r.shape[3]))
            return ll

        if weight < 0.0:  # "either": [keypoint, grasp] per goal
            return np.concatenate([boltzmann(self.rk), boltzmann(self.rg)], axis=2)[:, :, self.either_order]
        if weight == 0.0:
            return boltzmann(self.rg)
        if weight == 1.0:
            return boltzmann(self.rk)
        return np.logaddexp(np.log(weight) + boltzmann(self.rk), np.log1p(-weight) + boltzmann(self.rg))

    def forward(
        self, ll: np.ndarray, t_grasp: float, t_goal: float, floor: float, hold: float, ramp_steps: float = 0.0
    ) -> np.ndarray:
        """(B, T, G) goal probabilities: GraspHMM's predict / update over every approach at once
        (``ramp_steps``: InferenceConfig.evidence_ramp_s / dt, as observation.evidence_weight)."""
        b, t_max, n = ll.shape
        n_goals = len(self.counts)
        counts = self.counts if n == len(self.goal_of) else 2 * self.counts
        goal_of = np.repeat(np.arange(n_goals), counts)
        c = counts[goal_of].astype(float)  # grasps of each state's goal
        multi = (c > 1).astype(float)
        leave0 = t_grasp + t_goal
        k = self.steps[..., None]  # (B, T, 1)
        if leave0 > 0.0:
            leave = 1.0 - (1.0 - leave0) ** k if leave0 < 1.0 else (k > 0).astype(float)
            tg, tgo = t_grasp * leave / leave0, t_goal * leave / leave0
        else:
            tg = tgo = np.zeros_like(k)
        tgo = tgo if n_goals > 1 else 0.0 * tgo
        rate = tg * multi / np.maximum(c - 1.0, 1.0)  # (B, T, N)
        into = tgo / max(n_goals - 1, 1) / c
        self_w = 1.0 - tg * multi - tgo - rate  # stay - rate
        cross = rate - into
        if ramp_steps > 0.0:
            full = np.clip(ramp_steps - self.held, 0.0, self.steps)
            exponent = full / ramp_steps + (self.steps - full) * hold
        else:
            exponent = self.steps * np.where(self.repeat, hold, 1.0)
        z = ll * exponent[..., None]
        z = np.where(self.observed[..., None], z - z.max(axis=2, keepdims=True), 0.0)
        lik = np.exp(z)
        onehot = np.eye(n_goals)[goal_of]  # (N, G)
        same = onehot @ onehot.T  # (N, N): same goal
        belief = np.tile((1.0 / n_goals / c), (b, 1))
        out = np.empty((b, t_max, n_goals))
        use_floor = floor > 0.0
        for t in range(t_max):
            pred = belief * self_w[:, t] + (belief @ same) * cross[:, t] + into[:, t]
            post = pred * lik[:, t]
            if use_floor:
                mass = post.sum(axis=1, keepdims=True)
                post = np.where(self.observed[:, t, None], np.maximum(post, floor * mass), post)
            belief = post / post.sum(axis=1, keepdims=True)
            out[:, t] = belief @ onehot
        return out

    def score(self, probs: np.ndarray) -> dict[str, float]:
        true = np.take_along_axis(probs, self.goal[:, None, None], axis=2)[..., 0]  # (B, T)
        w = self.weights
        log_p = float((w * np.log(np.maximum(true, 1e-12))).sum() / w.sum())
        others = probs.copy()
        np.put_along_axis(others, self.goal[:, None, None], -1.0, axis=2)
        wrong = float((w * (others.max(axis=2) > 0.5)).sum() / w.sum())
        t = np.cumsum(w, axis=1) - w
        stable = []
        for i, n in enumerate(self.length):
            below = np.flatnonzero(true[i, :n] <= 0.5)
            stable.append(
                w[i, :n].sum() if len(below) and below[-1] == n - 1 else (t[i, below[-1] + 1] if len(below) else 0.0)
            )
        return {"log_p": log_p, "wrong": wrong, "stable_s": float(np.mean(stable))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--small", action="store_true", help="fewer calibration seeds (a quick look)")
    parser.add_argument("--top", type=int, default=12, help="rows of the best settings to print (default 12)")
    parser.add_argument("--cache", metavar="FILE", help="keep the generated approaches in FILE (pickle) and reuse them")
    args = parser.parse_args()
    t0 = time.perf_counter()
    scene = load_scene()
    if args.cache and os.path.exists(args.cache):
        with open(args.cache, "rb") as f:
            fams = pickle.load(f)
    else:
        fams = families(scene, args.small, calibration=True)
        if args.cache:
            with open(args.cache, "wb") as out:
                pickle.dump(fams, out)
    prepared = {(name, lag): Prepared(scene, approaches, lag) for name, approaches in fams.items() for lag in LAGS}
    names = list(fams)
    print(
        "calibration approaches: "
        + ", ".join(f"{name} {len(a)}" for name, a in fams.items())
        + f" (prepared in {time.perf_counter() - t0:.1f} s)",
        flush=True,
    )

    lls: dict[tuple, dict[str, np.ndarray]] = {}

    def evaluate(setting: tuple) -> tuple:
        model, weight, relative, beta, lag, hold, t_grasp, t_goal, floor, lapse = setting
        key = (weight, relative, beta, lag, lapse)
        if key not in lls:  # the likelihoods do not depend on the rest: keep the last few
            if len(lls) > 8:
                lls.clear()
            lls[key] = {name: prepared[name, lag].log_likelihood(beta, weight, relative, lapse=lapse) for name in names}
        per = {}
        for name in names:
            p = prepared[name, lag]
            per[name] = p.score(p.forward(lls[key][name], t_grasp, t_goal, floor, hold))
        return setting, per, float(np.mean([s["log_p"] for s in per.values()]))

    # Stage 1: the observation model, beta, lag and hold weight at STAGE1_REST (T_grasp, T_goal,
    # floor, lapse); stage 2: those four for the best few of stage 1.
    rows = [
        evaluate((model, weight, relative, beta, lag, hold) + STAGE1_REST)
        for model, weight, relative, betas in MODELS
        for beta in betas
        for lag in LAGS
        for hold in HOLDS
    ]
    rows.sort(key=lambda r: -r[2])
    constrained = [r for r in rows if max(s["wrong"] for s in r[1].values()) < WRONG_BELOW]
    best = (
        [r[0][:6] for r in rows[:3]]
        + [next(r[0][:6] for r in rows if r[0][0] == "grasp")]
        + [r[0][:6] for r in constrained[:3]]
    )
    rows += [
        evaluate(head + rest)
        for head in best
        for rest in itertools.product(T_GRASPS, T_GOALS, FLOORS, LAPSES)
        if rest != STAGE1_REST
    ]
    rows.sort(key=lambda r: -r[2])
    print(
        f"{'model':>8} {'w':>4} {'rel':>3} {'beta':>5} {'lag':>4} {'hold':>4} {'T_grasp':>7} {'T_goal':>6} "
        f"{'floor':>6} {'lapse':>5} {'log p':>7} "
        + " ".join(f"{n[:8] + ' ' + c:>15}" for n in names for c in ("log p", "wrong", "stable s"))
    )
    ok = [r for r in rows if max(s["wrong"] for s in r[1].values()) < WRONG_BELOW]
    shown = rows[: args.top] + [r for r in rows if r[0][0] == "grasp"][:2] + ok[: args.top]
    print(
        f"(last {min(len(ok), args.top)} rows: the best of the {len(ok)} settings with a wrong goal above 0.5 "
        f"for under {WRONG_BELOW:.0%} of every family's time)"
    )
    for (model, weight, relative, beta, lag, hold, t_grasp, t_goal, floor, lapse), per, mean in shown:
        print(
            f"{model:>8} {weight:4.1f} {'yes' if relative else 'no':>3} {beta:5g} {lag:4g} {hold:4g} {t_grasp:7g} "
            f"{t_goal:6g} {floor:6g} {lapse:5g} {mean:7.3f} "
            + " ".join(f"{per[n][c]:15.3f}" for n in names for c in ("log_p", "wrong", "stable_s"))
        )
    print(f"({len(rows)} settings, {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
