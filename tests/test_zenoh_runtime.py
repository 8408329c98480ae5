"""Every service process runs zenoh's runtimes on one worker thread (``common.runtime.ZENOH_RUNTIME``),
unless the user set ``ZENOH_RUNTIME`` themselves."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.keys import Topic
from common.messages import UserCommand
from common.service import Node
from common.session import SessionOptions
from tests.conftest import free_port

ROOT = Path(__file__).resolve().parents[1]
ZENOH_POOLS = ("app", "rx", "tx", "acc", "net")


def _zenoh_threads(pid: int) -> set[str]:
    """The zenoh runtime pools (thread names ``rx-0``, ``app-1``, ...) of process ``pid``."""
    pools = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            comm = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
        except OSError:
            continue
        pool, _, index = comm.rpartition("-")
        if pool in ZENOH_POOLS and index.isdigit():
            pools.add(pool)
    return pools


def _pools_of_service(env: dict[str, str]) -> set[str]:
    """The zenoh pools of an arbiter process once a peer has connected to it (so its links'
    receive and transmit tasks run too)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "services.arbiter", "--rig", "zrt", "--listen", endpoint]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 20.0
        pools: set[str] = set()
        while time.monotonic() < end and proc.poll() is None:
            pools = _zenoh_threads(proc.pid)
            if "app" in pools:  # the session is open
                with Node("probe", SessionOptions(rig="zrt", connect=(endpoint,))) as probe:
                    alive = probe.watch_alive()
                    while "arbiter" not in alive and time.monotonic() < end:
                        time.sleep(0.05)
                    assert "arbiter" in alive, "the probe never saw the arbiter"
                    probe.publisher(Topic.USER_COMMAND).put(UserCommand(state_seq=1))
                    time.sleep(0.3)
                    return _zenoh_threads(proc.pid)
            time.sleep(0.1)
        pytest.fail(f"the arbiter never opened its session (exit {proc.poll()}, pools {pools})")
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    return dict(env, PYTHONPATH=str(ROOT), **extra)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to list a process's threads")
def test_a_service_runs_zenoh_on_one_thread_pool():
    assert _pools_of_service(_env()) == {"app"}


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to list a process's threads")
def test_a_users_zenoh_runtime_setting_wins():
    pools = _pools_of_service(_env(ZENOH_RUNTIME="(app: (worker_threads: 1))"))
    assert {"app", "rx", "acc", "net"} <= pools
