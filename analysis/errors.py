"""The one error the analysis raises for bad input: its message is meant for the person running it."""

from __future__ import annotations

__all__ = ["AnalysisError"]


class AnalysisError(ValueError):
    """Input the analysis cannot use (a missing column, a bad value, a design it cannot test).

    The command prints the message alone (no traceback) and exits with status 2."""
