"""The paper's manipulation check, in simulation: assistance lowers completion effort.

20 seeded trials per alpha with the cores wired in process (lockstep semantics, deterministic);
the same operators (seeds) at every level, as in the paper's within-subjects design. The
operator sees the condition's holograms and hands over from what they show."""

from __future__ import annotations

import pytest

from common.scene import load_scene
from rig.check import manipulation_check


@pytest.mark.timeout(600)
def test_completion_effort_falls_as_alpha_rises():
    table = manipulation_check(load_scene(), [0.0, 0.25, 0.5, 0.99], trials=20, condition="goal+trajectory")
    rows = {r["alpha"]: r for r in table["rows"]}
    print("\n" + table["text"])
    assert all(r["trials"] == 20 and r["success_pct"] >= 95.0 for r in rows.values())
    assert rows[0.5]["effort_mean"] < rows[0.0]["effort_mean"]
    assert rows[0.99]["effort_mean"] < rows[0.5]["effort_mean"]
    # More assistance, more of the trajectory without user input.
    assert rows[0.99]["acceptance_mean"] > rows[0.0]["acceptance_mean"]


@pytest.mark.timeout(600)
def test_with_the_fitted_population_effort_falls_from_the_papers_baseline():
    """Participants of the fitted population (alpha-0 effort fitted to the paper's 88.77)."""
    table = manipulation_check(load_scene(), [0.0, 0.5, 0.99], trials=12, condition="goal+trajectory", population=True)
    rows = {r["alpha"]: r for r in table["rows"]}
    print("\n" + table["text"])
    assert all(r["success_pct"] >= 90.0 for r in rows.values())
    assert rows[0.5]["effort_mean"] < 0.8 * rows[0.0]["effort_mean"]
    assert rows[0.99]["effort_mean"] < 0.8 * rows[0.0]["effort_mean"]
    assert rows[0.99]["acceptance_mean"] > rows[0.0]["acceptance_mean"] + 10.0
