"""The main job's terminal output: one live progress line, and the per-grasp summary table."""

from __future__ import annotations

import sys
import threading
import time

from rig.measures import TrialMeasures
from rig.orchestrator import Progress

__all__ = ["LiveDisplay", "format_table"]

COLUMNS = (("object", "obj", "{}"), ("alpha", "alpha", "{:.2f}"), ("success", "ok", "{}"),
           ("failures", "fail", "{}"), ("time_to_grasp_s", "time s", "{:.1f}"),
           ("completion_effort", "effort", "{}"), ("acceptance_pct", "accept %", "{:.1f}"),
           ("time_to_correct_goal_s", "goal s", "{:.1f}"), ("grasp", "grasp", "{}"))


class LiveDisplay:
    """Rewrites one status line (at most 10 times a second) on a terminal."""

    def __init__(self, enabled: bool = True, stream=sys.stdout) -> None:
        self.enabled, self.stream = enabled, stream
        self._last = 0.0
        self._lock = threading.Lock()

    def update(self, p: Progress) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < 0.1:
            return
        self._last = now
        goal = f"{p.inferred_goal} {p.goal_probability:4.0%}" if p.inferred_goal else f"none (max {p.goal_probability:3.0%})"
        line = (f"grasp {p.object} (attempt {p.attempt})  alpha {p.alpha:.2f}  t {p.sim_time_s:5.1f} s  "
                f"inferred {goal}  distance {p.distance_m * 100:5.1f} cm")
        with self._lock:
            self.stream.write("\r" + line.ljust(100))
            self.stream.flush()

    def done(self, m: TrialMeasures) -> None:
        if not self.enabled:
            return
        with self._lock:
            verdict = f"grasped in {m.time_to_grasp_s:.1f} s" if m.success else f"skipped after {m.failures} failures"
            self.stream.write(f"\r{m.object} at alpha {m.alpha:.2f}: {verdict}, effort {m.completion_effort}, "
                              f"acceptance {m.acceptance_pct:.0f} %".ljust(100) + "\n")
            self.stream.flush()

    def clear(self) -> None:
        if self.enabled:
            with self._lock:
                self.stream.write("\r" + " " * 100 + "\r")
                self.stream.flush()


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
