"""Every service runs as ``python -m services.<name>``: --help works, and SIGTERM ends it cleanly."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from tests.conftest import spawned, wait_for

SERVICES = ["input", "inference", "arbiter", "viz_bridge", "robot_sim"]


@pytest.mark.parametrize("service", SERVICES)
def test_help_lists_the_shared_session_flags(service):
    with spawned(f"services.{service}", "--help") as proc:
        out, err = (b.decode() for b in proc.communicate(timeout=30))
    assert proc.returncode == 0, err
    for flag in ("--rig", "--mode", "--connect", "--listen", "--config", "--multicast"):
        assert flag in out


def own_ports(service: str, tmp: Path) -> list[str]:
    """Flags that keep a service off fixed ports and out of the user's home (viz_bridge's
    viewers listen on 8765 and 8443 by default and keep their certificates in ~/.local)."""
    if service == "viz_bridge":
        return ["--foxglove-port", "0", "--https-port", "0", "--state-dir", str(tmp)]
    return []


@pytest.mark.parametrize("service", SERVICES)
def test_service_exits_zero_within_two_seconds_of_sigterm(service, make_node, rig, endpoint, tmp_path):
    watcher = make_node("watcher")
    alive = watcher.watch_alive()
    with spawned(f"services.{service}", "--rig", rig, "--connect", endpoint, *own_ports(service, tmp_path)) as proc:
        assert wait_for(lambda: service in alive or proc.poll() is not None, timeout=20.0)
        assert proc.poll() is None, proc.stderr.read()
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5.0)
        elapsed = time.monotonic() - t0
        assert rc == 0, proc.stderr.read()
    assert elapsed < 2.0
    # Its session is closed: the liveliness token is withdrawn, not left to time out.
    assert wait_for(lambda: service not in alive, timeout=1.0)


def test_bad_flag_value_exits_2_naming_it():
    with spawned("services.viz_bridge", "--rig", "bad/rig") as proc:
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert b"rig" in err


def test_viz_bridge_on_a_busy_port_exits_2_naming_the_flag(tmp_path):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with spawned(
            "services.viz_bridge",
            "--rig",
            "busy",
            "--listen",
            "tcp/127.0.0.1:0",
            "--foxglove-port",
            "0",
            "--https-port",
            str(port),
            "--state-dir",
            str(tmp_path),
        ) as proc:
            _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert f"https-port: cannot listen on 127.0.0.1:{port}".encode() in err
    assert b"Traceback" not in err
