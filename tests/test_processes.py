"""Every service runs as ``python -m services.<name>``: --help works, and SIGTERM ends it cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import wait_for

ROOT = Path(__file__).resolve().parents[1]
SERVICES = ["input", "inference", "arbiter", "viz_bridge", "robot_sim"]


def run_module(args: list[str], **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.parametrize("service", SERVICES)
def test_help_lists_the_shared_session_flags(service):
    proc = run_module([f"services.{service}", "--help"])
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    for flag in ("--rig", "--mode", "--connect", "--listen", "--config", "--multicast"):
        assert flag in out


@pytest.mark.parametrize("service", SERVICES)
def test_service_exits_zero_within_two_seconds_of_sigterm(service, make_node, rig, endpoint):
    watcher = make_node("watcher")
    alive = watcher.watch_alive()
    proc = run_module([f"services.{service}", "--rig", rig, "--connect", endpoint])
    try:
        assert wait_for(lambda: service in alive or proc.poll() is not None, timeout=20.0)
        assert proc.poll() is None, proc.stderr.read()
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5.0)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert rc == 0, proc.stderr.read()
    assert elapsed < 2.0
    # Its session is closed: the liveliness token is withdrawn, not left to time out.
    assert wait_for(lambda: service not in alive, timeout=1.0)


def test_bad_flag_value_exits_2_naming_it():
    proc = run_module(["services.viz_bridge", "--rig", "bad/rig"])
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "rig" in err
