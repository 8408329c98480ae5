"""From validated study data to one results dict (plain JSON types), measure by measure.

For each measure: participants without a value at every controller level are dropped (named,
with the levels they lack); the mixed ANOVA runs on the rest; a Dunnett test follows for the
controller effect (against alpha 0) and for the visualization effect (against "none") where that
effect is significant at p < 0.05 (Greenhouse-Geisser corrected when Mauchly's test rejects
sphericity); the interaction gets no post hoc test (the paper reports none). A measure the tests
cannot be run on (see stats.Degenerate) carries a ``note`` instead of tests; the other measures
are unaffected.

M and SD (SD with n - 1) of a controller level are over the participants' values at that level;
of a visualization condition over its participants' values at all the measure's levels (the
tests themselves use the units stats.py describes).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from .design import BASELINE_ALPHA, BASELINE_CONDITION, CONDITIONS, MEASURES, PRED_ITEMS, SIGNIFICANCE, alpha_label
from .paper import PAPER, PAPER_CRONBACH, PAPER_FAILURES
from .stats import Degenerate, cronbach, dunnett_between, dunnett_within, mixed_anova, one_way
from .tables import StudyData

__all__ = ["analyze"]


def _m_sd(x) -> dict:
    x = np.asarray(x, float)
    return {
        "n": int(len(x)),
        "M": float(x.mean()) if len(x) else None,
        "SD": float(x.std(ddof=1)) if len(x) > 1 else None,
    }


def _paper_effect(effect) -> dict:
    return {"F": effect.F, "df1": effect.df1, "df2": effect.df2, "p": effect.p.value, "p_below": effect.p.below}


def _paper_level(level) -> dict | None:
    if level is None:
        return None
    return {
        "M": level.M,
        "SD": level.SD,
        "p": None if level.p is None else level.p.value,
        "p_below": None if level.p is None else level.p.below,
    }


def _split_complete(values: pd.DataFrame) -> tuple[pd.DataFrame, list[dict]]:
    dropped = []
    keep = []
    for p, g in values.groupby("participant", sort=False):
        lacking = g.loc[g["value"].isna(), "alpha"]
        if len(lacking):
            dropped.append(
                {"participant": p, "condition": g["condition"].iloc[0], "missing_alphas": [float(a) for a in lacking]}
            )
        else:
            keep.append(p)
    return values[values["participant"].isin(keep)].reset_index(drop=True), dropped


def _unprefixed(error: Exception, label: str) -> str:
    """The message without the measure's name in front (the report puts it there)."""
    msg = str(error)
    return msg[len(label) + 2 :] if msg.startswith(f"{label}: ") else msg


def _measure(measure, values: pd.DataFrame) -> dict:
    complete, dropped = _split_complete(values)
    paper = PAPER.get(measure.name, {})
    out: dict = {
        "label": measure.label,
        "unit": measure.unit,
        "alphas": list(measure.alphas),
        "participants": {c: int(complete.loc[complete["condition"] == c, "participant"].nunique()) for c in CONDITIONS},
        "dropped": dropped,
        "note": None,
        "anova": None,
        "dunnett": {"controller": None, "visualization": None},
        "paper": {factor: _paper_effect(eff) for factor, (eff, _) in paper.items()},
    }
    paper_levels = {factor: levels for factor, (_, levels) in paper.items()}
    out["levels"] = {
        "controller": [
            {
                "level": a,
                **_m_sd(complete.loc[complete["alpha"] == a, "value"]),
                "paper": _paper_level(paper_levels.get("controller", {}).get(a)),
            }
            for a in measure.alphas
        ],
        "visualization": [
            {
                "level": c,
                **_m_sd(complete.loc[complete["condition"] == c, "value"]),
                "paper": _paper_level(paper_levels.get("visualization", {}).get(c)),
            }
            for c in CONDITIONS
        ],
    }
    out["cells"] = [
        {
            "condition": c,
            "alpha": a,
            **_m_sd(complete.loc[(complete["condition"] == c) & (complete["alpha"] == a), "value"]),
        }
        for c in CONDITIONS
        for a in measure.alphas
    ]
    try:
        effects = mixed_anova(complete, measure.label)
    except Degenerate as e:
        out["note"] = _unprefixed(e, measure.label)
        return out
    out["anova"] = {e.effect: e.as_dict() for e in effects}
    by_name = {e.effect: e for e in effects}
    for factor, run in (("controller", dunnett_within), ("visualization", dunnett_between)):
        eff = by_name[factor]
        p = eff.p_for_post_hoc
        entry: dict = {
            "baseline": BASELINE_ALPHA if factor == "controller" else BASELINE_CONDITION,
            "run": False,
            "reason": None,
            "df": None,
            "comparisons": [],
        }
        if factor == "controller" and BASELINE_ALPHA not in measure.alphas:
            entry["reason"] = (
                f"{measure.label.lower()} has no alpha {alpha_label(BASELINE_ALPHA)} baseline"
                " (it is measured only after rounds with alpha > 0)"
            )
        elif p is None:
            entry["reason"] = f"the {factor} effect is undefined ({eff.note})"
        elif p >= SIGNIFICANCE:
            entry["reason"] = f"the {factor} effect is not significant (p = {p:.3g} >= {SIGNIFICANCE:g})"
        else:
            try:
                res = run(complete, measure.label)
            except Degenerate as e:
                entry["reason"] = _unprefixed(e, measure.label)
            else:
                entry.update(
                    run=True,
                    df=res.df,
                    comparisons=[{"level": c.level, "statistic": c.statistic, "p": c.p} for c in res.comparisons],
                )
        out["dunnett"][factor] = entry
    return out


def analyze(data: StudyData) -> dict:
    """Every test of the paper's analysis on ``data``; see the module docstring."""
    results: dict = {
        "input": {
            "participants": {c: int((data.participants == c).sum()) for c in CONDITIONS},
            "trials": int(len(data.trials)),
            "successful_grasps": int(data.trials["success"].sum()),
            "survey_rows": int(len(data.surveys)),
        },
        "significance": SIGNIFICANCE,
        "measures": {m.name: _measure(m, data.values[m.name]) for m in MEASURES},
    }
    fails: dict[str, Any] = {
        "levels": [
            {"condition": c, **_m_sd(data.failures.loc[data.failures["condition"] == c, "failures"])}
            for c in CONDITIONS
        ],
        "paper": _paper_effect(PAPER_FAILURES),
    }
    try:
        res = one_way(data.failures, "failures", "grasp failures")
        fails.update(F=res.F, df1=res.df1, df2=res.df2, p=res.p, note=res.note)
    except Degenerate as e:
        fails.update(F=None, df1=None, df2=None, p=None, note=_unprefixed(e, "grasp failures"))
    results["failures"] = fails

    items = data.pred_items[list(PRED_ITEMS)]
    cron = {"items": list(PRED_ITEMS), "sheets": int(len(items)), "paper": PAPER_CRONBACH}
    try:
        a, ci = cronbach(items, "predictability scale")
        cron.update(alpha=a, ci95=list(ci), note=None)
    except Degenerate as e:
        cron.update(alpha=None, ci95=None, note=_unprefixed(e, "predictability scale"))
    results["cronbach"] = cron
    cut = data.trials[~data.trials["complete"]]
    results["input"]["incomplete_trials"] = [
        {"participant": r.participant, "round": int(r.round), "object": r.object} for r in cut.itertuples()
    ]
    results["notes"] = _notes(results)
    return results


def _notes(results: dict) -> list[str]:
    """Every reason a part of the analysis was not run, one line each (also on stderr)."""
    notes = []
    cut = results["input"]["incomplete_trials"]
    if cut:
        shown = ", ".join(f"{t['participant']} round {t['round']} object {t['object']}" for t in cut)
        notes.append(
            f"{len(cut)} trial{'s' if len(cut) > 1 else ''} recorded incompletely (complete = false),"
            f" kept in the analysis: {shown}"
        )
    for name, m in results["measures"].items():
        for d in m["dropped"]:
            notes.append(
                f"{m['label']}: participant {d['participant']} ({d['condition']}) left out: no value at alpha "
                f"{', '.join(alpha_label(a) for a in d['missing_alphas'])}"
            )
        if m["note"]:
            notes.append(f"{m['label']}: not analysed: {m['note']}")
        for effect in (m["anova"] or {}).values():
            if effect["note"]:
                notes.append(f"{m['label']}: {effect['effect']}: {effect['note']}")
    if results["failures"]["note"]:
        notes.append(f"grasp failures: {results['failures']['note']}")
    if results["cronbach"]["note"]:
        notes.append(f"Cronbach's alpha: {results['cronbach']['note']}")
    return notes
