"""The main job's terminal output: one live progress line, and the per-grasp summary table."""

from __future__ import annotations

import sys
import threading
import time

from common.measures import TrialMeasures
from services.study.orchestrator import Progress

__all__ = ["LiveDisplay", "format_table"]

COLUMNS = (
    ("object", "obj", "{}"),
    ("alpha", "alpha", "{:.2f}"),
    ("success", "ok", "{}"),
    ("failures", "fail", "{}"),
    ("time_to_grasp_s", "time s", "{:.1f}"),
    ("completion_effort", "effort", "{}"),
    ("acceptance_pct", "accept %", "{:.1f}"),
    ("time_to_correct_goal_s", "goal s", "{:.1f}"),
    ("grasp", "grasp", "{}"),
)


class LiveDisplay:
    """Rewrites one status line (at most 10 times a second) on a terminal, and writes one line
    per finished grasp. When the stream is not a terminal (CI, ``| tee``, a log file) there is
    no status line at all, so the file holds the per-grasp lines and nothing else; ``live``
    overrides the detection. ``enabled=False`` writes nothing (``--json``)."""

    def __init__(self, enabled: bool = True, stream=None, live: bool | None = None) -> None:
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stdout
        self.live = _isatty(self.stream) if live is None else live
        self._last = 0.0
        self._lock = threading.Lock()

    def update(self, p: Progress) -> None:
        now = time.monotonic()
        if not (self.enabled and self.live) or now - self._last < 0.1:
            return
        self._last = now
        goal = (
            f"{p.inferred_goal} {p.goal_probability:4.0%}"
            if p.inferred_goal
            else f"none (max {p.goal_probability:3.0%})"
        )
        line = (
            f"grasp {p.object} (attempt {p.attempt})  alpha {p.alpha:.2f}  t {p.sim_time_s:5.1f} s  "
            f"inferred {goal}  distance {p.distance_m * 100:5.1f} cm"
        )
        with self._lock:
            self.stream.write("\r" + line.ljust(100))
            self.stream.flush()

    def done(self, m: TrialMeasures) -> None:
        if not self.enabled:
            return
        verdict = f"grasped in {m.time_to_grasp_s:.1f} s" if m.success else f"skipped after {m.failures} failures"
        text = (
            f"{m.object} at alpha {m.alpha:.2f}: {verdict}, effort {m.completion_effort}, "
            f"acceptance {m.acceptance_pct:.0f} %"
        )
        with self._lock:
            self.stream.write(("\r" + text.ljust(100) if self.live else text) + "\n")
            self.stream.flush()

    def clear(self) -> None:
        if self.enabled and self.live:
            with self._lock:
                self.stream.write("\r" + " " * 100 + "\r")
                self.stream.flush()


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def format_table(rows: list[dict]) -> str:
    """A fixed-width table of trial measures, one row per grasp."""
    head = "  ".join(f"{title:>9}" for _, title, _ in COLUMNS)
    lines = [head, "-" * len(head)]
    for row in rows:
        cells = []
        for key, _, fmt in COLUMNS:
            v = row.get(key)
            cells.append(f"{'-' if v is None else fmt.format(v):>9}")
        lines.append("  ".join(cells))
    return "\n".join(lines)
