"""The simulated study end to end, small: six participants (two per condition) through the
whole protocol on the multi-process rig, recorded, tabled from the recordings alone, analysed."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest

from rig.launcher import ROOT
from services.study.protocol import plan_study


@pytest.mark.timeout(600)
def test_a_small_simulated_study_writes_recordings_tables_results_and_figure(tmp_path):
    out = tmp_path / "study"
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "rig",
            "study",
            "--participants",
            "6",
            "--rigs",
            "2",
            "--objects",
            "A",
            "--study-seed",
            "5",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=580,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "6 participants, 24 trials" in run.stdout

    plans = plan_study(5, 6, ("A",))
    recordings = sorted(p.name for p in (out / "recordings").glob("participant-*.mcap"))
    assert recordings == [f"participant-{p.participant}.mcap" for p in plans]

    with open(out / "trials.csv") as f:
        trials = list(csv.DictReader(f))
    assert len(trials) == 24
    for plan in plans:  # the protocol's order: alpha 0 first, then the participant's order
        mine = [t for t in trials if t["participant"] == plan.participant]
        assert [float(t["alpha"]) for t in mine] == plan.alphas
        assert {t["condition"] for t in mine} == {plan.condition}
    # The tables come from the recordings alone; they agree with what the runner saw live.
    live = {}
    for plan in plans:
        for line in (out / "progress" / f"{plan.participant}.progress.jsonl").read_text().splitlines()[1:]:
            record = json.loads(line)
            if record["kind"] == "trial":
                live[(plan.participant, record["round"])] = record["measures"]
    for t in trials:
        m = live[(t["participant"], int(t["round"]))]
        assert (t["success"].lower() in ("true", "1")) == m["success"]
        assert int(t["failures"]) == m["failures"]

    with open(out / "surveys.csv") as f:
        surveys = list(csv.DictReader(f))
    assert len(surveys) == 6 * (10 + 3 * 12)  # SUS after each round, predictability after assisted ones

    results = json.loads((out / "results.json").read_text())
    assert "Cronbach" in (out / "results.md").read_text()
    effort = results["measures"]["completion_effort"]["anova"]
    assert effort is not None, results["notes"]  # two per condition: the mixed ANOVA runs
    assert json.dumps(effort).count('"F"') >= 3  # controller, visualization, interaction
    png = (out / "figure.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert (out / "figure.pdf").read_bytes()[:4] == b"%PDF"
    assert not list(tmp_path.glob("sc-rig-*"))  # the rigs' log folders went with their success
