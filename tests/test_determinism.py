"""Determinism as a contract (issue 20): in lockstep a trial's outcome is a function of the scene,
the seeds, alpha, the condition and the operator's parameters only, never of machine load, the
number of rigs, process scheduling or the order zenoh delivers samples in.

One small study (2 participants, object A: 8 trials of four alphas, 2 conditions) is run three
ways, each a separate ``python -m rig study``, all three at once while another process keeps a
core busy (so each run is loaded by the hog and by the other two): with the cores in process (the
reference), and on the multi-process rig with one rig and with three (two at work: one per
participant). ``trials.csv`` and ``surveys.csv`` must be identical, byte for byte (they have no
wall-clock column); no rig fault may have happened.

And a lockstep wait that runs out never lets a tick go ahead: an inference process stopped
(SIGSTOP: alive, silent) mid-trial stalls the loop, robot_sim asks again for the same tick, the
orchestrator makes that a rig fault and runs the trial again once inference answers, and the
trial's measures are those of an uninterrupted run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from common.keys import Topic
from common.messages import ControlReply, ControlRequest
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.inprocess import TrialSettings, run_trial
from rig.launcher import ROOT, RigProcesses
from services.study.orchestrator import Orchestrator
from tests.conftest import wait_for

STUDY = ["--participants", "2", "--objects", "A", "--study-seed", "5"]
RUNS = {"inprocess": ["--inprocess"], "rigs1": ["--rigs", "1"], "rigs3": ["--rigs", "3"]}


def _start(out: Path, *flags: str) -> subprocess.Popen:
    """``python -m rig study`` into ``out``, its output to files beside it (read by _finish)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{out}.out", "w") as stdout, open(f"{out}.err", "w") as stderr:
        return subprocess.Popen(
            [sys.executable, "-m", "rig", "study", *STUDY, "--out", str(out), *flags],
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdout=stdout,
            stderr=stderr,
            stdin=subprocess.DEVNULL,
        )


def _finish(proc: subprocess.Popen, out: Path, timeout: float) -> None:
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{out.name}: no end within {timeout:.0f} s:\n{Path(f'{out}.err').read_text()[-3000:]}")
    assert proc.returncode == 0, f"{out.name}:\n{Path(f'{out}.err').read_text()[-3000:]}"


class _Hog:
    """A process that keeps one core busy for as long as it runs."""

    def __enter__(self) -> "_Hog":
        self.proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        return self

    def __exit__(self, *exc: object) -> None:
        self.proc.kill()
        self.proc.wait()


@pytest.mark.timeout(900)
def test_the_same_study_seed_gives_the_same_tables_in_process_and_on_one_or_three_rigs_under_load(tmp_path):
    procs: dict[str, subprocess.Popen] = {}
    try:
        with _Hog():
            for run, flags in RUNS.items():
                procs[run] = _start(tmp_path / run, *flags)
            end = time.monotonic() + 800  # within the test's 900 s
            for run, proc in procs.items():
                _finish(proc, tmp_path / run, max(1.0, end - time.monotonic()))
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    reference = {name: (tmp_path / "inprocess" / name).read_text() for name in ("trials.csv", "surveys.csv")}
    assert len(reference["trials.csv"].splitlines()) == 1 + 8 and len(reference["surveys.csv"].splitlines()) > 8
    for run in ("rigs1", "rigs3"):
        for name, text in reference.items():
            got = (tmp_path / run / name).read_text()
            assert got == text, f"{run}/{name} differs from the in-process study's:\n" + "\n".join(
                f"  {a}\n  {b}" for a, b in zip(text.splitlines(), got.splitlines()) if a != b
            )
        assert len((tmp_path / run / "faults.csv").read_text().splitlines()) == 1  # the header only: no rig fault


@pytest.mark.timeout(240)
def test_a_stalled_lockstep_loop_is_a_rig_fault_and_the_trial_runs_again_unchanged(rig, tmp_path):
    scene = load_scene()
    reference = run_trial(scene, TrialSettings("B", 0.5, seed=7, condition="none")).as_dict()
    with RigProcesses(
        rig=rig, lockstep=True, log_dir=tmp_path, extra={"robot_sim": ["--lockstep-timeout", "0.5"]}
    ) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node:
            orch = Orchestrator(node, scene, condition="none")
            orch.wait_ready(60.0)
            stopped: list[float] = []

            def stall() -> None:  # once the trial runs: inference alive but silent for 2 s
                assert wait_for(lambda: orch.state_stamp_ns() and orch._log is not None and orch._log.start_ns, 30)
                time.sleep(0.3)
                os.kill(procs.pid("inference"), signal.SIGSTOP)
                stopped.append(time.monotonic())
                time.sleep(2.0)
                os.kill(procs.pid("inference"), signal.SIGCONT)

            thread = threading.Thread(target=stall, daemon=True)
            thread.start()
            measures = orch.run_trial("B", 0.5, seed=7).as_dict()
            thread.join(10.0)
            assert stopped, "the stall never happened"
            assert len(orch.faults) == 1 and "lockstep stalled" in orch.faults[0].reason, orch.faults
            sim_status = node.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="get"))
    assert measures == reference, (measures, reference)  # the run again is the uninterrupted trial
    counts = dict(zip(*[iter(sim_status[0].detail.split())] * 2))
    assert int(counts["lockstep_timeouts"]) >= 1
    print(json.dumps({"fault": orch.faults[0].reason, "robot_sim": sim_status[0].detail}))
