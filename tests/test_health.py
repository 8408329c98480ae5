"""python -m rig health on a real rig of processes: one table, exit 1 when a service is missing."""

from __future__ import annotations

import os
import subprocess
import sys

from rig.launcher import RigProcesses
from tests.conftest import ROOT


def _health(rig: RigProcesses, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "rig",
            "health",
            "--rig",
            rig.rig,
            "--connect",
            rig.endpoint,
            "--mode",
            "client",
            *flags,
        ],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_health_prints_every_service_and_fails_when_one_is_missing(rig):
    with RigProcesses(rig=rig) as procs:
        done = _health(procs, "--seconds", "3")
        assert not procs.dead(), procs.dead()
        assert done.returncode == 0, done.stdout + done.stderr
        lines = done.stdout.splitlines()
        assert lines[0].split()[:4] == ["service", "alive", "in/s", "out/s"]
        rows = {line.split()[0]: line.split() for line in lines[1:]}
        assert {"robot_sim", "inference", "arbiter", "input"} <= set(rows)
        for service in ("robot_sim", "inference", "arbiter", "input"):
            assert rows[service][1] == "yes", done.stdout
        assert float(rows["robot_sim"][3]) > 50  # robot_sim publishes its state at 100 Hz
        assert float(rows["arbiter"][2]) > 100  # states, user commands and beliefs
        assert rows["arbiter"][4] == "0"  # nothing rejected on a healthy rig
        gone = _health(procs, "--seconds", "2", "--expect", "robot_sim,inference,arbiter,input,viz_bridge")
    assert gone.returncode == 1
    assert "viz_bridge" in gone.stderr and "missing" in gone.stderr
    assert any(line.split()[:2] == ["viz_bridge", "NO"] for line in gone.stdout.splitlines()), gone.stdout
