"""The code checks of pyproject.toml, run from the repository root as a developer runs them:
``ruff check .`` (lint), ``ruff format --check .`` (the formatter's style) and ``mypy`` (types,
over the packages pyproject's [tool.mypy] names). Each test fails with the tool's own report.

mypy is incremental with its cache in ~/.cache/shared-control-rig/mypy (pyproject's cache_dir),
so a fresh clone on a machine that ran it before starts warm (about 1 s; cold, 14 s of CPU and
26-64 s on two busy cores); ruff's cache is ``.ruff_cache`` in the checkout (ignored by git; cold it takes 0.5 s)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _run(*args: str, timeout: float = 280.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _report(proc: subprocess.CompletedProcess[str]) -> str:
    return f"`{' '.join(proc.args[2:])}` exited {proc.returncode}:\n{proc.stdout}{proc.stderr}"


def test_ruff_check() -> None:
    proc = _run("ruff", "check", ".")
    assert proc.returncode == 0, _report(proc)


def test_ruff_format() -> None:
    proc = _run("ruff", "format", "--check", "--output-format", "concise", ".")
    assert proc.returncode == 0, (
        _report(proc) + "\n`ruff format --diff .` shows the changes, `ruff format .` makes them"
    )


@pytest.mark.timeout(300)  # a cold run on a loaded machine: 64 s seen at load 20 on two cores
def test_mypy() -> None:
    proc = _run("mypy")
    assert proc.returncode == 0, _report(proc)
    assert "Success: no issues found" in proc.stdout, _report(proc)
