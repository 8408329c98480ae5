"""A figure in the style of the paper's Figure 3: one panel per measure, bars of the condition x
alpha cell means grouped by visualization condition, SD error bars, and * for Dunnett's tests at
p < 0.05: a bracket from "none" to a condition that differs from it (between participants), and a
* after a controller's legend entry when it differs from alpha = 0 (within participants, pooled
over the conditions). Drawn with matplotlib's Agg backend (no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .design import ALPHAS, CONDITIONS, SIGNIFICANCE, alpha_label  # noqa: E402

__all__ = ["PANELS", "draw", "save"]

#: the paper's panels (A) acceptance, (B) SUS, (C) predictability, then completion effort
PANELS = ("acceptance", "sus", "predictability", "completion_effort")
_CONDITION_NAMES = {"none": "No Visualization", "goal": "Goal Only", "goal+trajectory": "Goal + Trajectory"}


def _significant(dunnett: dict | None) -> set:
    if not dunnett or not dunnett["run"]:
        return set()
    return {c["level"] for c in dunnett["comparisons"] if c["p"] < SIGNIFICANCE}


def _panel(ax, m: dict, letter: str) -> None:
    alphas = m["alphas"]
    cells = {(c["condition"], c["alpha"]): c for c in m["cells"]}
    width = 0.8 / len(alphas)
    shades = plt.get_cmap("Blues")(np.linspace(0.35, 0.9, len(ALPHAS)))
    within = _significant(m["dunnett"]["controller"])
    top = 0.0
    for j, a in enumerate(alphas):
        xs = np.arange(len(CONDITIONS)) + (j - (len(alphas) - 1) / 2) * width
        means = [cells[(c, a)]["M"] for c in CONDITIONS]
        sds = [cells[(c, a)]["SD"] for c in CONDITIONS]
        means = [np.nan if v is None else v for v in means]
        sds = [np.nan if v is None else v for v in sds]  # one participant: no SD, no error bar
        label = f"α = {alpha_label(a)}" + (" *" if a in within else "")
        ax.bar(
            xs,
            means,
            width,
            yerr=sds,
            capsize=2,
            label=label,
            color=shades[ALPHAS.index(a)],
            edgecolor="black",
            linewidth=0.4,
            error_kw={"elinewidth": 0.8},
        )
        reach = np.add(means, np.nan_to_num(sds))
        top = max(top, float(np.nanmax(reach)) if np.isfinite(reach).any() else 0.0)
    between = _significant(m["dunnett"]["visualization"])
    step = 0.08 * top if top > 0 else 1.0
    y = top + step * 0.5
    for i, c in enumerate(CONDITIONS):
        if c in between:
            ax.plot([0, 0, i, i], [y, y + step * 0.3, y + step * 0.3, y], color="black", linewidth=0.8)
            ax.text(i / 2, y + step * 0.35, "*", ha="center", va="bottom", fontsize=12)
            y += step
    ax.set_ylim(0, max(y + step * 0.5, top * 1.15, 1e-9))
    ax.set_xticks(range(len(CONDITIONS)), [_CONDITION_NAMES[c] for c in CONDITIONS], fontsize=8)
    ax.set_title(f"({letter}) {m['label']}" + (" (not analysed: see the notes)" if m["note"] else ""), fontsize=10)
    ax.set_ylabel(m["unit"], fontsize=8)
    ax.legend(fontsize=7, frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=len(alphas))


def draw(results: dict) -> plt.Figure:
    fig, axes = plt.subplots(2, 2, figsize=(10, 8), constrained_layout=True)
    for ax, name, letter in zip(axes.flat, PANELS, "ABCD"):
        _panel(ax, results["measures"][name], letter)
    fig.text(
        0.5,
        -0.01,
        "Bars: mean, error bars: SD. * Dunnett's test, p < 0.05: a bracket, that condition against"
        " No Visualization; in a legend, that controller against α = 0 (pooled over the conditions).",
        ha="center",
        va="top",
        fontsize=8,
    )
    return fig


def save(results: dict, out_dir: str | Path) -> list[Path]:
    """figure.png (150 dpi) and figure.pdf in ``out_dir``."""
    out_dir = Path(out_dir)
    fig = draw(results)
    paths = [out_dir / "figure.png", out_dir / "figure.pdf"]
    try:
        fig.savefig(paths[0], dpi=150, bbox_inches="tight")
        fig.savefig(paths[1], bbox_inches="tight")
    finally:
        plt.close(fig)
    return paths
