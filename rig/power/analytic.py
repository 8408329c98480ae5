"""The analytic cross-check: the simulated power of a between-participants effect against
statsmodels' ``FTestAnovaPower`` at the effect size the simulated population itself has.

The mixed ANOVA's visualization effect is, for complete balanced data, the one-way ANOVA of the
participants' means over the controller levels (df 2, N - 3). The pool stands for the population
the studies are drawn from (with replacement: rig/power/draws.py), so its effect size is Cohen's

    f = sqrt( mean_c (mu_c - mu)^2 / sigma^2 )

with mu_c each condition's mean of the participant means, mu their mean and sigma^2 the pooled
within-condition variance (population moments: ddof 0), and the power of N participants is
``FTestAnovaPower().power(f, nobs=N, alpha, k_groups=3)``. Where the simulated participant means
are close to normal, the simulated power must agree within its Monte-Carlo error.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from analysis.tables import StudyData


__all__ = ["participant_means", "cohens_f", "analytic_power"]


def participant_means(data: StudyData, measure: str) -> dict[str, np.ndarray]:
    """condition -> the participants' means of ``measure`` over its levels in ``data`` (the whole
    pool as one study: ``rig.power.outcome.study_data``; participants lacking a level left out,
    as the analysis leaves them out)."""
    values = data.values[measure]
    wide = values.pivot(index="participant", columns="alpha", values="value").dropna()
    condition = data.participants
    out: dict[str, list[float]] = {}
    for participant, row in wide.iterrows():
        out.setdefault(condition[participant], []).append(float(row.mean()))
    return {c: np.array(v) for c, v in out.items()}


def cohens_f(groups: dict[str, np.ndarray]) -> float:
    means = np.array([g.mean() for g in groups.values()])
    within = sum(float(((g - g.mean()) ** 2).sum()) for g in groups.values()) / sum(len(g) for g in groups.values())
    return math.sqrt(float(((means - means.mean()) ** 2).mean()) / within) if within > 0 else math.inf


def analytic_power(f: float, participants: int, alpha_level: float) -> float:
    from statsmodels.stats.power import FTestAnovaPower

    return float(FTestAnovaPower().power(effect_size=f, nobs=participants, alpha=alpha_level, k_groups=3))
