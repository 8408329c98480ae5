"""The manual builds: `mkdocs build --strict` succeeds (no warning, no broken link or anchor, every
generated page generated), and a broken link would fail it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# mkdocs-material prints a banner about MkDocs 2 on every build; it is not the site's warning
QUIET = {"NO_MKDOCS_2_WARNING": "1", "DISABLE_MKDOCS_2_WARNING": "true"}


def build(config: Path, site: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, **QUIET, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config), "--site-dir", str(site)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_site_builds_strict_with_its_generated_reference(tmp_path):
    out = build(ROOT / "mkdocs.yml", tmp_path / "site", ROOT)
    assert out.returncode == 0, out.stderr
    assert "WARNING" not in out.stderr, out.stderr
    for page in ("topics", "flags", "settings"):
        html = (tmp_path / "site" / "reference" / page / "index.html").read_text()
        assert "<table>" in html, page
    assert (tmp_path / "site" / "study_figure.png").exists()
    assert not (tmp_path / "site" / "gen").exists()  # the generator is not published


def test_a_broken_link_fails_the_build(tmp_path):
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    shutil.copy(ROOT / "mkdocs.yml", tmp_path / "mkdocs.yml")
    page = tmp_path / "docs" / "getting-started.md"
    page.write_text(page.read_text() + "\nSee [nowhere](no-such-page.md).\n")
    out = build(tmp_path / "mkdocs.yml", tmp_path / "site", tmp_path)
    assert out.returncode != 0
    assert "no-such-page.md" in out.stderr


# The README's sections before it became a front door (issue 24), each now in the manual.
MOVED = [
    "The rig's commands",
    "Running a participant",
    "The intent holograms and their viewers",
    "The study",
    "A participant",
    "Surveys on the experimenter's screen",
    "Recording",
    "The simulated study",
    "The in-process study",
    "Faults during a study",
    "The simulated study's results",
    "The analysis",
    "Topics and messages",
    "Who is the rig.",
    "Determinism, the contract",
    "robot_sim is the last line of defence",
    "Every service's flags",
    "Running one service against live peers",
    "Deploy",
    "A real Fetch",
    "Safety, at least robot_sim's",
    "Performance",
    "Measured",
    "Manipulation check",
    "Latency",
    "Flood",
    "Inference quality",
    "Libraries, and why",
    "Layout",
]


def test_every_section_the_readme_had_is_in_the_manual():
    manual = "\n".join(p.read_text() for p in (ROOT / "docs").glob("*.md"))
    lost = [
        title
        for title in MOVED
        if f"# {title}" not in manual and f"**{title}" not in manual and f"{title}:" not in manual
    ]
    assert lost == []
