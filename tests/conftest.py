"""Shared fixtures: free loopback ports and in-process zenoh nodes that are always closed.

Every test gets its own rig name and its own port, explicit endpoints on 127.0.0.1 and
multicast scouting off, so tests never see each other or the network.
"""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import pytest

from common.service import Node
from common.session import SessionOptions

_rigs = itertools.count()
ROOT = Path(__file__).resolve().parents[1]


@contextmanager
def spawned(module: str, *args: str) -> Iterator[subprocess.Popen]:
    """``python -m module args`` from the repository root with piped output; on exit it is
    killed if still running and its pipes are closed, whatever the test did."""
    proc = subprocess.Popen(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate: Callable[[], object], timeout: float = 5.0, every: float = 0.01) -> bool:
    """Poll ``predicate`` until it is truthy or ``timeout`` s pass; return whether it held."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(every)
    return bool(predicate())


@pytest.fixture
def rig() -> str:
    """A rig name unique to this test (key namespace sc/<rig>/...)."""
    return f"t{os.getpid()}x{next(_rigs)}x{uuid.uuid4().hex[:6]}"


@pytest.fixture
def endpoint() -> str:
    """A fresh loopback endpoint for this test's listening session."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def make_node(rig: str, endpoint: str) -> Iterator[Callable[[str], Node]]:
    """``make_node(name)`` opens an in-process Node on the test's rig. The first one listens on
    the test's endpoint, the others connect to it. All are closed after the test. A node made
    here announces itself at once (a test's stand-in for a service); pass ``announce=False``
    to leave that to the service class wired onto it."""
    nodes: list[Node] = []

    def make(name: str, announce: bool = True) -> Node:
        if not nodes:
            opts = SessionOptions(rig=rig, listen=(endpoint,))
        else:
            opts = SessionOptions(rig=rig, connect=(endpoint,), listen=("tcp/127.0.0.1:0",))
        node = Node(name, opts)
        nodes.append(node)
        if announce:
            node.announce()
        return node

    yield make
    for node in reversed(nodes):
        node.close()


@pytest.fixture
def stand_in_rig(make_node) -> Iterator[dict]:
    """What a study runner waits for before it resumes, and no more: liveliness tokens of
    robot_sim, inference, arbiter and input, and a robot state every 0.1 s (for tests whose
    trials are already completed in the progress file). Yields the stand-ins' nodes by name."""
    import threading

    from common.keys import Topic
    from common.messages import RobotState

    nodes = {name: make_node(name) for name in ("robot_sim", "inference", "arbiter", "input")}
    states = nodes["robot_sim"].publisher(Topic.ROBOT_STATE)
    stop = threading.Event()

    def tick() -> None:
        n = 0
        while not stop.wait(0.1):
            n += 1
            states.put(RobotState(tick=n))

    ticker = threading.Thread(target=tick, daemon=True)
    ticker.start()
    try:
        yield nodes
    finally:
        stop.set()
        ticker.join(2.0)


@pytest.fixture(autouse=True)
def _zenoh_runtime_unchanged() -> Iterator[None]:
    """A test that runs a rig command in this process (``rig.__main__.main``) sets ZENOH_RUNTIME
    here (``common.runtime.one_zenoh_thread``), and every process a later test starts would
    inherit it: the router, which keeps zenoh's own threads, then ran on one and noticed a cut
    link's lease expiry too late (test_multihost failed after test_fit_recovery). Put it back."""
    before = os.environ.get("ZENOH_RUNTIME")
    yield
    if before is None:
        os.environ.pop("ZENOH_RUNTIME", None)
    else:
        os.environ["ZENOH_RUNTIME"] = before
