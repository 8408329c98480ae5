"""python -m services.robot_sim as a process: joins the rig, ticks, exits 0 soon after SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.keys import Topic
from common.messages import RobotState
from tests.conftest import wait_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("mode", [[], ["--lockstep"]], ids=["real-time", "lockstep"])
def test_the_service_publishes_states_and_exits_0_within_2s_of_sigterm(make_node, rig, endpoint, mode):
    observer = make_node("observer")  # listens on the test's endpoint; the service connects to it
    states: list[RobotState] = []
    observer.subscribe(Topic.ROBOT_STATE, states.append)
    alive = observer.watch_alive()
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.robot_sim", "--rig", rig, "--connect", endpoint,
         "--listen", "tcp/127.0.0.1:0", "--log-level", "WARNING", *mode],
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        up = wait_for(lambda: "robot_sim" in alive and len(states) >= 3, timeout=15)
        assert up, f"no states from the service (exit code {proc.poll()})"
        assert [s.tick for s in states[:2]] == sorted(s.tick for s in states[:2])
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert rc == 0
    assert elapsed < 2.0
    assert wait_for(lambda: "robot_sim" not in alive, timeout=5)  # its liveliness token went with it
