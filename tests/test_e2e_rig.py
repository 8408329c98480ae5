"""End to end: the services as separate processes over zenoh in lockstep; the simulated operator
grasps the instructed object at each of the study's alphas."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import ROOT, RigProcesses, free_port
from services.study.orchestrator import Orchestrator
from tests.conftest import wait_for


@pytest.fixture(scope="module")
def lockstep_rig():
    rig = f"e2e{os.getpid()}"
    with RigProcesses(rig=rig, lockstep=True, extra={"input": ["--seed", "4"]}) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node:
            orch = Orchestrator(node, load_scene(), condition="goal+trajectory", max_attempt_s=60.0)
            orch.wait_ready(60.0)
            yield orch, procs
    assert all(code == 0 for code in procs.stop().values())


@pytest.mark.timeout(300)
@pytest.mark.parametrize("alpha,obj", [(0.0, "A"), (0.25, "B"), (0.5, "C"), (0.99, "D")])
def test_simulated_operator_grasps_instructed_object(lockstep_rig, alpha, obj):
    orch, procs = lockstep_rig
    m = orch.run_trial(obj, alpha)
    assert procs.dead() == []
    assert m.success, m
    assert m.failures == 0
    assert m.object == obj and m.grasp is not None
    assert 0 < m.time_to_grasp_s < 60.0
    assert m.completion_effort > 0
    assert 0.0 <= m.acceptance_pct <= 100.0


@pytest.mark.timeout(300)
def test_trial_command_prints_measures_as_json():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "rig",
            "trial",
            "--alpha",
            "0.5",
            "--object",
            "B",
            "--seed",
            "3",
            "--json",
            "--rig",
            f"cli{os.getpid()}",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0, out.stderr
    m = json.loads(out.stdout.strip().splitlines()[-1])
    assert m["object"] == "B" and m["alpha"] == 0.5 and m["success"] is True
    for k in ("completion_effort", "acceptance_pct", "time_to_grasp_s", "failures", "time_to_correct_goal_s"):
        assert k in m


@pytest.mark.timeout(120)
def test_demo_stops_every_process_cleanly_on_ctrl_c(rig, tmp_path):
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    demo = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rig",
            "demo",
            "--rig",
            rig,
            "--port",
            str(port),
            "--lockstep",
            "--foxglove-port",
            "0",
            "--https-port",
            "0",
            "--viz-state-dir",
            str(tmp_path),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        watcher = None
        for _ in range(50):  # robot_sim must be listening before the watcher can connect
            try:
                watcher = Node("watcher", SessionOptions(rig=rig, connect=(f"tcp/127.0.0.1:{port}",)))
                break
            except Exception:
                time.sleep(0.2)
        assert watcher is not None
        try:
            alive = watcher.watch_alive()
            services = {"robot_sim", "inference", "arbiter", "input", "viz_bridge", "study"}
            assert wait_for(lambda: services <= alive.snapshot(), timeout=60.0), alive.snapshot()
            time.sleep(1.0)  # mid-grasp
            demo.send_signal(signal.SIGINT)
            assert demo.wait(timeout=15.0) == 0, demo.stderr.read()
            assert wait_for(lambda: not (services & alive.snapshot()), timeout=5.0), alive.snapshot()
        finally:
            watcher.close()
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
