"""rig power end to end on a local Dask cluster: every paper test at every N with its interval and
effect sizes, power.json and the figure, and the analytic cross-check: the simulated power of the
visualization effect agrees with statsmodels' FTestAnovaPower at the pool's own effect size."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from rig.power.analytic import analytic_power
from rig.power.outcome import PAPER_TESTS
from tests.conftest import ROOT

# A small pool (12 per condition, one object per round) and 100 studies per N: about a minute on
# two cores. The cross-check's N start at 12 (4 per condition): below, the F test's normal theory
# is off for these lumpy (12-point) distributions.
ARGS = [
    "--participants",
    "12,18",
    "--studies",
    "100",
    "--pool",
    "12",
    "--objects",
    "A",
    "--seed",
    "0",
    "--workers",
    "2",
]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("power")
    proc = subprocess.run(
        [sys.executable, "-m", "rig", "power", *ARGS, "--out", str(out)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout, json.loads((out / "power.json").read_text())


@pytest.mark.timeout(660)
def test_every_paper_test_has_power_with_an_interval_and_effect_sizes_at_every_n(run):
    out, stdout, summary = run
    assert [t["name"] for t in summary["tests"]] == [t.name for t in PAPER_TESTS]
    for test in summary["tests"]:
        for n in ("12", "18"):
            b = test["by_n"][n]
            assert b["studies"] == 100 and 0.0 <= b["lo"] <= b["power"] <= b["hi"] <= 1.0, (test["name"], b)
            assert test["name"] in stdout
        if test["level"] is None:
            assert 0.0 <= test["by_n"]["18"]["np2"]["q05"] <= test["by_n"]["18"]["np2"]["q95"] <= 1.0
    effort = {t["name"]: t for t in summary["tests"]}["effort by controller"]
    assert effort["by_n"]["12"]["power"] == 1.0  # the manipulation check: assistance halves the effort
    assert summary["pool"]["participants"] == 36
    assert (out / "power.png").stat().st_size > 10_000 and (out / "power.pdf").exists()
    lines = (out / "studies.jsonl").read_text().splitlines()
    assert len(lines) == 200 and len((out / "pool.jsonl").read_text().splitlines()) == 36


@pytest.mark.timeout(660)
def test_the_simulated_power_of_the_visualization_effect_agrees_with_statsmodels(run):
    """Within 3 Monte-Carlo standard errors (binomial, 100 studies, at the analytic power)."""
    _, _, summary = run
    for measure, a in summary["analytic"].items():
        assert sum(a["pool_participants"].values()) >= 30, measure
        for n, b in a["by_n"].items():
            expected = analytic_power(a["cohens_f"], int(n), 0.05)
            assert b["analytic"] == pytest.approx(expected)
            se = math.sqrt(expected * (1 - expected) / 100)
            assert abs(b["simulated"] - expected) <= 3 * se, (measure, n, b["simulated"], expected)


@pytest.mark.timeout(660)
def test_the_same_command_again_resumes_from_its_results_and_other_settings_are_refused(run):
    out, stdout, _ = run
    again = subprocess.run(
        [sys.executable, "-m", "rig", "power", *ARGS, "--out", str(out)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0 and again.stdout.splitlines()[:12] == stdout.splitlines()[:12]
    assert len((out / "pool.jsonl").read_text().splitlines()) == 36  # nothing run twice
    other = subprocess.run(
        [sys.executable, "-m", "rig", "power", *ARGS[:-4], "--seed", "1", "--out", str(out)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert other.returncode == 2 and "seed" in other.stderr and "differ" in other.stderr


def test_a_bad_flag_names_the_field_and_its_range():
    proc = subprocess.run(
        [sys.executable, "-m", "rig", "power", "--participants", "10,12"],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "participants" in proc.stderr and "multiple of 3" in proc.stderr
