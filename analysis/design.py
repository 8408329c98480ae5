"""The study's design: conditions, controller levels, baselines, survey items and the measures.

After Brooks & Szafir, "Visualization of Intended Assistance for Acceptance of Shared Control":
a mixed 3 (visualization, between participants) x 4 (controller alpha, within participants)
design; alpha = 0 (pure teleoperation) is the within baseline and "none" (no visualization) the
between baseline of the post hoc Dunnett tests.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ALPHAS",
    "BASELINE_ALPHA",
    "BASELINE_CONDITION",
    "CONDITIONS",
    "LIKERT",
    "MEASURES",
    "Measure",
    "PRED_ITEMS",
    "SIGNIFICANCE",
    "SUS_ITEMS",
    "alpha_label",
    "match_alpha",
]

CONDITIONS: tuple[str, ...] = ("none", "goal", "goal+trajectory")
BASELINE_CONDITION = "none"
ALPHAS: tuple[float, ...] = (0.0, 0.25, 0.5, 0.99)
BASELINE_ALPHA = 0.0
#: the level of every test and of the figure's stars
SIGNIFICANCE = 0.05

SUS_ITEMS: tuple[str, ...] = tuple(f"sus{i}" for i in range(1, 11))
#: the paper's two predictability items, asked after each round with alpha > 0:
#: pred1 "I understood why the robot moved the way it did", pred2 "I found the robot's movement predictable"
PRED_ITEMS: tuple[str, ...] = ("pred1", "pred2")
LIKERT = (1, 5)


@dataclass(frozen=True)
class Measure:
    name: str  # key in the results and the JSON
    label: str  # for the table and the figure
    unit: str
    alphas: tuple[float, ...]  # the controller levels it is measured at


MEASURES: tuple[Measure, ...] = (
    Measure("completion_effort", "Completion effort", "user actions per successful grasp", ALPHAS),
    Measure(
        "acceptance", "Acceptance of assistance", "% of a successful grasp's trajectory with no user input", ALPHAS
    ),
    Measure("sus", "Usability (SUS)", "SUS score, 0-100", ALPHAS),
    Measure("predictability", "Predictability", "mean of the two 5-point items", tuple(a for a in ALPHAS if a > 0)),
)


def match_alpha(value: float) -> float | None:
    """The design's alpha level equal to ``value`` (within 1e-9), or None."""
    for a in ALPHAS:
        if abs(value - a) <= 1e-9:
            return a
    return None


def alpha_label(alpha: float) -> str:
    return f"{alpha:g}"
