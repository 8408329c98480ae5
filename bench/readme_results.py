"""The README's two study tables (effects, and levels beside the paper's) from a study's
``results.json`` (``python -m analysis ... --out DIR`` writes it; ``rig study`` runs that).

    python -m bench.readme_results study-results/results.json

Prints markdown: the README's "simulated study's results" section is this output, so the
figures there can be reproduced by the study's command and this one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

_EFFECTS = ("controller", "visualization", "interaction")


def _p(p: float, below: bool = False) -> str:
    return "p < 0.0001" if below or p < 1e-4 else f"p = {p:.4f}" if p < 1e-3 else f"p = {p:.3f}"


def _f(e: dict) -> str:
    return f"F({e['df1']}, {e['df2']}) = {e['F']:.2f}, {_p(e['p'], e.get('p_below', False))}"


def _level_name(level: object) -> str:
    return f"alpha = {level:g}" if isinstance(level, float) else str(level)


def _m_sd(m: float | None, sd: float | None) -> str:
    return "-" if m is None else f"{m:.1f} ({sd:.1f})"


def tables(results: dict) -> str:
    """The effects table, the levels table and the failures and Cronbach lines, in markdown."""
    out = ["| measure | effect | rig: F(df1, df2), p | paper: F(df1, df2), p |", "|---|---|---|---|"]
    for measure in results["measures"].values():
        for effect in _EFFECTS:
            paper = measure["paper"].get(effect)
            out.append(
                f"| {measure['label']} | {effect} | {_f(measure['anova'][effect])} | {_f(paper) if paper else '-'} |"
            )
    out += ["", "| measure | level | rig M (SD) | paper M (SD) |", "|---|---|---|---|"]
    for measure in results["measures"].values():
        for factor in ("controller", "visualization"):
            for level in measure["levels"][factor]:
                paper = level.get("paper") or {}
                out.append(
                    f"| {measure['label']} | {_level_name(level['level'])} | {_m_sd(level['M'], level['SD'])} | "
                    f"{_m_sd(paper.get('M'), paper.get('SD'))} |"
                )
    failures, cronbach = results["failures"], results["cronbach"]
    out += [
        "",
        f"Grasp failures, one-way ANOVA across conditions: {_f(failures)} (paper: {_f(failures['paper'])}).",
        f"Cronbach's alpha of the predictability items: {cronbach['alpha']:.2f} (paper {cronbach['paper']}).",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="a study's results.json")
    args = parser.parse_args(argv)
    print(tables(json.loads(args.results.read_text())))


if __name__ == "__main__":
    main()
