"""python -m analysis end to end on CSV files: JSON with every F, df and p, the four output
files (a real, non-blank PNG), the Markdown table, and clear errors with exit status 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.analysis_synth import synthetic_study, write_study

ROOT = Path(__file__).resolve().parents[1]


def _run(*args, cwd=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "analysis", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    t, s = write_study(d, *synthetic_study())
    out = _run(t, s, "--json", "--out", d / "out")
    assert out.returncode == 0, out.stderr
    return d, t, s, out


def _numbers(*xs) -> bool:
    return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs)


def test_json_has_every_f_df_and_p(run):
    _, _, _, out = run
    results = json.loads(out.stdout)
    assert set(results["measures"]) == {"completion_effort", "acceptance", "sus", "predictability"}
    for name, m in results["measures"].items():
        assert set(m["anova"]) == {"visualization", "controller", "interaction"}
        for effect in m["anova"].values():
            assert _numbers(effect["F"], effect["df1"], effect["df2"], effect["p"]), (name, effect)
            if effect["effect"] != "visualization":
                assert _numbers(effect["p_gg"], effect["eps"])
        for d in m["dunnett"].values():
            if d["run"]:
                assert d["comparisons"] and all(_numbers(c["statistic"], c["p"]) for c in d["comparisons"])
                assert _numbers(d["df"])
            else:
                assert d["reason"]
    f = results["failures"]
    assert _numbers(f["F"], f["df1"], f["df2"], f["p"])
    assert _numbers(results["cronbach"]["alpha"])
    assert results["measures"]["completion_effort"]["anova"]["controller"]["df1"] == 3
    assert results["measures"]["completion_effort"]["anova"]["controller"]["df2"] == 72
    assert results["measures"]["predictability"]["anova"]["controller"]["df1"] == 2


def test_out_writes_the_four_files(run):
    import matplotlib.image

    d, _, _, out = run
    files = sorted(p.name for p in (d / "out").iterdir())
    assert files == ["figure.pdf", "figure.png", "results.json", "results.md"]
    assert json.loads((d / "out" / "results.json").read_text()) == json.loads(out.stdout)
    md = (d / "out" / "results.md").read_text()
    assert md.startswith("# Results")
    assert "F(3, 72) = " in md and "Dunnett's test against alpha = 0" in md and "Cronbach's alpha" in md
    assert "| alpha = 0.5 | 27 |" in md and "| 65.07 | 54.28 | 0.014 |" in md  # ours beside the paper's
    assert (d / "out" / "figure.pdf").read_bytes()[:5] == b"%PDF-"
    image = matplotlib.image.imread(d / "out" / "figure.png")
    height, width = image.shape[:2]
    assert width >= 1000 and height >= 800
    rgb = image[..., :3]
    assert rgb.std() > 0.05
    assert (rgb.min(axis=2) < 0.9).mean() > 0.05  # more than 5 % of the pixels are not white


def test_without_json_it_prints_the_table(run):
    _, t, s, _ = run
    out = _run(t, s)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("# Results")
    assert "## Acceptance of assistance" in out.stdout


def test_missing_column_exits_2_naming_it(tmp_path):
    trials, surveys = synthetic_study()
    t, s = write_study(tmp_path, trials.drop(columns="success"), surveys)
    out = _run(t, s, "--json")
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and out.stdout == ""
    assert out.stderr.startswith("analysis: error: ") and "missing column 'success'" in out.stderr


def test_unknown_condition_exits_2_naming_it(tmp_path):
    trials, surveys = synthetic_study()
    trials.loc[10, "condition"] = "goal+traj"
    t, s = write_study(tmp_path, trials, surveys)
    out = _run(t, s)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "line 12, column 'condition': 'goal+traj' is not a known condition" in out.stderr


def test_degenerate_data_gives_notes_not_a_traceback(tmp_path):
    trials, surveys = synthetic_study()
    keep = lambda df: df[(df["condition"] != "goal+trajectory") | (df["participant"] == "P19")]  # noqa: E731
    t, s = write_study(tmp_path, keep(trials), keep(surveys))
    out = _run(t, s, "--out", tmp_path / "out")
    assert out.returncode == 0 and "Traceback" not in out.stderr
    assert "analysis: note: Completion effort: not analysed: condition 'goal+trajectory' has 1" in out.stderr
    assert "Not analysed:" in out.stdout
    assert (tmp_path / "out" / "figure.png").stat().st_size > 10_000
