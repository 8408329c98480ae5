"""The analysis on a fixed synthetic study equals values computed independently, to 1e-6:
statsmodels' OLS (between part on the participants' means; within part with participants nested
in conditions) and the textbook sums of squares of a split-plot design, written here with numpy;
the one-way ANOVA and Cronbach's alpha against their textbook formulas. The per-participant
values are also recomputed here from the generator's own tables, not from analysis.tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.stats
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm

from analysis import analyze, load
from tests.analysis_synth import ALPHAS, CONDITIONS, synthetic_study, write_study

TOL = dict(abs=1e-6, rel=1e-6)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    trials, surveys = synthetic_study()
    t, s = write_study(tmp_path_factory.mktemp("study"), trials, surveys)
    return trials, surveys, analyze(load(t, s))


def _values(trials: pd.DataFrame, surveys: pd.DataFrame, measure: str) -> pd.DataFrame:
    """participant, condition, alpha, value: recomputed from the raw tables."""
    if measure in ("completion_effort", "acceptance"):
        column = "acceptance_pct" if measure == "acceptance" else measure
        ok = trials[trials["success"] == 1].copy()
        ok[column] = ok[column].astype(float)
        return (
            ok.groupby(["participant", "condition", "alpha"], as_index=False)[column]
            .mean()
            .rename(columns={column: "value"})
        )
    if measure == "sus":
        s = surveys[surveys["item"].str.startswith("sus")].copy()
        number = s["item"].str[3:].astype(int)
        s["points"] = np.where(number % 2 == 1, s["response"] - 1, 5 - s["response"])
        out = s.groupby(["participant", "condition", "alpha"], as_index=False)["points"].sum()
        return out.assign(value=out["points"] * 2.5).drop(columns="points")
    p = surveys[surveys["item"].isin(["pred1", "pred2"])]
    return (
        p.groupby(["participant", "condition", "alpha"], as_index=False)["response"]
        .mean()
        .rename(columns={"response": "value"})
    )


def _split_plot(values: pd.DataFrame) -> dict:
    """Textbook split-plot ANOVA (balanced groups): SS, df, F and p of the three effects, and the
    Greenhouse-Geisser epsilon of the pooled within-group covariance."""
    wide = values.pivot(index="participant", columns="alpha", values="value")
    cond = values.drop_duplicates("participant").set_index("participant")["condition"].reindex(wide.index).to_numpy()
    y = wide.to_numpy()
    n, k = y.shape
    groups = [c for c in CONDITIONS if c in set(cond)]
    g = len(groups)
    grand = y.mean()
    col = y.mean(axis=0)
    ss_total = ((y - grand) ** 2).sum()
    ss_g = ss_sg = ss_ga = 0.0
    for c in groups:
        yg = y[cond == c]
        mg = yg.mean()
        ss_g += k * len(yg) * (mg - grand) ** 2
        ss_sg += k * ((yg.mean(axis=1) - mg) ** 2).sum()
        ss_ga += len(yg) * ((yg.mean(axis=0) - mg - col + grand) ** 2).sum()
    ss_a = n * ((col - grand) ** 2).sum()
    ss_asg = ss_total - ss_g - ss_sg - ss_a - ss_ga
    df = {
        "visualization": (g - 1, n - g),
        "controller": (k - 1, (n - g) * (k - 1)),
        "interaction": ((g - 1) * (k - 1), (n - g) * (k - 1)),
    }
    ss = {"visualization": (ss_g, ss_sg), "controller": (ss_a, ss_asg), "interaction": (ss_ga, ss_asg)}
    out = {}
    for name, (effect, error) in ss.items():
        d1, d2 = df[name]
        f = (effect / d1) / (error / d2)
        out[name] = {"F": f, "df1": d1, "df2": d2, "p": scipy.stats.f.sf(f, d1, d2)}
    # Greenhouse-Geisser: orthonormal contrasts of the within-group-centred data
    resid = y - np.vstack([y[cond == c].mean(axis=0) for c in cond])
    contrasts = np.linalg.qr(np.vstack([np.ones(k), np.eye(k)[:-1] - np.eye(k)[1:]]).T)[0][:, 1:]
    s = np.cov(resid @ contrasts, rowvar=False)
    eps = np.trace(s) ** 2 / ((k - 1) * np.trace(s @ s))
    out["eps"] = eps
    out["ms_asg"] = ss_asg / df["controller"][1]
    out["ms_sg"] = ss_sg / df["visualization"][1]
    return out


def _statsmodels(values: pd.DataFrame) -> dict:
    """Between effect: OLS of the participants' means on condition. Within effects: OLS with the
    participants nested in conditions, sequential sums of squares, residual = A x S/G."""
    means = values.groupby(["participant", "condition"], as_index=False)["value"].mean()
    between = anova_lm(smf.ols("value ~ C(condition)", data=means).fit())
    v = values.copy()
    v["slot"] = v.groupby("condition")["participant"].transform(lambda s: pd.factorize(s)[0])
    v["alpha"] = v["alpha"].map(lambda a: f"a{a}")
    within = anova_lm(smf.ols("value ~ C(condition) * C(alpha) + C(condition):C(slot)", data=v).fit(), typ=1)
    row = {
        "visualization": between.loc["C(condition)"],
        "controller": within.loc["C(alpha)"],
        "interaction": within.loc["C(condition):C(alpha)"],
    }
    df2 = {
        "visualization": between.loc["Residual", "df"],
        "controller": within.loc["Residual", "df"],
        "interaction": within.loc["Residual", "df"],
    }
    return {name: {"F": r["F"], "df1": r["df"], "df2": df2[name], "p": r["PR(>F)"]} for name, r in row.items()}


@pytest.mark.parametrize("measure", ["completion_effort", "acceptance", "sus", "predictability"])
def test_mixed_anova_equals_the_textbook_and_statsmodels(study, measure):
    trials, surveys, results = study
    values = _values(trials, surveys, measure)
    ours = results["measures"][measure]["anova"]
    book, ols = _split_plot(values), _statsmodels(values)
    for effect in ("visualization", "controller", "interaction"):
        for reference in (book, ols):
            ref = reference[effect]
            assert ours[effect]["df1"] == ref["df1"] and ours[effect]["df2"] == ref["df2"], (measure, effect)
            assert ours[effect]["F"] == pytest.approx(ref["F"], **TOL), (measure, effect)
            assert ours[effect]["p"] == pytest.approx(ref["p"], **TOL), (measure, effect)
    # Greenhouse-Geisser epsilon and corrected p of the within effects
    for effect in ("controller", "interaction"):
        assert ours[effect]["eps"] == pytest.approx(book["eps"], **TOL)
        e = book["eps"]
        p_gg = scipy.stats.f.sf(book[effect]["F"], e * book[effect]["df1"], e * book[effect]["df2"])
        assert ours[effect]["p_gg"] == pytest.approx(p_gg, **TOL)


def test_the_data_set_has_its_built_in_effects(study):
    """So the comparisons above are of real effects, not of noise only."""
    m = study[2]["measures"]
    assert m["completion_effort"]["anova"]["controller"]["p"] < 1e-6
    assert m["acceptance"]["anova"]["visualization"]["p"] < 1e-3
    assert m["predictability"]["anova"]["visualization"]["p"] < 0.05
    assert m["acceptance"]["dunnett"]["visualization"]["run"]
    assert m["completion_effort"]["dunnett"]["controller"]["run"]
    assert all(v["n"] == 27 for v in m["completion_effort"]["levels"]["controller"])


def test_cell_means_and_sds(study):
    trials, surveys, results = study
    values = _values(trials, surveys, "acceptance")
    cells = {(c["condition"], c["alpha"]): c for c in results["measures"]["acceptance"]["cells"]}
    for (cond, alpha), g in values.groupby(["condition", "alpha"]):
        assert cells[(cond, alpha)]["M"] == pytest.approx(g["value"].mean(), **TOL)
        assert cells[(cond, alpha)]["SD"] == pytest.approx(g["value"].std(ddof=1), **TOL)
        assert cells[(cond, alpha)]["n"] == 9


def test_dunnett_statistics_are_the_repeated_measures_and_between_contrasts(study):
    """Within: (M_j - M_0) / sqrt(2 MS(A x S/G) / N); between, on the participants' means:
    (M_g - M_none) / sqrt(2 MS(S/G) / (k n))."""
    trials, surveys, results = study
    for measure in ("completion_effort", "acceptance"):
        values = _values(trials, surveys, measure)
        book = _split_plot(values)
        n_participants = values["participant"].nunique()
        mean = values.groupby("alpha")["value"].mean()
        d = results["measures"][measure]["dunnett"]["controller"]
        assert d["run"]
        for c in d["comparisons"]:
            t = (mean[c["level"]] - mean[0.0]) / np.sqrt(2 * book["ms_asg"] / n_participants)
            assert c["statistic"] == pytest.approx(t, **TOL), (measure, c)
    values = _values(trials, surveys, "acceptance")
    book = _split_plot(values)
    means = values.groupby("condition")["value"].mean()
    d = results["measures"]["acceptance"]["dunnett"]["visualization"]
    for c in d["comparisons"]:
        t = (means[c["level"]] - means["none"]) / np.sqrt(2 * book["ms_sg"] / (len(ALPHAS) * 9))
        assert c["statistic"] == pytest.approx(t, **TOL)
        assert 0 <= c["p"] <= 1


def test_failures_one_way_anova_equals_the_textbook_f(study):
    trials, _, results = study
    totals = trials.groupby(["participant", "condition"], as_index=False)["failures"].sum()
    groups = [totals.loc[totals["condition"] == c, "failures"].to_numpy(float) for c in CONDITIONS]
    grand = totals["failures"].mean()
    ss_b = sum(len(x) * (x.mean() - grand) ** 2 for x in groups)
    ss_w = sum(((x - x.mean()) ** 2).sum() for x in groups)
    df1, df2 = len(groups) - 1, len(totals) - len(groups)
    f = (ss_b / df1) / (ss_w / df2)
    ours = results["failures"]
    assert (ours["df1"], ours["df2"]) == (df1, df2) == (2, 24)
    assert ours["F"] == pytest.approx(f, **TOL)
    assert ours["p"] == pytest.approx(scipy.stats.f.sf(f, df1, df2), **TOL)


def test_cronbach_alpha_equals_the_textbook_formula(study):
    _, surveys, results = study
    items = (
        surveys[surveys["item"].isin(["pred1", "pred2"])]
        .pivot_table(index=["participant", "alpha"], columns="item", values="response")
        .to_numpy(float)
    )
    k = items.shape[1]
    alpha = k / (k - 1) * (1 - items.var(axis=0, ddof=1).sum() / items.sum(axis=1).var(ddof=1))
    ours = results["cronbach"]
    assert ours["sheets"] == 27 * 3
    assert ours["alpha"] == pytest.approx(alpha, **TOL)
    assert ours["ci95"][0] < ours["alpha"] < ours["ci95"][1]


# With unequal groups the nested C(condition):C(slot) term has all-zero columns for the slots a
# smaller condition lacks; statsmodels warns, and its rank-based dfs and sums of squares are right.
@pytest.mark.filterwarnings("ignore::statsmodels.tools.sm_exceptions.SingularMatrixWarning")
def test_unequal_groups_still_equal_the_textbook(tmp_path):
    """Participants left out (a round without a success, a withdrawal) make the groups unequal; the
    sums of squares are then the group-size-weighted ones of the split-plot textbook."""
    trials, surveys = synthetic_study()
    gone = {"P10", "P11", "P20"}
    trials, surveys = trials[~trials["participant"].isin(gone)], surveys[~surveys["participant"].isin(gone)]
    results = analyze(load(*write_study(tmp_path, trials, surveys)))
    for measure in ("acceptance", "sus"):
        values = _values(trials, surveys, measure)
        ours = results["measures"][measure]["anova"]
        for reference in (_split_plot(values), _statsmodels(values)):
            for effect in ("visualization", "controller", "interaction"):
                assert (ours[effect]["df1"], ours[effect]["df2"]) == (
                    reference[effect]["df1"],
                    reference[effect]["df2"],
                )
                assert ours[effect]["F"] == pytest.approx(reference[effect]["F"], **TOL)
                assert ours[effect]["p"] == pytest.approx(reference[effect]["p"], **TOL)
