"""From the simulations to the answer: power per test and N with its interval, the effect sizes
across studies, the analytic cross-check, ``power.json``, the power-curve figure and a table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rig.power.analytic import analytic_power, cohens_f, participant_means
from rig.power.draws import study_members
from rig.power.engine import Simulations
from rig.power.interval import power_interval
from rig.power.outcome import PAPER_TESTS, significant, study_data
from rig.power.settings import PowerSettings

__all__ = ["summarize", "write_report", "table_text"]

#: The measures whose visualization (between-participants) effect is cross-checked analytically.
BETWEEN = {
    "acceptance": "acceptance by visualization",
    "sus": "SUS by visualization",
    "predictability": "predictability by visualization",
}


def _spread(values: list[float]) -> dict | None:
    if not values:
        return None
    v = np.array(values)
    return {
        "mean": float(v.mean()),
        "sd": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
        "q05": float(np.quantile(v, 0.05)),
        "median": float(np.median(v)),
        "q95": float(np.quantile(v, 0.95)),
    }


def summarize(settings: PowerSettings, sims: Simulations) -> dict:
    """power.json's content (see the README's "Power" section for each field)."""
    pool, studies = sims
    members = {
        n: [study_members(settings.seed, n, i, settings.pool) for i in range(settings.studies)]
        for n in settings.participants
    }
    tests: list[dict[str, Any]] = []
    for test in PAPER_TESTS:
        by_n = {}
        for n in settings.participants:
            outcomes = [studies[(n, i)][test.name] for i in range(settings.studies)]
            hits = [significant(o, settings.alpha_level) for o in outcomes]
            estimate = power_interval(hits, members[n], settings.pool)
            by_n[str(n)] = dict(
                estimate.as_dict(), np2=_spread([o["np2"] for o in outcomes if o.get("np2") is not None])
            )
        tests.append(
            {
                "name": test.name,
                "hypothesis": test.hypothesis,
                "measure": test.measure,
                "factor": test.factor,
                "level": test.level,
                "by_n": by_n,
            }
        )
    entries = list(pool.values())
    whole_pool = study_data(entries)  # the analysis' tables of every pool participant, read once
    analytic = {}
    for measure, name in BETWEEN.items():
        groups = participant_means(whole_pool, measure)
        f = cohens_f(groups)
        sim = next(t for t in tests if t["name"] == name)["by_n"]
        analytic[measure] = {
            "test": name,
            "cohens_f": f,
            "pool_participants": {c: len(g) for c, g in groups.items()},
            "by_n": {
                str(n): {
                    "analytic": analytic_power(f, n, settings.alpha_level),
                    "simulated": sim[str(n)]["power"],
                    "mc_se": sim[str(n)]["mc_se"],
                }
                for n in settings.participants
            },
        }
    return {
        "settings": {
            "participants": list(settings.participants),
            "studies": settings.studies,
            "alpha_level": settings.alpha_level,
            "pool_per_condition": settings.pool,
            "seed": settings.seed,
            "objects": list(settings.objects),
            "max_attempt_s": settings.max_attempt_s,
            "population": settings.population or "default (services/input/population.py FITTED)",
        },
        "pool": {"participants": len(entries), "simulated_s": sum(e.sim_s for e in entries)},
        "tests": tests,
        "analytic": analytic,
    }


def table_text(summary: dict) -> str:
    ns = summary["settings"]["participants"]
    width = max(len(t["name"]) for t in summary["tests"]) + 2
    lines = [f"{'test':<{width}}" + "".join(f"{'N = ' + str(n):>22}" for n in ns)]
    for t in summary["tests"]:
        cells = "".join(f"{b['power']:>8.2f} [{b['lo']:.2f}, {b['hi']:.2f}]" for b in (t["by_n"][str(n)] for n in ns))
        lines.append(f"{t['name']:<{width}}{cells}")
    lines.append("")
    lines.append("analytic cross-check (visualization effect on participant means, statsmodels FTestAnovaPower):")
    for measure, a in summary["analytic"].items():
        cells = ", ".join(f"N={n}: {b['simulated']:.2f} vs {b['analytic']:.2f}" for n, b in a["by_n"].items())
        lines.append(f"  {measure} (f = {a['cohens_f']:.3f}): {cells}")
    return "\n".join(lines)


def write_report(summary: dict, out: Path) -> dict[str, Path]:
    """power.json and the figure (power.png, power.pdf) into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = {"power.json": out / "power.json", "power.png": out / "power.png", "power.pdf": out / "power.pdf"}
    tmp = files["power.json"].with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(files["power.json"])
    ns = summary["settings"]["participants"]
    groups = [
        ("manipulation check", "Manipulation check: completion effort"),
        ("H1", "H1: acceptance"),
        ("H2", "H2, H3: SUS and predictability"),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, (hypothesis, title) in zip(axes, groups):
        keep = [
            t
            for t in summary["tests"]
            if t["hypothesis"] == hypothesis or (hypothesis == "H2" and t["hypothesis"] == "H3")
        ]
        for k, t in enumerate(keep):
            p = np.array([t["by_n"][str(n)]["power"] for n in ns])
            lo = np.array([t["by_n"][str(n)]["lo"] for n in ns])
            hi = np.array([t["by_n"][str(n)]["hi"] for n in ns])
            x = np.array(ns) + (k - (len(keep) - 1) / 2) * 0.4
            ax.errorbar(x, p, yerr=[p - lo, hi - p], marker="o", capsize=3, label=t["name"])
        ax.axhline(0.8, color="grey", lw=0.8, ls="--")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("participants (N / 3 per condition)")
        ax.set_xticks(ns)
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7, loc="lower right")
    axes[0].set_ylabel(f"power (share of studies with p < {summary['settings']['alpha_level']:g})")
    fig.suptitle(
        f"Simulated power, {summary['settings']['studies']} studies per N "
        f"(pool of {summary['settings']['pool_per_condition']} per condition); 95 % intervals",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(files["power.png"], dpi=110)
    fig.savefig(files["power.pdf"])
    plt.close(fig)
    return files
