"""The one table `python -m bench` prints: a Row per figure, in Markdown, so the manual's
Performance section can show it as printed.

Every part of the suite (bench/<part>.py) exposes ``run(quick: bool) -> list[Row]``; a part
another branch adds (bench/flood.py) joins the table by exposing the same function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Row", "format_table", "number", "COLUMNS"]

COLUMNS = ("measure", "target", "measured", "baseline/ratio", "note")


@dataclass(frozen=True)
class Row:
    """One figure: ``value`` in ``unit`` (us, ms, sim s / wall s, rigs...).

    ``target``: the bound the figure should meet, in ``unit``; a ceiling unless ``at_least``
    (then a floor). ``baseline``: what the figure compares with in the same run, and the ratio
    (free text, e.g. "raw zenoh 265 us, x2.5"). ``note``: how it was measured, in a few words.
    """

    measure: str
    value: float
    unit: str
    target: float | None = None
    at_least: bool = False
    baseline: str = ""
    note: str = ""

    @property
    def met(self) -> bool | None:
        """Whether ``value`` meets ``target`` (None without a target or a finite value)."""
        if self.target is None or not math.isfinite(self.value):
            return None
        return self.value >= self.target if self.at_least else self.value <= self.target

    def cells(self) -> tuple[str, str, str, str, str]:
        target = "-"
        if self.target is not None:
            target = f"{'>=' if self.at_least else '<='} {number(self.target)} {self.unit}"
            target += {True: " (met)", False: " (NOT met)", None: ""}[self.met]
        return (self.measure, target, f"{number(self.value)} {self.unit}", self.baseline or "-", self.note or "-")


def number(x: float) -> str:
    """Three significant figures or so, plain (no thousands separator: the cell parses as a float)."""
    if not math.isfinite(x):
        return str(x)
    a = abs(x)
    if a >= 100 or x == int(x) and a < 1e6:
        return f"{x:.0f}"
    if a >= 10:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    return f"{x:.3g}"


def format_table(rows: list[Row]) -> str:
    """The rows as a Markdown table (``|`` in a cell is escaped)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row.cells()) + " |")
    return "\n".join(lines)
