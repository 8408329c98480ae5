"""The values Brooks & Szafir report, for a "paper" column beside ours.

Copied from "Visualization of Intended Assistance for Acceptance of Shared Control", section
"Analysis and Results" (27 participants, 9 per visualization condition; 322 successful grasps)
and section "Measures" (Cronbach's alpha of the predictability scale). A p the paper gives only
as "p < 0.0001" is stored as PaperP(0.0001, below=True). The paper reports M and SD only for the
levels of the effect it found significant (plus SUS, where it gave all three conditions), so the
other levels have no paper value.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PaperEffect", "PaperLevel", "PaperP", "PAPER"]


@dataclass(frozen=True)
class PaperP:
    value: float
    below: bool = False  # "p < value"

    def __str__(self) -> str:
        return f"< {self.value:g}" if self.below else f"{self.value:.3f}"


@dataclass(frozen=True)
class PaperEffect:
    F: float
    df1: int
    df2: int
    p: PaperP


@dataclass(frozen=True)
class PaperLevel:
    M: float
    SD: float
    p: PaperP | None = None  # Dunnett's p against the baseline (None for the baseline itself)


#: measure -> {"controller"|"visualization": (effect, {level: PaperLevel})}; level = alpha or condition
PAPER: dict = {
    # "controller type has a significant effect on completion effort F(3,72) = 13.05, p < 0.0001.
    # A post hoc Dunnett's test against the alpha = 0 baseline (M = 88.77, SD = 35.85) shows
    # significant improvements for alpha = 0.5 (M = 65.07, SD = 54.28, p = 0.014) and alpha = 0.99
    # (M = 43.62, SD = 45.17, p < 0.0001) controllers, but none for the alpha = 0.25 controller
    # (M = 85.48, SD = 38.70, p = 0.959)."
    "completion_effort": {
        "controller": (
            PaperEffect(13.05, 3, 72, PaperP(0.0001, below=True)),
            {
                0.0: PaperLevel(88.77, 35.85),
                0.25: PaperLevel(85.48, 38.70, PaperP(0.959)),
                0.5: PaperLevel(65.07, 54.28, PaperP(0.014)),
                0.99: PaperLevel(43.62, 45.17, PaperP(0.0001, below=True)),
            },
        ),
    },
    # "visualization has a significant effect on acceptance of assistance F(2,24) = 5.10,
    # p = 0.014. A post-hoc Dunnett's test against the No Visualization (M = 32.73, SD = 18.32)
    # baseline demonstrates that the Goal + Trajectory condition (M = 58.19, SD = 22.64)
    # significantly improved user acceptance of assistance (p = 0.010) while Goal Only
    # (M = 38.77, SD = 19.59) does not (p = 0.694)."
    "acceptance": {
        "visualization": (
            PaperEffect(5.10, 2, 24, PaperP(0.014)),
            {
                "none": PaperLevel(32.73, 18.32),
                "goal": PaperLevel(38.77, 19.59, PaperP(0.694)),
                "goal+trajectory": PaperLevel(58.19, 22.64, PaperP(0.010)),
            },
        ),
    },
    # "We do not find a significant effect of visualization on this measure F(2, 24) = 1.84,
    # p = 0.181 ... The mean SUS scores for No Visualization (M = 63.06, SD = 24.47), Goal Only
    # (M = 64.72, SD = 23.31), and Goal + Trajectory (M = 77.04, SD = 18.89)"
    "sus": {
        "visualization": (
            PaperEffect(1.84, 2, 24, PaperP(0.181)),
            {
                "none": PaperLevel(63.06, 24.47),
                "goal": PaperLevel(64.72, 23.31),
                "goal+trajectory": PaperLevel(77.04, 18.89),
            },
        ),
    },
    # "a significant effect of visualization on this rating F(2, 24) = 4.25, p = 0.026. A post-hoc
    # Dunnett's test against the No Visualization (M = 2.22, SD = 1.31) baseline condition again
    # demonstrates that the Goal + Trajectory (M = 3.15, SD = 0.806) visualization produces a
    # significant improvement (p = 0.031) while Goal Only (M = 2.26, SD = 1.18) visualization does
    # not (p = 0.992)."
    "predictability": {
        "visualization": (
            PaperEffect(4.25, 2, 24, PaperP(0.026)),
            {
                "none": PaperLevel(2.22, 1.31),
                "goal": PaperLevel(2.26, 1.18, PaperP(0.992)),
                "goal+trajectory": PaperLevel(3.15, 0.806, PaperP(0.031)),
            },
        ),
    },
}

#: "a one-way analysis of variance (ANOVA) and find no significant difference in the number of
#: grasp failures between visualization conditions F(2,24) = 1.09, p = 0.353"
PAPER_FAILURES = PaperEffect(1.09, 2, 24, PaperP(0.353))

#: "a 2-item scale (Cronbach's alpha = 0.869)"
PAPER_CRONBACH = 0.869

__all__ += ["PAPER_CRONBACH", "PAPER_FAILURES"]
