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

import importlib

from .errors import AnalysisError
from .sus import sus_score

__all__ = ["AnalysisError", "SURVEY_COLUMNS", "TRIAL_COLUMNS", "analyze", "load", "sus_score"]

#: Loaded on first use (PEP 562), so that ``python -m analysis`` without the ``analysis`` extra
#: (pandas, pingouin, matplotlib) gets as far as saying so.
_LATER = {"analyze": "pipeline", "load": "tables", "SURVEY_COLUMNS": "tables", "TRIAL_COLUMNS": "tables"}


def __getattr__(name: str):
    if name in _LATER:
        return getattr(importlib.import_module(f".{_LATER[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
