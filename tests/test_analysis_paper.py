"""The Dunnett decisions reproduce the paper's post hoc p values from its own summary numbers.

For each reported result we build per-participant values (27 participants, 9 per condition) with
exactly the paper's level means and an error term chosen so that the mixed ANOVA gives the
paper's F; Dunnett's test as analysis.stats applies it must then give the paper's p values (to
the rounding of the reported means, F and p). Applied to raw values, ignoring the repeated
measures, the same means would give p = 0.13 instead of 0.014 for alpha = 0.5."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.paper import PAPER
from analysis.stats import dunnett_between, dunnett_within, mixed_anova

CONDITIONS = ("none", "goal", "goal+trajectory")
PER = 9


def _double_centred(rng, n_rows: int, k: int) -> np.ndarray:
    """Noise with zero row means and zero column means (within one condition)."""
    e = rng.normal(size=(n_rows, k))
    return e - e.mean(axis=1, keepdims=True) - e.mean(axis=0, keepdims=True) + e.mean()


def _long(y: np.ndarray, alphas) -> pd.DataFrame:
    rows = [
        {"participant": f"P{i:02d}", "condition": CONDITIONS[i // PER], "alpha": a, "value": y[i, j]}
        for i in range(y.shape[0])
        for j, a in enumerate(alphas)
    ]
    return pd.DataFrame(rows)


def test_controller_dunnett_reproduces_completion_effort():
    effect, levels = PAPER["completion_effort"]["controller"]
    alphas = list(levels)
    means = np.array([levels[a].M for a in alphas])
    n, k, g = 3 * PER, len(alphas), 3
    ms_a = n * ((means - means.mean()) ** 2).sum() / (k - 1)
    ss_error = ms_a / effect.F * (n - g) * (k - 1)
    rng = np.random.default_rng(0)
    e = np.vstack([_double_centred(rng, PER, k) for _ in CONDITIONS])
    e *= np.sqrt(ss_error / (e**2).sum())
    people = rng.normal(0, 30, size=(n, 1))
    y = means + people + e
    values = _long(y, alphas)
    aov = {x.effect: x for x in mixed_anova(values)}
    assert aov["controller"].F == pytest.approx(effect.F, rel=1e-9)
    assert (aov["controller"].df1, aov["controller"].df2) == (effect.df1, effect.df2)
    got = {c.level: c.p for c in dunnett_within(values).comparisons}
    assert got[0.25] == pytest.approx(levels[0.25].p.value, abs=0.005)
    assert got[0.5] == pytest.approx(levels[0.5].p.value, abs=0.003)
    assert got[0.99] < 0.0001


@pytest.mark.parametrize("measure", ["acceptance", "predictability"])
def test_visualization_dunnett_reproduces_the_paper(measure):
    effect, levels = PAPER[measure]["visualization"]
    k = 4 if measure == "acceptance" else 3
    alphas = [0.0, 0.25, 0.5, 0.99][-k:]
    means = np.array([levels[c].M for c in CONDITIONS])
    n, g = 3 * PER, 3
    ms_g = k * PER * ((means - means.mean()) ** 2).sum() / (g - 1)
    ss_sg = ms_g / effect.F * (n - g)  # = k * sum of squared deviations of participant means
    rng = np.random.default_rng(1)
    u = np.concatenate([(lambda x: x - x.mean())(rng.normal(size=PER)) for _ in CONDITIONS])
    u *= np.sqrt(ss_sg / k / (u**2).sum())
    within = np.vstack([_double_centred(rng, PER, k) for _ in CONDITIONS]) * 0.3
    y = np.repeat(means, PER)[:, None] + u[:, None] + within
    values = _long(y, alphas)
    aov = {x.effect: x for x in mixed_anova(values)}
    assert aov["visualization"].F == pytest.approx(effect.F, rel=1e-9)
    assert aov["visualization"].p == pytest.approx(effect.p.value, abs=0.0015)
    got = {c.level: c.p for c in dunnett_between(values).comparisons}
    for c in ("goal", "goal+trajectory"):
        assert got[c] == pytest.approx(levels[c].p.value, abs=0.003), (measure, c, got)
