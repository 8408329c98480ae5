"""The terminal survey: Ctrl-C at its prompt stops the session with nothing recorded for that
round, and the resumed session asks that round again (``services.study --survey terminal``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from services.study.progress import Progress
from services.study.protocol import plan_participant
from services.study.surveys import items_for
from tests.conftest import wait_for

ROOT = Path(__file__).resolve().parents[1]


def _surveys(path: Path) -> list[dict]:
    lines = path.read_text().splitlines() if path.exists() else []
    return [r for r in (json.loads(line) for line in lines if line.endswith("}")) if r["kind"] == "survey"]


def _runner(args: list[str], stdout: int = subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.study", *args],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=stdout,
        stderr=subprocess.PIPE,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )


@pytest.mark.timeout(120)
def test_ctrl_c_at_the_terminal_prompt_stops_and_the_round_is_asked_again(stand_in_rig, rig, endpoint, tmp_path):
    plan = plan_participant(5, 0, objects=("A",))
    progress_path = tmp_path / f"{plan.participant}.progress.jsonl"
    progress = Progress.open(progress_path, plan)
    for rnd in plan.rounds:  # every trial done: the runner goes straight to the surveys
        progress.add_trial(rnd.index, "A", {"success": True, "failures": 0, "acceptance_pct": 40.0, "alpha": rnd.alpha})
    args = [
        "--rig",
        rig,
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--participant",
        "1",
        "--study-seed",
        "5",
        "--objects",
        "A",
        "--survey",
        "terminal",
        "--out",
        str(tmp_path),
    ]
    _run_both(args, plan, progress_path)


def _run_both(args: list[str], plan, progress_path: Path) -> None:
    n_sus = len(items_for(0.0))
    first = _runner(args, stdout=subprocess.PIPE)
    try:
        first.stdin.write(b"4\n" * n_sus)  # round 0 (alpha 0: SUS only), then nothing: round 1's prompt waits
        first.stdin.flush()
        headers: list[bytes] = []  # "About the robot control ...": printed once the prompt's handler is in place
        reader = threading.Thread(
            target=lambda: headers.extend(line for line in first.stdout if b"About" in line), daemon=True
        )
        reader.start()
        assert wait_for(lambda: len(headers) >= 2, timeout=60.0)  # round 1's survey is being asked
        assert [r["round"] for r in _surveys(progress_path)] == [0]
        assert first.poll() is None  # waiting at round 1's prompt
        first.send_signal(signal.SIGINT)
        assert first.wait(10) == 0  # before the fix it kept waiting for a line
        log = first.stderr.read().decode()
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
        first.stdin.close()
        first.stderr.close()
    assert "survey interrupted" in log and "stopped; run again to resume" in log, log[-2000:]
    assert [r["round"] for r in _surveys(progress_path)] == [0]  # nothing recorded for round 1

    second = _runner(args)
    try:
        rest = sum(len(items_for(rnd.alpha)) for rnd in plan.rounds[1:])
        second.stdin.write(b"2\n" * rest)
        second.stdin.close()
        assert second.wait(60) == 0
        log = second.stderr.read().decode()
    finally:
        if second.poll() is None:
            second.kill()
            second.wait()
        second.stderr.close()
    assert f"{plan.participant}: complete" in log, log[-2000:]
    surveys = _surveys(progress_path)
    assert [r["round"] for r in surveys] == [0, 1, 2, 3]
    assert set(surveys[0]["answers"].values()) == {4} and all(set(r["answers"].values()) == {2} for r in surveys[1:])
