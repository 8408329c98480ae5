"""How sure a simulated power is: the Monte-Carlo error of S studies and the pool's own error.

Given the pool, the S studies of one N are independent draws, so the share that reached
significance has the binomial error of S trials (the Wilson interval). But the pool is itself a
sample of the population: another pool would give other studies. Power from a pool is a
generalised U-statistic of the pool's participants (three samples, one per condition, n = N / 3
drawn from each); its first-order (Hoeffding) variance is

    Var_pool = sum over conditions c of  n^2 / K * zeta_c,   zeta_c = Var_u( E[hit | u in the study] )

with K the pool size per condition. ``E[hit | u in the study]`` is estimated by the share of hits
among the studies that drew participant u; that share carries the Monte-Carlo error of those few
studies, whose mean, p (1 - p) / (studies with u), is subtracted from its variance. The interval
widens the Wilson interval's half-widths by Var_pool in quadrature: when the pool's share
dominates, a larger ``--pool`` narrows it and more ``--studies`` do not.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from rig.power.pool import PoolKey

__all__ = ["PowerEstimate", "power_interval", "wilson"]

Z95 = 1.959963984540054


@dataclass(frozen=True)
class PowerEstimate:
    power: float
    lo: float
    hi: float
    studies: int
    mc_se: float  # binomial, given the pool
    pool_se: float  # the pool's first-order U-statistic error

    def as_dict(self) -> dict:
        return {
            "power": self.power,
            "lo": self.lo,
            "hi": self.hi,
            "studies": self.studies,
            "mc_se": self.mc_se,
            "pool_se": self.pool_se,
        }


def wilson(hits: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of ``hits`` in ``n`` (statsmodels' ``proportion_confint``)."""
    from statsmodels.stats.proportion import proportion_confint

    if n == 0:
        return 0.0, 1.0
    lo, hi = proportion_confint(hits, n, alpha=0.05, method="wilson")
    return max(0.0, float(lo)), min(1.0, float(hi))


def power_interval(hits: list[bool], members: list[list[PoolKey]], per_condition: int) -> PowerEstimate:
    """Power (the share of ``hits``) and its 95 % interval; ``members[i]`` are study i's pool
    participants (with repeats when drawn twice)."""
    s = len(hits)
    x = np.asarray(hits, float)
    p = float(x.mean()) if s else 0.0
    lo, hi = wilson(int(x.sum()), s)
    by_member: dict[PoolKey, list[int]] = defaultdict(list)
    for i, keys in enumerate(members):
        for key in set(keys):
            by_member[key].append(i)
    n_per_condition = len(members[0]) // 3 if members else 0
    pool_var = 0.0
    for condition in sorted({k.condition for k in by_member}):
        # In key order: a set's order follows str hashing, which differs between processes, and
        # the sums below must not (the same seed gives the same figures to the last digit).
        groups = [by_member[k] for k in sorted(by_member) if k.condition == condition]
        shares = np.array([x[idx].mean() for idx in groups])
        noise = float(np.mean([p * (1 - p) / len(idx) for idx in groups]))
        # Members never drawn carry no information; K counts the whole pool all the same.
        zeta = max(0.0, float(shares.var(ddof=1)) - noise) if len(groups) > 1 else 0.0
        pool_var += n_per_condition**2 / per_condition * zeta
    pool_se = math.sqrt(pool_var)
    widened_lo = p - math.hypot(p - lo, Z95 * pool_se)
    widened_hi = p + math.hypot(hi - p, Z95 * pool_se)
    return PowerEstimate(
        p, max(0.0, widened_lo), min(1.0, widened_hi), s, math.sqrt(p * (1 - p) / s) if s else 0.0, pool_se
    )
