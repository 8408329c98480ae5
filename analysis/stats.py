"""The paper's tests, run by maintained libraries: pingouin (mixed ANOVA, Cronbach's alpha) and
scipy (Dunnett's test, one-way ANOVA). Nothing here computes a test statistic by hand.

Inputs are long tables ``participant, condition, alpha, value`` with one value per participant
and alpha and no missing values (the caller drops incomplete participants). A design these
tests cannot use raises :class:`Degenerate` with a message saying why.

Dunnett's test within participants (controllers against alpha = 0). scipy.stats.dunnett
compares independent samples, while the controller levels are repeated measures. We apply it to
the per-participant values after removing each participant's own level, the Cousineau-Morey
normalisation done within visualization conditions:

    y'_ij = M_j + c (y_ij - M_i - M_g(i)j + M_g(i)),   c = sqrt(k (N - 1) / ((N - g)(k - 1)))

(M_j: the level's mean over all participants; M_i: participant i's mean over the levels;
M_gj, M_g: the same within i's condition g; N participants, k levels, g conditions). The level
means are unchanged and the pooled variance scipy computes equals the mixed ANOVA's within error
mean square MS(A x S/G), so Dunnett's statistic is the repeated-measures contrast
(M_j - M_0) / sqrt(2 MS(A x S/G) / N), with the error term the ANOVA's own F used. Applied to the
raw values instead, the between-participant spread would swamp the within effect; run on the
paper's reported means with its F's error term, this reproduces its p values (0.014, 0.959,
< 0.0001; see tests/test_analysis_paper.py). The one approximation: scipy takes the t
distribution's degrees of freedom as k (N - 1) rather than (N - g)(k - 1) (104 vs 72 with the
paper's 27 participants; the two-sided 5 % critical value moves by about 0.01).

Dunnett's test between participants (visualizations against "none") runs on each participant's
mean over the controller levels: independent samples whose pooled variance is the mixed ANOVA's
between error MS(S/G) / k, again the error term of the ANOVA's F.

scipy computes Dunnett's p by quasi-Monte Carlo integration: seeded here, so reruns agree.
"""

from __future__ import annotations

import inspect
import math
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd
import scipy.stats

from .design import BASELINE_ALPHA, BASELINE_CONDITION, CONDITIONS, SIGNIFICANCE, alpha_label
from .errors import AnalysisError

__all__ = [
    "Comparison",
    "Degenerate",
    "DunnettResult",
    "Effect",
    "OneWay",
    "cronbach",
    "dunnett_between",
    "dunnett_within",
    "mixed_anova",
    "morey_normalised",
    "one_way",
    "require_cells",
]

#: the seed of scipy's quasi-Monte Carlo integration of Dunnett's p
DUNNETT_SEED = 20190401
MIN_PER_CONDITION = 2


class Degenerate(AnalysisError):
    """Data a test cannot be run on (too few participants, no variance); the message says why."""


@dataclass
class Effect:
    effect: str  # visualization | controller | interaction
    F: float | None
    df1: int
    df2: int
    p: float | None  # uncorrected, the paper's form
    SS: float
    MS: float
    SS_error: float
    np2: float | None = None
    eps: float | None = None  # Greenhouse-Geisser epsilon (within effects, >= 3 levels)
    p_gg: float | None = None  # Greenhouse-Geisser corrected p
    sphericity_W: float | None = None  # Mauchly's W and its p
    sphericity_p: float | None = None
    note: str | None = None

    @property
    def p_for_post_hoc(self) -> float | None:
        """The p that decides on the post hoc test: Greenhouse-Geisser corrected when Mauchly's
        test rejects sphericity, else uncorrected."""
        if self.p_gg is not None and self.sphericity_p is not None and self.sphericity_p < SIGNIFICANCE:
            return self.p_gg
        return self.p

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Comparison:
    level: float | str
    statistic: float
    p: float


@dataclass
class DunnettResult:
    factor: str  # controller | visualization
    baseline: float | str
    df: int  # scipy's degrees of freedom
    comparisons: list[Comparison] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class OneWay:
    F: float | None
    df1: int
    df2: int
    p: float | None
    note: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _col(aov: pd.DataFrame, *names: str):
    """A column of pingouin's table under either of its spellings (p_unc in 0.7, p-unc before)."""
    for name in names:
        if name in aov.columns:
            return aov[name]
    return pd.Series([np.nan] * len(aov), index=aov.index)


def require_cells(values: pd.DataFrame, what: str, minimum: int = MIN_PER_CONDITION) -> None:
    """Every condition has at least ``minimum`` participants in ``values``."""
    counts = values.groupby("condition")["participant"].nunique()
    for condition in CONDITIONS:
        n = int(counts.get(condition, 0))
        if n < minimum:
            who = sorted(values.loc[values["condition"] == condition, "participant"].unique())
            named = f" ({', '.join(map(str, who))})" if who else ""
            raise Degenerate(
                f"{what}: condition '{condition}' has {n} participant{'s' if n != 1 else ''} with"
                f" complete data{named}; each condition needs at least {minimum}"
            )


def mixed_anova(values: pd.DataFrame, what: str = "measure") -> list[Effect]:
    """pingouin.mixed_anova: visualization (condition) between, controller (alpha) within."""
    import pingouin

    require_cells(values, what)
    spread = values["value"].max() - values["value"].min()
    if not spread > 0:
        raise Degenerate(f"{what}: every value is {values['value'].iloc[0]:g}; there is no variance to analyse")
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        aov = pingouin.mixed_anova(
            data=values, dv="value", within="alpha", subject="participant", between="condition", correction=True
        )
    df1, df2 = _col(aov, "DF1", "ddof1"), _col(aov, "DF2", "ddof2")
    p_unc, p_gg = _col(aov, "p_unc", "p-unc"), _col(aov, "p_GG_corr", "p-GG-corr")
    np2, eps = _col(aov, "np2"), _col(aov, "eps")
    w, p_spher = _col(aov, "W_spher", "W-spher"), _col(aov, "p_spher", "p-spher")
    ss, ms = _col(aov, "SS"), _col(aov, "MS")
    total_ss = float(((values["value"] - values["value"].mean()) ** 2).sum())
    effects = []
    errors = _error_ss(values)
    for i, name in enumerate(("visualization", "controller", "interaction")):
        err = errors[name]
        e = Effect(
            name,
            _num(aov["F"].iloc[i]),
            int(df1.iloc[i]),
            int(df2.iloc[i]),
            _num(p_unc.iloc[i]),
            float(ss.iloc[i]),
            float(ms.iloc[i]),
            err,
            _num(np2.iloc[i]),
            _num(eps.iloc[i]) if i else None,
            _num(p_gg.iloc[i]) if i else None,
            _num(w.iloc[i]) if i else None,
            _num(p_spher.iloc[i]) if i else None,
        )
        if err <= 1e-12 * total_ss:
            e.F = e.p = e.p_gg = e.np2 = None
            e.note = (
                "no variance between participants within a condition; F is undefined"
                if name == "visualization"
                else "no variance of the participants' changes across controllers within a condition; F is undefined"
            )
        effects.append(e)
    return effects


def _error_ss(values: pd.DataFrame) -> dict[str, float]:
    """Each effect's error sum of squares: S/G for the between effect, A x S/G for the others.
    (Only to tell a zero error apart; the tests' numbers come from pingouin.)"""
    wide = values.pivot(index="participant", columns="alpha", values="value")
    cond = values.drop_duplicates("participant").set_index("participant")["condition"].reindex(wide.index)
    row = wide.mean(axis=1)
    between = float(wide.shape[1] * ((row - row.groupby(cond).transform("mean")) ** 2).sum())
    resid = wide - wide.groupby(cond).transform("mean")
    resid = resid.sub(resid.mean(axis=1), axis=0)
    within = float((resid.to_numpy() ** 2).sum())
    return {"visualization": between, "controller": within, "interaction": within}


def morey_normalised(values: pd.DataFrame) -> pd.DataFrame:
    """participant x alpha table with each participant's own level removed within its condition and
    the Morey factor applied (module docstring): pooled within-level variance = MS(A x S/G)."""
    wide = values.pivot(index="participant", columns="alpha", values="value")
    cond = values.drop_duplicates("participant").set_index("participant")["condition"].reindex(wide.index)
    n, k = wide.shape
    g = cond.nunique()
    row = wide.mean(axis=1)
    resid = (wide - wide.groupby(cond).transform("mean")).sub(row - row.groupby(cond).transform("mean"), axis=0)
    c = math.sqrt(k * (n - 1) / ((n - g) * (k - 1)))
    return resid * c + wide.mean(axis=0)


def _dunnett(samples, control):
    kwargs = {}
    params = inspect.signature(scipy.stats.dunnett).parameters
    if "rng" in params:
        kwargs["rng"] = np.random.default_rng(DUNNETT_SEED)
    else:  # scipy < 1.15
        kwargs["random_state"] = np.random.default_rng(DUNNETT_SEED)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        return scipy.stats.dunnett(*samples, control=control, **kwargs)


def _pooled_zero(samples, control) -> bool:
    parts = [np.asarray(s, float) for s in (*samples, control)]
    ss = sum(float(((s - s.mean()) ** 2).sum()) for s in parts)
    scale = max(float(np.abs(np.concatenate(parts)).max()), 1.0)
    return ss <= 1e-24 * scale * scale * sum(len(s) for s in parts)


def dunnett_within(values: pd.DataFrame, what: str = "measure") -> DunnettResult:
    """Each controller level against alpha = 0, within participants (module docstring)."""
    normal = morey_normalised(values)
    if BASELINE_ALPHA not in normal.columns:
        raise Degenerate(f"{what}: no alpha {alpha_label(BASELINE_ALPHA)} baseline to compare the controllers with")
    levels = [a for a in normal.columns if a != BASELINE_ALPHA]
    samples = [normal[a].to_numpy() for a in levels]
    control = normal[BASELINE_ALPHA].to_numpy()
    if _pooled_zero(samples, control):
        raise Degenerate(
            f"{what}: the participants' changes across controllers do not vary; Dunnett's test is undefined"
        )
    res = _dunnett(samples, control)
    df = sum(len(s) for s in samples) + len(control) - len(samples) - 1
    return DunnettResult(
        "controller",
        BASELINE_ALPHA,
        df,
        [Comparison(a, float(t), float(p)) for a, t, p in zip(levels, res.statistic, res.pvalue)],
    )


def dunnett_between(values: pd.DataFrame, what: str = "measure") -> DunnettResult:
    """Each visualization against "none", on the participants' means over the controllers."""
    means = values.groupby(["participant", "condition"], sort=False)["value"].mean().reset_index()
    levels = [c for c in CONDITIONS if c != BASELINE_CONDITION]
    samples = [means.loc[means["condition"] == c, "value"].to_numpy() for c in levels]
    control = means.loc[means["condition"] == BASELINE_CONDITION, "value"].to_numpy()
    if min(len(s) for s in (*samples, control)) < MIN_PER_CONDITION:
        raise Degenerate(f"{what}: Dunnett's test needs at least {MIN_PER_CONDITION} participants per condition")
    if _pooled_zero(samples, control):
        raise Degenerate(f"{what}: participants do not vary within conditions; Dunnett's test is undefined")
    res = _dunnett(samples, control)
    df = sum(len(s) for s in samples) + len(control) - len(samples) - 1
    return DunnettResult(
        "visualization",
        BASELINE_CONDITION,
        df,
        [Comparison(c, float(t), float(p)) for c, t, p in zip(levels, res.statistic, res.pvalue)],
    )


def one_way(table: pd.DataFrame, column: str, what: str) -> OneWay:
    """scipy.stats.f_oneway of ``column`` across the three conditions (one row per participant)."""
    groups = [table.loc[table["condition"] == c, column].to_numpy(float) for c in CONDITIONS]
    require_cells(table, what)
    n = sum(len(g) for g in groups)
    df1, df2 = len(groups) - 1, n - len(groups)
    values = np.concatenate(groups)
    if not values.max() > values.min():
        return OneWay(None, df1, df2, None, f"every participant has {values[0]:g}; there is no variance to test")
    if all(g.max() == g.min() for g in groups):
        return OneWay(
            None,
            df1,
            df2,
            None,
            "no variance within conditions (each condition's participants all have the same value); F is undefined",
        )
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = scipy.stats.f_oneway(*groups)
    return OneWay(_num(res.statistic), df1, df2, _num(res.pvalue))


def cronbach(items: pd.DataFrame, what: str = "scale") -> tuple[float, tuple[float, float]]:
    """pingouin.cronbach_alpha over the answer sheets (rows) of the scale's items (columns)."""
    import pingouin

    if len(items) < 3:
        raise Degenerate(
            f"{what}: {len(items)} answer sheet{'s' if len(items) != 1 else ''}; Cronbach's alpha needs at least 3"
        )
    if (items.var(ddof=1) == 0).any() or items.sum(axis=1).var(ddof=1) == 0:
        raise Degenerate(
            f"{what}: an item (or the total) has the same response on every sheet; Cronbach's alpha is undefined"
        )
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        alpha, ci = pingouin.cronbach_alpha(data=items)
    return float(alpha), (float(ci[0]), float(ci[1]))
