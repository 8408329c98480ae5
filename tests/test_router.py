"""The embedded router (python -m services.router): flags, errors, routing between clients,
its liveliness token, clean stop; and RigProcesses with the router as the rig's hub."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time
from contextlib import contextmanager
from typing import Iterator

import pytest

from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses
from services.router.router import RouterError, RouterOptions, open_router, router_config
from tests.conftest import free_port, spawned, wait_for


@contextmanager
def router_process(*argv: str) -> Iterator[subprocess.Popen]:
    """``python -m services.router ARGV``, once it said it is ready; SIGTERMed (and checked to
    exit 0) when the block ends, killed if it does not."""
    with spawned("services.router", *argv) as proc:
        _wait_ready(proc)
        yield proc
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=5.0) == 0


def _wait_ready(proc, timeout: float = 20.0) -> str:
    """Read the router's stderr until its ready line (or it exits); return what was read."""
    seen = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline().decode()
        if not line:
            break
        seen.append(line)
        if "router ready" in line:
            return "".join(seen)
    raise AssertionError("router never said it was ready:\n" + "".join(seen))


def test_help_lists_its_flags():
    with spawned("services.router", "--help") as proc:
        out, err = (b.decode() for b in proc.communicate(timeout=30))
    assert proc.returncode == 0, err
    for flag in ("--listen", "--connect", "--config", "--rig", "--multicast", "--log-level"):
        assert flag in out


@pytest.mark.parametrize(
    "argv,expected",
    [
        (["--listen", "127.0.0.1:7447"], "--listen: '127.0.0.1:7447' is not a zenoh endpoint"),
        (["--listen", "tcp/127.0.0.1:port"], "--listen: 'tcp/127.0.0.1:port' needs an address HOST:PORT"),
        (["--connect", "tcp/127.0.0.1:99999"], "--connect: 'tcp/127.0.0.1:99999' needs an address"),
        (["--config", "/nonexistent/router.json5"], "--config: file '/nonexistent/router.json5' does not exist"),
        (["--rig", "a/b"], "--rig: 'a/b' must be letters"),
    ],
)
def test_bad_flags_exit_2_naming_the_flag(argv, expected):
    with spawned("services.router", *argv) as proc:
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2, err
    assert expected.encode() in err, err
    assert b"Traceback" not in err


def test_a_config_file_zenoh_rejects_exits_2_naming_it(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: 'router', listen: { endpoints: 7 } }")
    with spawned("services.router", "--config", str(bad)) as proc:
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2, err
    assert f"--config: {bad}".encode() in err and b"Traceback" not in err


def test_busy_port_exits_2_naming_listen_and_the_endpoint():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        ep = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        with spawned("services.router", "--listen", f"tcp/127.0.0.1:{free_port()}", "--listen", ep) as proc:
            _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2, err
    assert f"--listen: cannot listen on {ep}: address already in use".encode() in err, err
    assert b"Traceback" not in err


def test_router_routes_between_clients_announces_the_rig_and_stops_on_sigterm(rig):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with spawned("services.router", "--listen", ep, "--rig", rig) as proc:
        assert f"router ready: listening on {ep}, rig {rig}" in _wait_ready(proc)
        # Clients never talk to each other directly: everything between them goes through the router.
        client = SessionOptions(rig=rig, mode="client", connect=(ep,))
        with Node("a", client) as a, Node("b", client) as b:
            alive = b.watch_alive()
            assert wait_for(lambda: "router" in alive, timeout=5.0)
            got: list[str] = []
            b.session.declare_subscriber(f"sc/{rig}/x", lambda s: got.append(s.payload.to_bytes().decode()))
            pub = a.session.declare_publisher(f"sc/{rig}/x")
            assert wait_for(lambda: pub.matching_status.matching, timeout=5.0)
            pub.put("hello")
            assert wait_for(lambda: got == ["hello"], timeout=5.0)
            t0 = time.monotonic()
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=5.0) == 0
            assert time.monotonic() - t0 < 2.0
            assert wait_for(lambda: "router" not in alive, timeout=15.0)  # a's and b's link is gone with it
        assert b"Traceback" not in proc.stderr.read()


def test_listen_endpoints_may_come_from_the_config_file(rig, tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = tmp_path / "router.json5"
    conf.write_text(json.dumps({"listen": {"endpoints": [ep]}, "mode": "peer"}))
    opts = RouterOptions(config_file=str(conf), rig=rig)
    assert json.loads(router_config(opts).get_json("mode")) == "router"  # always a router
    session, token = open_router(opts)
    try:
        with Node("c", SessionOptions(rig=rig, mode="client", connect=(ep,))) as c:
            assert wait_for(lambda: "router" in c.watch_alive(), timeout=5.0)
    finally:
        token.undeclare()
        session.close()


def test_without_listen_or_file_it_listens_on_loopback_7447_only():
    assert json.loads(router_config(RouterOptions()).get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    with pytest.raises(RouterError, match="--listen"):
        RouterOptions(listen=("tcp",))


@pytest.mark.timeout(180)
def test_rig_processes_with_the_router_as_hub_run_a_trial_and_survive_robot_sims_restart(rig):
    """RigProcesses(router=True): every service connects to the router; a trial runs; robot_sim
    is stopped and started again, and the rig (whose hub did not go away) runs the next one."""
    from services.study.orchestrator import Orchestrator
    from common.scene import load_scene

    with RigProcesses(rig=rig, lockstep=True, router=True, extra={"input": ["--seed", "1"]}) as procs:
        assert procs.command("robot_sim")[-2:] != ["--listen", procs.endpoint]
        assert "router" in procs.procs
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node:
            orch = Orchestrator(node, load_scene(), max_attempt_s=60.0)
            orch.wait_ready(60.0)
            first = orch.run_trial("B", 0.99, seed=1)
            assert first.success, first
            sim = procs.procs["robot_sim"]
            sim.send_signal(signal.SIGTERM)
            assert sim.wait(timeout=5.0) == 0
            assert wait_for(lambda: "robot_sim" not in orch.alive, timeout=5.0)
            with spawned(
                "services.robot_sim",
                "--rig",
                rig,
                "--lockstep",
                "--connect",
                procs.endpoint,
                "--listen",
                "tcp/127.0.0.1:0",
            ) as again:
                orch.wait_ready(60.0)
                second = orch.run_trial("C", 0.99, seed=1)
                assert second.success, second
                again.send_signal(signal.SIGTERM)
                assert again.wait(timeout=5.0) == 0
        codes = procs.stop()
    assert codes.pop("robot_sim") == 0 and all(c == 0 for c in codes.values()), codes
