"""What a run of the rig leaves behind: output fit for a file, no log folders after success, the
kept folder named after a failure, and a build of the project without deprecation warnings."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rig.launcher import ROOT


def _rig(args: list[str], tmp: Path, timeout: float) -> subprocess.CompletedProcess:
    """``python -m rig ARGS`` with its temporary folders under ``tmp`` (TMPDIR), stdout a pipe."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp))
    return subprocess.run(
        [sys.executable, "-m", "rig", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.timeout(300)
def test_demo_into_a_pipe_prints_a_line_per_grasp_and_the_table_and_leaves_no_folder(tmp_path, rig):
    out = _rig(
        [
            "demo",
            "--lockstep",
            "--alphas",
            "0",
            "--objects",
            "A,D",
            "--seed",
            "2",
            "--rig",
            rig,
            "--foxglove-port",
            "0",
            "--https-port",
            "0",
            "--viz-state-dir",
            str(tmp_path / "viz"),
        ],
        tmp_path,
        240,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "\r" not in out.stdout  # no status line rewritten into a file
    assert len(lines) == 2 + 2 + 2, lines  # two grasp lines, the table's head and rule, two rows
    assert re.match(r"A at alpha 0\.00: grasped in [\d.]+ s", lines[0]) and lines[1].startswith("D at alpha 0.00")
    assert lines[2].split()[:3] == ["obj", "alpha", "ok"] and set(lines[3]) == {"-"}
    assert not list(tmp_path.glob("sc-rig-*"))  # the run succeeded: its log folder is gone
    assert "grasps" in out.stderr  # the header went to stderr...
    urls = re.findall(r"^open (\S+)$", out.stderr, re.M)  # ...and so did the viz bridge's URLs, a line each
    assert [u.split(":")[0] for u in urls] == ["ws", "https"], out.stderr
    assert not list(tmp_path.glob("sc-rig-*"))


@pytest.mark.timeout(120)
def test_a_failing_run_keeps_its_log_folder_and_names_it(tmp_path, rig):
    # No rig comes up within 10 ms: the run fails after the services were started.
    out = _rig(["trial", "--ready-timeout", "0.01", "--rig", rig], tmp_path, 60)
    assert out.returncode == 1
    assert "rig failed: not ready" in out.stderr
    kept = re.search(r"service logs kept in (\S+)", out.stderr)
    assert kept, out.stderr
    folder = Path(kept.group(1))
    assert folder.parent == tmp_path and folder.name.startswith("sc-rig-")
    assert {p.name for p in folder.iterdir()} == {"robot_sim.log", "inference.log", "arbiter.log", "input.log"}


@pytest.mark.timeout(180)
def test_trial_with_router_runs_its_services_through_the_embedded_router(tmp_path, rig):
    out = _rig(
        ["trial", "--router", "--alpha", "0.99", "--object", "A", "--seed", "1", "--json", "--keep-logs", "--rig", rig],
        tmp_path,
        150,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["success"] is True
    kept = re.search(r"service logs kept in (\S+)", out.stderr)
    assert kept, out.stderr
    logs = {p.name: p.read_text() for p in Path(kept.group(1)).iterdir()}
    assert "router ready: listening on" in logs["router.log"]
    assert {"router.log", "robot_sim.log", "inference.log", "arbiter.log", "input.log"} <= set(logs)


@pytest.mark.timeout(180)
def test_building_the_project_prints_no_deprecation_warnings(tmp_path):
    """The project's metadata builds cleanly (issue: ~40 lines of setuptools warnings about
    ``project.license`` as a table). Built offline with the venv's setuptools."""
    import setuptools

    if tuple(int(x) for x in setuptools.__version__.split(".")[:2]) < (77, 0):
        pytest.skip(f"setuptools {setuptools.__version__} predates SPDX license strings; make test installs >= 77")
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("common", "services", "rig"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(tmp_path / "wheel"),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=170,
        env=dict(os.environ, PIP_NO_INDEX="1", PYTHONWARNINGS="default"),
    )
    assert out.returncode == 0, out.stderr
    built = out.stdout + out.stderr
    assert not re.search(r"(?i)deprecat", built), built
    assert "license" not in built.lower(), built
