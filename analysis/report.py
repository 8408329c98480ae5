"""The results as the paper reports them (a Markdown table) and as JSON (every F, df and p)."""

from __future__ import annotations

import json
import math

import numpy as np

from .design import CONDITIONS, alpha_label

__all__ = ["fmt_p", "markdown", "to_json", "plain"]

_EFFECT_NAMES = {
    "visualization": "visualization",
    "controller": "controller",
    "interaction": "visualization x controller",
}


def plain(obj):
    """``obj`` with numpy scalars as Python numbers and NaN/inf as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


def to_json(results: dict) -> str:
    return json.dumps(plain(results), indent=2, allow_nan=False)


def fmt_p(p: float | None, below: bool = False) -> str:
    if p is None:
        return "-"
    if below:
        return f"< {p:g}"
    if p < 0.0001:
        return "< 0.0001"
    if p < 0.001:
        return f"{p:.4f}"
    return f"{p:.3f}"


def _f(effect: dict | None) -> str:
    if effect is None or effect.get("F") is None:
        return "-"
    return f"F({effect['df1']}, {effect['df2']}) = {effect['F']:.2f}"


def _num(x, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _paper_effect(paper: dict | None) -> str:
    if not paper:
        return ""
    p = f"p < {paper['p']:g}" if paper["p_below"] else f"p = {paper['p']:.3f}"
    return f"F({paper['df1']}, {paper['df2']}) = {paper['F']:.2f}, {p}"


def _paper_num(x) -> str:
    return "" if x is None else f"{x:g}"  # as the paper prints it


def _level_name(factor: str, level) -> str:
    return f"alpha = {alpha_label(level)}" if factor == "controller" else str(level)


def _measure_md(m: dict) -> list[str]:
    lines = [f"## {m['label']} ({m['unit']})", ""]
    n = m["participants"]
    lines.append(
        f"{sum(n.values())} participants with a value at every level ({', '.join(f'{c} {n[c]}' for c in CONDITIONS)})."
    )
    lines.append("")
    if m["note"]:
        lines += [f"Not analysed: {m['note']}", ""]
    else:
        lines += ["| effect | F | p | p (Greenhouse-Geisser) | paper |", "|---|---|---|---|---|"]
        for key, effect in m["anova"].items():
            gg = "" if key == "visualization" else fmt_p(effect["p_gg"])
            shown = _f(effect) if effect["F"] is not None else f"undefined ({effect['note']})"
            lines.append(
                f"| {_EFFECT_NAMES[key]} | {shown} | {fmt_p(effect['p'])} | {gg} | "
                f"{_paper_effect(m['paper'].get(key))} |"
            )
        lines.append("")
    for factor in ("controller", "visualization"):
        d = m["dunnett"][factor]
        baseline = _level_name(factor, d["baseline"]) if d else None
        p_by_level = {c["level"]: c["p"] for c in d["comparisons"]} if d and d["run"] else {}
        if d is None:
            head = "no post hoc test"
        elif d["run"]:
            head = f"Dunnett's test against {baseline} (df {d['df']})"
        else:
            head = f"no Dunnett's test against {baseline}: {d['reason']}"
        lines += [
            f"{factor.capitalize()} levels; {head}.",
            "",
            f"| {factor} | n | M | SD | p vs baseline | paper M | paper SD | paper p |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for lv in m["levels"][factor]:
            level = lv["level"]
            is_base = d is not None and level == d["baseline"]
            p = "(baseline)" if is_base else fmt_p(p_by_level.get(level)) if p_by_level else ""
            paper = lv["paper"] or {}
            paper_p = fmt_p(paper["p"], paper["p_below"]) if paper.get("p") is not None else ""
            lines.append(
                f"| {_level_name(factor, level)} | {lv['n']} | {_num(lv['M'])} | {_num(lv['SD'])} | {p} | "
                f"{_paper_num(paper.get('M'))} | {_paper_num(paper.get('SD'))} | {paper_p} |"
            )
        lines.append("")
    alphas = m["alphas"]
    lines += [
        "Cells, M (SD):",
        "",
        "| condition | " + " | ".join(f"alpha = {alpha_label(a)}" for a in alphas) + " |",
        "|---|" + "---|" * len(alphas),
    ]
    cells = {(c["condition"], c["alpha"]): c for c in m["cells"]}
    for cond in CONDITIONS:
        row = []
        for a in alphas:
            c = cells[(cond, a)]
            row.append("-" if c["M"] is None else f"{c['M']:.2f} ({_num(c['SD'])})")
        lines.append(f"| {cond} | " + " | ".join(row) + " |")
    lines.append("")
    return lines


def markdown(results: dict) -> str:
    inp = results["input"]
    n = inp["participants"]
    lines = [
        "# Results",
        "",
        f"{sum(n.values())} participants ({', '.join(f'{c} {n[c]}' for c in CONDITIONS)});"
        f" {inp['trials']} grasp trials,"
        f" {inp['successful_grasps']} successful; {inp['survey_rows']} survey answers.",
        "",
        "Mixed-design ANOVAs with visualization between and controller (alpha) within participants;"
        " p uncorrected as in the paper, Greenhouse-Geisser corrected beside it. Where an effect is"
        f" significant (p < {results['significance']:g}), Dunnett's test against alpha = 0 (within participants)"
        " or against none (between). Paper: Brooks & Szafir's reported values.",
        "",
    ]
    for m in results["measures"].values():
        lines += _measure_md(m)
    f = results["failures"]
    lines += ["## Grasp failures (per participant, summed over the rounds)", ""]
    test = (
        f"One-way ANOVA across the conditions: {_f(f)}, p = {fmt_p(f['p'])}"
        if f["F"] is not None
        else f"One-way ANOVA across the conditions: not computable: {f['note']}"
    )
    lines += [test + f" (paper: {_paper_effect(f['paper'])}).", "", "| condition | n | M | SD |", "|---|---|---|---|"]
    for lv in f["levels"]:
        lines.append(f"| {lv['condition']} | {lv['n']} | {_num(lv['M'])} | {_num(lv['SD'])} |")
    lines.append("")
    c = results["cronbach"]
    lines += ["## Predictability scale", ""]
    if c["alpha"] is not None:
        lines.append(
            f"Cronbach's alpha of {', '.join(c['items'])} = {c['alpha']:.3f} (95% CI {c['ci95'][0]:.3f}"
            f" to {c['ci95'][1]:.3f}; {c['sheets']} answer sheets) (paper: {c['paper']:.3f})."
        )
    else:
        lines.append(f"Cronbach's alpha: not computable: {c['note']} (paper: {c['paper']:.3f}).")
    lines.append("")
    if results["notes"]:
        lines += ["## Notes", ""] + [f"- {note}" for note in results["notes"]] + [""]
    return "\n".join(lines)
