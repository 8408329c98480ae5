"""``python -m rig fit RECORDING... --out population.toml``: the simulated operator's parameters
for each recorded participant by maximum likelihood of what it did, tick by tick, given what it
saw; then the population they come from.

The model is the simulated operator itself (services/input/simulated.py): recorded states and
holograms are replayed through copies of it forced to press what the participant pressed
(``rig/fit_replay.py``), one per grasp of the instructed object (the participant's grasp is
unknown: a uniform mixture, as the operator draws it), and every decision is scored with the
model's own probabilities (``rig/fit_likelihood.py``).

Free parameters, their search bounds, and what identifies them:

==================== ============== ===========================================================
decision_period_s    0.06 - 0.5 s   when the commands change (``rig/fit_timing.py``: the exact
reaction_delay_s     0.1 - 0.8 s    set of timings that put every change on a decision tick;
                                    among its clusters, a period and its whole fractions, the one
                                    whose decisions the action likelihood prefers)
beta                 0.1 - 100      the action choices (Boltzmann rationality)
switch_cost          0.001 - 5      how often the choices switch modes
evidence_rate        0.01 - 20      when the participant lets go in assisted trials
goal_gain            0.001 - 50     ... with the goal sphere shown (goal participants)
trajectory_gain      0.001 - 50     ... with the ghost grippers shown too (goal+trajectory
                                    participants; the two are shown together there, so only
                                    their sum is identified: goal_gain stays at its default)
==================== ============== ===========================================================

The optimiser is scipy.optimize.minimize (L-BFGS-B) on the log of each parameter within its
bounds, from the fitted population's median beta and the defaults of the rest; the standard
errors come from the inverse of the numerical Hessian of the log-likelihood (central
differences in the log parameters, then the delta method); the timing's from the flat
feasible set (its SD). A parameter whose log-scale SE exceeds ``IDENTIFIED_LOG_SE`` (or whose
Hessian is not positive there) is reported as not identified for that participant and left
out of its population. Every other OperatorConfig field (evidence_against, evidence_leak_s,
evidence_noise, the thresholds, speeds and tolerances) is not identified by this fit and stays at
its default; the file lists them.

The population: per parameter, a lognormal (every free parameter is positive) with the median
the geometric mean of the participants' estimates and sigma^2 the variance of their logs less their mean
squared log-scale SE (the estimates' own noise), clipped at 0.

A real-time recording (a person's: no command names a state, ``rig/fit_recording.py``) is
replayed by ``RealtimeReplay`` on the model's own clock: the timing is not identified from it and
stays at its defaults, reported so; the rest is fitted as above (docs/fit.md, "Real-time recordings").

Fit quality: the log-likelihood per tick of the fitted model and of the null model that ignores
the display (label "none": no sphere, no ghosts, no veto, refitted the same way), and the refitted
log-likelihood under every label the recording can rebuild (the participant's own and the ones
showing less).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from common.messages import Scene
from common.scene import load_scene
from rig.fit_likelihood import LABELS, Hypothesis, attempt_rows, log_likelihood
from rig.fit_recording import Participant, read_participants
from rig.fit_replay import replay_attempt
from rig.fit_timing import DELAY_RANGE, PERIOD_RANGE, Timing, fit_timing
from services.input.operator_config import OperatorConfig
from services.input.population import FITTED, Lognormal, Population
from services.input.population_file import write_population

__all__ = ["BOUNDS", "ParticipantFit", "fit_participant", "fit_population", "main_fit", "population_of"]

#: Search bounds of the likelihood's free parameters (natural units).
BOUNDS: dict[str, tuple[float, float]] = {
    "beta": (0.1, 100.0),
    "switch_cost": (1e-3, 5.0),
    "evidence_rate": (0.01, 20.0),
    "goal_gain": (1e-3, 50.0),
    "trajectory_gain": (1e-3, 50.0),
}
TIMING = ("decision_period_s", "reaction_delay_s")
TIMING_BOUNDS = {"decision_period_s": PERIOD_RANGE, "reaction_delay_s": DELAY_RANGE}
#: A log-scale SE above this (a 95 % interval wider than a factor e^2 = 7.4 either way) is "not identified".
IDENTIFIED_LOG_SE = 1.0
#: Central-difference step of the Hessian, in log parameter.
HESSIAN_STEP = 1e-2


def free_parameters(label: str, assisted: bool) -> list[str]:
    """What the data of a participant with display ``label`` can identify: the hand-over model's
    only with assisted trials; goal_gain under "goal"; under "goal+trajectory" the sphere and the
    ghosts are shown together, so only the sum of the gains is identified: trajectory_gain is
    fitted with goal_gain at its default."""
    names = ["beta", "switch_cost"]
    if assisted:
        names.append("evidence_rate")
        names += {"goal": ["goal_gain"], "goal+trajectory": ["trajectory_gain"]}.get(label, [])
    return names


@dataclass
class ParticipantFit:
    name: str
    condition: str
    source: str
    seed: int | None
    ticks: int
    estimates: dict[str, float]
    se: dict[str, float]
    not_identified: list[str]
    log_likelihood: float
    labels: dict[str, float] = field(default_factory=dict)  # refitted log-likelihood under each label
    mismatches: int = 0  # decisions and ticks the fitted model cannot produce (0: all explained)
    unexplained_changes: int = 0

    @property
    def null_log_likelihood(self) -> float:
        return self.labels["none"]

    def row(self) -> dict:
        return dict(
            name=self.name,
            condition=self.condition,
            source=self.source,
            **({"seed": self.seed} if self.seed is not None else {}),
            ticks=self.ticks,
            estimates=self.estimates,
            se=self.se,
            not_identified=self.not_identified,
            log_likelihood=self.log_likelihood,
            null_log_likelihood=self.null_log_likelihood,
            log_likelihood_per_tick=self.log_likelihood / self.ticks,
            null_log_likelihood_per_tick=self.null_log_likelihood / self.ticks,
            labels=self.labels,
            mismatched_ticks=self.mismatches,
            unexplained_changes=self.unexplained_changes,
        )


def _maximise(
    rows: list[list[Hypothesis]], base: OperatorConfig, names: list[str], label: str, handover: bool = True
) -> tuple[OperatorConfig, float, np.ndarray]:
    """(the best config, its log-likelihood, the optimum in log parameters)."""
    lo = np.log([BOUNDS[n][0] for n in names])
    hi = np.log([BOUNDS[n][1] for n in names])

    def config(x: np.ndarray) -> OperatorConfig:
        return replace(base, **{n: float(np.exp(v)) for n, v in zip(names, np.clip(x, lo, hi))})

    def nll(x: np.ndarray) -> float:
        return -log_likelihood(rows, config(x), label, handover)

    x0 = np.clip(np.log([getattr(base, n) for n in names]), lo, hi)
    res = minimize(nll, x0, method="L-BFGS-B", bounds=list(zip(lo, hi)))
    return config(res.x), -float(res.fun), res.x


def _hessian(f, x: np.ndarray, h: float = HESSIAN_STEP) -> np.ndarray:
    """Central-difference Hessian of ``f`` at ``x``."""
    n = len(x)
    out = np.empty((n, n))
    f0 = f(x)
    for i in range(n):
        for j in range(i, n):
            ei, ej = np.eye(n)[i] * h, np.eye(n)[j] * h
            if i == j:
                out[i, i] = (f(x + ei) - 2 * f0 + f(x - ei)) / h**2
            else:
                out[i, j] = out[j, i] = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)) / (4 * h**2)
    return out


def _rows(scene: Scene, p: Participant, c: OperatorConfig) -> list[list[Hypothesis]]:
    return [attempt_rows(replay_attempt(scene, c, a)) for a in p.attempts]


def fit_participant(p: Participant, scene: Scene, base: OperatorConfig | None = None) -> ParticipantFit:
    """One participant's estimates (see the module docstring)."""
    base = replace(base or OperatorConfig(), beta=FITTED.beta.median)
    realtime = any(a.realtime for a in p.attempts)
    # Timing: every cluster of the feasible set, judged by the action choices it implies; a
    # real-time recording's changes are not on any clock (docs/fit.md): the defaults, not identified.
    timings = (
        [Timing(base.decision_period_s, -1.0, base.reaction_delay_s, -1.0, 0, 0)]
        if realtime
        else fit_timing(p.attempts, base.mode_switch_s)
    )
    best = None
    for timing in timings:
        c = replace(base, decision_period_s=timing.decision_period_s, reaction_delay_s=timing.reaction_delay_s)
        rows = _rows(scene, p, c)
        _, ll, _ = _maximise(rows, c, ["beta", "switch_cost"], p.condition, handover=False)
        if best is None or ll > best[0]:
            best = (ll, timing, c, rows)
    assert best is not None
    _, timing, c, rows = best
    assisted = any(a.alpha > 0 for a in p.attempts)
    names = free_parameters(p.condition, assisted)
    fitted, ll, x = _maximise(rows, c, names, p.condition)
    lo, hi = np.log([BOUNDS[n][0] for n in names]), np.log([BOUNDS[n][1] for n in names])
    hess = _hessian(
        lambda v: (
            -log_likelihood(
                rows, replace(c, **{n: float(np.exp(e)) for n, e in zip(names, np.clip(v, lo, hi))}), p.condition
            )
        ),
        x,
    )
    try:
        cov = np.linalg.inv(hess)
        log_se = np.sqrt(np.where(np.diag(cov) > 0, np.diag(cov), np.inf))
    except np.linalg.LinAlgError:
        log_se = np.full(len(names), np.inf)
    estimates = {"decision_period_s": timing.decision_period_s, "reaction_delay_s": timing.reaction_delay_s}
    se = {"decision_period_s": timing.decision_period_se, "reaction_delay_s": timing.reaction_delay_se}
    not_identified = list(TIMING) if realtime else []
    for n, s in zip(names, log_se):
        value = getattr(fitted, n)
        at_bound = not BOUNDS[n][0] * 1.01 < value < BOUNDS[n][1] / 1.01
        if not np.isfinite(s) or s > IDENTIFIED_LOG_SE or at_bound:
            not_identified.append(n)
        estimates[n], se[n] = value, float(value * s) if np.isfinite(s) else float("inf")
    se = {k: (v if math.isfinite(v) else -1.0) for k, v in se.items()}  # TOML has no inf: -1 is "none"
    labels = {p.condition: ll}
    for label in LABELS[: LABELS.index(p.condition)]:  # the displays the recording can rebuild: less shown
        labels[label] = _maximise(rows, fitted, free_parameters(label, assisted), label)[1]
    # Ticks and decisions the model cannot produce, under each attempt's best-explained grasp.
    penalties = sum(min(h.penalty for h in hyps) for hyps in rows)
    return ParticipantFit(
        p.name,
        p.condition,
        p.source,
        p.seed,
        p.ticks,
        estimates,
        se,
        not_identified,
        ll,
        dict(sorted(labels.items(), key=lambda kv: LABELS.index(kv[0]))),
        mismatches=penalties,
        unexplained_changes=timing.unexplained,
    )


def population_of(fits: list[ParticipantFit]) -> tuple[Population, list[str]]:
    """The population of ``fits`` (module docstring) and the OperatorConfig fields it leaves at
    their defaults (not identified)."""
    dists: dict[str, Lognormal] = {}
    for name in TIMING + tuple(BOUNDS):
        got = [(f.estimates[name], f.se[name]) for f in fits if name in f.estimates and name not in f.not_identified]
        if not got:
            continue
        logs = np.log([v for v, _ in got])
        log_se2 = np.mean([(s / v) ** 2 for v, s in got if s >= 0]) if any(s >= 0 for _, s in got) else 0.0
        var = float(np.var(logs, ddof=1)) - log_se2 if len(got) > 1 else 0.0
        lo, hi = TIMING_BOUNDS[name] if name in TIMING else BOUNDS[name]
        median = float(min(max(math.exp(logs.mean()), lo), hi))
        dists[name] = Lognormal(median, float(min(math.sqrt(max(var, 0.0)), 3.0)), lo, hi)
    first = {
        n: dists.pop(n) if n in dists else getattr(FITTED, n) for n in ("beta", "decision_period_s", "reaction_delay_s")
    }
    population = Population(
        beta=first["beta"],
        decision_period_s=first["decision_period_s"],
        reaction_delay_s=first["reaction_delay_s"],
        more=tuple(dists.items()),
    )
    varying = set(population.distributions)
    return population, [f.name for f in fields(OperatorConfig) if f.name not in varying]


def _fit_one(job: tuple[Participant, str | None]) -> ParticipantFit:
    p, scene_path = job
    return fit_participant(p, load_scene(scene_path) if scene_path else load_scene())


def fit_population(
    paths: Sequence[str | Path], scene_path: str | None = None, workers: int = 1
) -> tuple[list[ParticipantFit], Population, list[str]]:
    """Fit every participant of the recordings ``paths``; then their population."""
    participants = read_participants(paths)
    jobs = [(p, scene_path) for p in participants]
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(min(workers, len(jobs))) as pool:
            fits = list(pool.map(_fit_one, jobs))
    else:
        fits = [_fit_one(j) for j in jobs]
    population, defaults = population_of(fits)
    return fits, population, defaults


def fit_table(fits: list[ParticipantFit]) -> dict:
    """The ``[fit]`` table: the optimiser, the bounds, the quality against the null model."""
    ticks = sum(f.ticks for f in fits)
    return {
        "optimiser": "scipy.optimize.minimize L-BFGS-B on log parameters; SE from the inverse numerical Hessian",
        "bounds": {**{n: list(b) for n, b in BOUNDS.items()}, **{n: list(b) for n, b in TIMING_BOUNDS.items()}},
        "participants": len(fits),
        "ticks": ticks,
        "log_likelihood_per_tick": sum(f.log_likelihood for f in fits) / ticks,
        "null_log_likelihood_per_tick": sum(f.null_log_likelihood for f in fits) / ticks,
        "null_model": "the same model with the display removed (label none: no sphere, no ghosts, no veto), refitted",
    }


def main_fit(paths: list[str], out: str, scene_path: str | None = None, workers: int = 1) -> list[ParticipantFit]:
    """``rig fit``: fit, write ``out`` (services/input/population_file.py), return the fits."""
    fits, population, defaults = fit_population(paths, scene_path, workers)
    write_population(
        out, population, fit=dict(fit_table(fits), not_identified=defaults), participants=[f.row() for f in fits]
    )
    return fits
