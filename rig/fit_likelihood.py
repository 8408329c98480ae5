"""The log-likelihood of a participant's decisions under the simulated operator's model
(``rig fit``), from the replays' rows (``rig/fit_replay.py``).

Per attempt, for each grasp hypothesis g (prior 1 / number of the object's grasps):

    log L_g = sum over action rows  log softmax(beta (R - switch_cost [other mode]))[chosen]
            + log P(the observed hand-over sequence | hand-over parameters, the display)
            + (impossible decisions + mismatched ticks) log IMPOSSIBLE

and the attempt's log-likelihood is log sum_g prior_g L_g (the participant's grasp is unknown).

The hand-over part is a forward filter over the latent evidence L (the accumulator's Gaussian
noise makes it latent; whether the participant handed over is observed): L on a grid of
``GRID`` points over [0, evidence_max]; at each decision L decays by exp(-dt / evidence_leak_s)
and, while the arm moves by itself, gains rate k dt plus N(0, evidence_noise^2 dt) (clipped into
[0, evidence_max]: the clip's mass goes to the end points); the observed hand-over state keeps
the part of L that gives it (let go: L >= handover_threshold while moving toward the reference;
keep letting go: L >= resume_threshold while moving), whose mass is that decision's probability.
A veto (sphere or ghosts on something else) sets L = 0 and forbids letting go.

``label`` says which display the participant is taken to have seen: "goal+trajectory" reads
every cue the replay found; "goal" drops the ghosts (their cues, their reference: the
operator's own keypoint); "none" drops everything, which is also the null model that ignores the
display (k = 1, no veto, the own keypoint as reference).
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

import numpy as np
from scipy.special import logsumexp, ndtr

from rig.fit_replay import Replay
from services.input.operator_config import OperatorConfig

__all__ = ["GRID", "IMPOSSIBLE", "LABELS", "Hypothesis", "attempt_rows", "log_likelihood"]

#: The probability of something the model cannot do (a decision that grasp cannot make, a tick
#: that timing cannot produce), so that one odd tick does not end a hypothesis for good
#: (bench/operator_oracle.py's value).
IMPOSSIBLE = 1e-6
#: Grid points of the evidence filter over [0, evidence_max].
GRID = 81
LABELS = ("none", "goal", "goal+trajectory")


@dataclass
class Hypothesis:
    """One grasp hypothesis of one attempt, as arrays."""

    utility: np.ndarray  # (n, 12)
    other: np.ndarray  # (n, 12) bool
    chosen: np.ndarray  # (n, 12) bool
    handover: np.ndarray  # (m, 8) bool: HandoverRow's fields in order
    penalty: int  # impossible decisions + mismatched ticks


def attempt_rows(replays: list[Replay]) -> list[Hypothesis]:
    out = []
    for r in replays:
        n = len(r.actions_rows)
        u = np.array([a.utility for a in r.actions_rows], float).reshape(n, 12)
        o = np.array([a.other_mode for a in r.actions_rows], bool).reshape(n, 12)
        c = np.array([a.chosen for a in r.actions_rows], bool).reshape(n, 12)
        h = np.array([astuple(row) for row in r.handover_rows], bool).reshape(len(r.handover_rows), 8)
        out.append(Hypothesis(u, o, c, h, r.impossible + r.mismatches))
    return out


def _logsumexp_rows(z: np.ndarray) -> np.ndarray:
    """log sum exp along rows, -inf entries allowed (plain numpy: scipy's checks cost more than the sum)."""
    m = z.max(axis=1, keepdims=True)
    return np.log(np.exp(z - m).sum(axis=1)) + m[:, 0]


def action_log_likelihood(h: Hypothesis, beta: float, switch_cost: float) -> float:
    if not len(h.utility):
        return 0.0
    z = beta * (h.utility - switch_cost * h.other)
    return float(np.sum(_logsumexp_rows(np.where(h.chosen, z, -np.inf)) - _logsumexp_rows(z)))


class _Filter:
    """The evidence filter's transitions for one parameter set (see the module docstring)."""

    def __init__(self, c: OperatorConfig) -> None:
        self.c = c
        self.x = np.linspace(0.0, c.evidence_max, GRID)
        self.dt = c.decision_period_s
        self.decay = math.exp(-self.dt / c.evidence_leak_s)
        edges = (self.x[1:] + self.x[:-1]) / 2
        self.edges = np.concatenate([[-np.inf], edges, [np.inf]])
        self._moving: dict[float, np.ndarray] = {}
        self.still = self._deterministic(self.x * self.decay)
        self.at_threshold = self.x >= c.handover_threshold - 1e-12
        self.at_resume = self.x >= c.resume_threshold - 1e-12

    def _deterministic(self, m: np.ndarray) -> np.ndarray:
        """Transition matrix [i, j] moving grid point i to m_i, split linearly between neighbours."""
        m = np.clip(m, 0.0, self.c.evidence_max)
        step = self.x[1] - self.x[0]
        j = np.minimum((m / step).astype(int), GRID - 2)
        frac = (m - self.x[j]) / step
        t = np.zeros((GRID, GRID))
        t[np.arange(GRID), j] = 1.0 - frac
        t[np.arange(GRID), j + 1] += frac
        return t

    def moving(self, rate: float) -> np.ndarray:
        if rate not in self._moving:
            m = self.x * self.decay + rate * self.dt
            s = self.c.evidence_noise * math.sqrt(self.dt)
            if s <= 0:
                self._moving[rate] = self._deterministic(m)
            else:
                cdf = ndtr((self.edges[None, :] - m[:, None]) / s)
                self._moving[rate] = np.diff(cdf, axis=1)
        return self._moving[rate]


def handover_log_likelihood(h: Hypothesis, f: _Filter, label: str) -> float:
    c = f.c
    show_sphere, show_ghosts = label in ("goal", "goal+trajectory"), label == "goal+trajectory"
    p = np.zeros(GRID)
    p[0] = 1.0
    prev, total, at_zero = False, 0.0, True  # at_zero: L is 0 for sure (nothing has moved the arm yet)
    for moving, to_ghost, to_own, s_mine, s_else, g_mine, g_else, handing in h.handover:
        if at_zero and not moving and not handing:
            continue  # L stays 0 and nobody lets go: probability 1
        if (show_sphere and s_else) or (show_ghosts and g_else):  # veto
            p[:] = 0.0
            p[0] = 1.0
            prev, at_zero = False, True
            if handing:
                total += math.log(IMPOSSIBLE)
            continue
        if moving:
            toward = to_ghost if show_ghosts else to_own
            k = c.multiplier(show_sphere and s_mine, show_ghosts and g_mine)
            q = p @ f.moving(c.evidence_rate * k if toward else -c.evidence_against * k)
            gives = f.at_resume if prev else (f.at_threshold if toward else np.zeros(GRID, bool))
        else:
            q = p @ f.still
            gives = np.zeros(GRID, bool)
        keep = gives if handing else ~gives
        mass = float(q[keep].sum())
        if mass <= IMPOSSIBLE:
            total += math.log(IMPOSSIBLE)
            p = q / q.sum()
        else:
            total += math.log(mass)
            p = np.where(keep, q, 0.0) / mass
        prev, at_zero = bool(handing), False
    return total


def log_likelihood(attempts: list[list[Hypothesis]], c: OperatorConfig, label: str, handover: bool = True) -> float:
    """The participant's log-likelihood under ``c`` with the display of ``label`` (module
    docstring); ``handover`` False leaves the hand-over part out (the timing candidates' check)."""
    f = _Filter(c) if handover else None
    total = 0.0
    for hyps in attempts:
        parts = [
            action_log_likelihood(h, c.beta, c.switch_cost)
            + h.penalty * math.log(IMPOSSIBLE)
            + (handover_log_likelihood(h, f, label) if f is not None else 0.0)
            for h in hyps
        ]
        total += float(logsumexp(parts) - math.log(len(parts)))
    return total
