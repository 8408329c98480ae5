"""Offline statistics of the shared-control study (Brooks & Szafir's "Analysis and Results").

``python -m analysis TABLE.csv SURVEYS.csv [--json] [--out DIR]`` reads the per-trial and survey
tables (format: analysis.tables), runs a mixed-design ANOVA (visualization between, controller
within) for completion effort, acceptance, SUS and predictability, Dunnett's tests against alpha 0
and against "none" where an effect is significant, a one-way ANOVA of grasp failures across the
conditions and Cronbach's alpha of the predictability scale, and reports them beside the paper's
values (Markdown table, JSON, a Figure 3 style PNG/PDF).

Modules: design (the study's factors and measures), tables (reading, validation, aggregation),
sus (SUS scoring), stats (the tests, via pingouin and scipy), pipeline (all of it for a data set),
report (Markdown and JSON), figure (matplotlib), paper (the paper's reported values).
"""

from __future__ import annotations

from .errors import AnalysisError
from .pipeline import analyze
from .sus import sus_score
from .tables import SURVEY_COLUMNS, TRIAL_COLUMNS, load

__all__ = ["AnalysisError", "SURVEY_COLUMNS", "TRIAL_COLUMNS", "analyze", "load", "sus_score"]
