"""The timing parameters (``decision_period_s``, ``reaction_delay_s``) from when the commands change.

The simulated operator changes its command only at a decision, or when a mode switch's quiet
time (``mode_switch_s``) ends. Its decisions come at the first tick at or after t0 + delay +
n period (t0: the attempt's first state), until its first gripper close (after which its clock
restarts from the reopening: those ticks are left out). So the likelihood of the timing is,
up to the action probabilities (``rig/fit_replay.py``, which is flat in the timing over the set
found here, bar the states a decision sees), the indicator that every change lies on a decision
tick: each change c constrains n period to (c - tick - delay, c - delay] for some whole n.

For each delay on a fine grid inside the tick the first changes allow, the feasible periods are
an exact union of intervals, intersected change by change. The estimate is the centre of mass of
the feasible set and its standard error the set's SD (the flat profile likelihood as a uniform
posterior). A change no timing explains (none in a simulated recording; a person's jitter in a
real one) is left out and counted in ``unexplained``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.fit_recording import Attempt

__all__ = ["Timing", "change_times", "fit_timing"]

#: Search ranges (s): OperatorConfig's plausible ranges (services/input/population.py's clips).
PERIOD_RANGE = (0.06, 0.5)
DELAY_RANGE = (0.1, 0.8)
#: Delay grid inside the admissible tick (s): 0.2 ms left the true delay between grid points often
#: enough that the period's SE under-covered (83 %, 12 participants); 0.05 ms covers it.
DELAY_STEP = 0.00005
#: Feasible periods closer than this (s) are one candidate.
CLUSTER_GAP = 0.001


@dataclass(frozen=True)
class Timing:
    decision_period_s: float
    decision_period_se: float
    reaction_delay_s: float
    reaction_delay_se: float
    changes: int  # command changes used
    unexplained: int  # changes no timing in range explains (left out)


def change_times(attempt: Attempt, mode_switch_s: float) -> tuple[list[int], int]:
    """(ns after the attempt's first state of every change that must be a decision, tick ns)."""
    states = attempt.states
    t0 = states[0].stamp_ns
    tick = states[1].stamp_ns - t0 if len(states) > 1 else 10_000_000
    quiet = int(mode_switch_s * 1e9)
    out: list[int] = []
    before: tuple = ((0.0,) * 6, "position", False)  # fresh hands: nothing pressed, position mode
    toggled: int | None = None  # the stamp of the last mode switch
    for s in states:
        cmd = attempt.commands[s.seq]
        now = (tuple(cmd.twist), cmd.mode, cmd.gripper != "none")
        if now != before:
            quiet_end = (
                toggled is not None
                and not any(before[0])
                and before[1] == cmd.mode
                and s.stamp_ns - tick < toggled + quiet <= s.stamp_ns
            )
            if not quiet_end:
                out.append(s.stamp_ns - t0)
            if before[1] != cmd.mode:
                toggled = s.stamp_ns
        before = now
        if cmd.gripper == "close":
            break
    return out, tick


def _periods(c: int, d: int, tick: int, lo: int, hi: int) -> list[tuple[int, int]]:
    """Integer periods P in [lo, hi] with c - tick < d + n P <= c for some whole n >= 1
    (half-open (a, b] kept as closed integer [a + 1, b])."""
    out = []
    for n in range(max(1, math.ceil((c - tick - d) / hi)), (c - d) // lo + 1):
        a, b = (c - tick - d) // n + 1, (c - d) // n
        a, b = max(a, lo), min(b, hi)
        if a <= b:
            out.append((a, b))
    return out


def _intersect(xs: list[tuple[int, int]], ys: list[tuple[int, int]]) -> list[tuple[int, int]]:
    out, i, j = [], 0, 0
    ys = sorted(ys)
    while i < len(xs) and j < len(ys):
        a, b = max(xs[i][0], ys[j][0]), min(xs[i][1], ys[j][1])
        if a <= b:
            out.append((a, b))
        if xs[i][1] < ys[j][1]:
            i += 1
        else:
            j += 1
    return out


def fit_timing(attempts: list[Attempt], mode_switch_s: float) -> list[Timing]:
    """The candidate timings (one per cluster of the feasible set, shortest period first): see the
    module docstring."""
    per = [change_times(a, mode_switch_s) for a in attempts if len(a.states) > 1]
    per = [(c, tick) for c, tick in per if c]
    if not per:
        raise ValueError("timing: no command changes to time the decisions by")
    tick = per[0][1]
    lo_d, hi_d = int(DELAY_RANGE[0] * 1e9), int(DELAY_RANGE[1] * 1e9)
    for changes, _ in per:  # the first change is the first decision: delay in (c - tick, c]
        lo_d, hi_d = max(lo_d, changes[0] - tick + 1), min(hi_d, changes[0])
    if lo_d > hi_d:
        lo_d, hi_d = int(DELAY_RANGE[0] * 1e9), int(DELAY_RANGE[1] * 1e9)  # attempts disagree: search it all
    later = sorted((c for changes, _ in per for c in changes[1:]))
    lo_p, hi_p = int(PERIOD_RANGE[0] * 1e9), int(PERIOD_RANGE[1] * 1e9)
    best: tuple[int, list[tuple[int, list[tuple[int, int]]]]] | None = None
    step = int(DELAY_STEP * 1e9)
    for d0 in range(lo_d, hi_d + 1, step):
        feasible, unexplained = [(lo_p, hi_p)], 0
        for c in later:
            nxt = _intersect(feasible, _periods(c, d0, tick, lo_p, hi_p))
            if nxt:
                feasible = nxt
            else:
                unexplained += 1
                if best is not None and unexplained > best[0]:
                    break
        if best is None or unexplained < best[0]:
            best = (unexplained, [(d0, feasible)])
        elif unexplained == best[0]:
            best[1].append((d0, feasible))
    assert best is not None
    return [_summary(group, step, sum(len(c) for c, _ in per), best[0]) for group in _clusters(best[1])]


def _clusters(feasible: list[tuple[int, list[tuple[int, int]]]]) -> list[list[tuple[int, int, int]]]:
    """The feasible (delay, period interval) pieces, grouped by period into clusters apart by more
    than CLUSTER_GAP: a period and its whole fractions (P / 2 puts a decision on every one of P's
    ticks) both explain every change; the action likelihood tells them apart (more decisions
    that pressed the same again)."""
    pieces = sorted((lo, hi, d0) for d0, iv in feasible for lo, hi in iv)
    groups: list[list[tuple[int, int, int]]] = []
    for lo, hi, d0 in pieces:
        if groups and lo - max(h for _, h, _ in groups[-1]) <= int(CLUSTER_GAP * 1e9):
            groups[-1].append((lo, hi, d0))
        else:
            groups.append([(lo, hi, d0)])
    return groups


def _summary(group: list[tuple[int, int, int]], step: int, changes: int, unexplained: int) -> Timing:
    a = np.array([lo for lo, _, _ in group], float)
    b = np.array([hi for _, hi, _ in group], float) + 1.0
    d = np.array([d0 for _, _, d0 in group], float)
    w = b - a  # each interval's length: the flat likelihood's mass
    p_mean = float(np.sum(w * (a + b) / 2) / w.sum())
    p_var = float(np.sum(w * ((b - a) ** 2 / 12 + ((a + b) / 2 - p_mean) ** 2)) / w.sum())
    d_mean = float(np.sum(w * d) / w.sum())
    d_var = float(np.sum(w * (d - d_mean) ** 2) / w.sum()) + step**2 / 12
    return Timing(p_mean * 1e-9, math.sqrt(p_var) * 1e-9, d_mean * 1e-9, math.sqrt(d_var) * 1e-9, changes, unexplained)
