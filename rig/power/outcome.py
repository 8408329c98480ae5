"""One simulated study's outcome: the study's own analysis (``analysis``: the tables' validation,
the mixed ANOVAs, the Dunnett tests, exactly as ``python -m analysis`` runs them on a real study)
on the tables of the drawn participants, reduced to the p values and effect sizes of the paper's
tests.

Kept are the p values, not a yes/no at some level, so one run answers for any
``--alpha-level`` up to the analysis' own 0.05 (a post hoc test is run only where its effect
reached 0.05). The paper's tests (``PAPER_TESTS``):

- the manipulation check: completion effort's controller effect, then Dunnett of each assisted
  level against alpha 0;
- H1: acceptance's visualization effect, then Dunnett of goal+trajectory (and goal) against none;
- H2: SUS's visualization effect; H3: predictability's visualization effect.
"""

from __future__ import annotations

import csv
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rig.power.pool import PoolEntry
from services.recorder.tables import TRIAL_COLUMNS, write_surveys

__all__ = ["PAPER_TESTS", "PaperTest", "study_data", "study_outcome", "significant"]


@dataclass(frozen=True)
class PaperTest:
    """One test of the paper: the effect of ``factor`` on ``measure`` (level None), or a Dunnett
    comparison of ``level`` against the factor's baseline (run only when the effect is significant)."""

    name: str
    hypothesis: str
    measure: str
    factor: str  # controller | visualization
    level: float | str | None = None


PAPER_TESTS: tuple[PaperTest, ...] = (
    PaperTest("effort by controller", "manipulation check", "completion_effort", "controller"),
    PaperTest("effort: alpha 0.25 vs 0", "manipulation check", "completion_effort", "controller", 0.25),
    PaperTest("effort: alpha 0.5 vs 0", "manipulation check", "completion_effort", "controller", 0.5),
    PaperTest("effort: alpha 0.99 vs 0", "manipulation check", "completion_effort", "controller", 0.99),
    PaperTest("acceptance by visualization", "H1", "acceptance", "visualization"),
    PaperTest("acceptance: goal+trajectory vs none", "H1", "acceptance", "visualization", "goal+trajectory"),
    PaperTest("acceptance: goal vs none", "H1", "acceptance", "visualization", "goal"),
    PaperTest("SUS by visualization", "H2", "sus", "visualization"),
    PaperTest("predictability by visualization", "H3", "predictability", "visualization"),
)


def study_data(entries: list[PoolEntry]):
    """The analysis' validated ``StudyData`` of the study made of ``entries`` (participant k named
    S01, S02, ... in the order given): the tables written and read as ``python -m analysis``
    reads a real study's."""
    from analysis.tables import load  # the analysis stack: imported where the task runs

    with tempfile.TemporaryDirectory(prefix="sc-power-") as tmp:
        trials, surveys = Path(tmp) / "trials.csv", Path(tmp) / "surveys.csv"
        with open(trials, "w", newline="") as f:
            writer = csv.DictWriter(f, TRIAL_COLUMNS)
            writer.writeheader()
            for k, entry in enumerate(entries):
                writer.writerows(dict(row, participant=f"S{k + 1:02d}") for row in entry.trials)
        write_surveys(surveys, [dict(a, participant=f"S{k + 1:02d}") for k, e in enumerate(entries) for a in e.answers])
        return load(trials, surveys)


def study_outcome(entries: list[PoolEntry]) -> dict:
    """{test name: {"p": its p or None, "np2": partial eta squared of its effect or None, "gate":
    its effect's p}} of the study made of ``entries``."""
    from analysis.pipeline import analyze

    results = analyze(study_data(entries))
    return {t.name: _test(results["measures"][t.measure], t) for t in PAPER_TESTS}


def _test(measure: dict, test: PaperTest) -> dict:
    effect = (measure.get("anova") or {}).get(test.factor)
    np2 = effect.get("np2") if effect else None
    if effect is None:
        return {"p": None, "np2": None, "gate": None}
    gate = _p_for_post_hoc(effect)
    if test.level is None:
        return {"p": gate, "np2": np2, "gate": gate}
    comparisons = {c["level"]: c["p"] for c in measure["dunnett"][test.factor]["comparisons"]}
    return {"p": comparisons.get(test.level), "np2": np2, "gate": gate}


def _p_for_post_hoc(effect: dict) -> float | None:
    """The effect's p as the analysis decides on it: Greenhouse-Geisser corrected when Mauchly's
    test rejects sphericity (analysis.stats.Effect.p_for_post_hoc)."""
    from analysis.stats import Effect

    return Effect(**effect).p_for_post_hoc


def significant(result: dict, alpha_level: float) -> bool:
    """Did the test reach ``alpha_level``? A Dunnett comparison only when its effect did too."""
    p, gate = result.get("p"), result.get("gate")
    return p is not None and p < alpha_level and gate is not None and gate < alpha_level
