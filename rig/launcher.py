"""Starts the rig's services as separate processes over zenoh on loopback, and stops them.

robot_sim listens on ``tcp/127.0.0.1:<port>``; every other service connects to it (zenoh
peers then find each other through it), so no router and no multicast are needed. Each
child's log goes to a file in ``log_dir``; ``stop`` sends SIGTERM to all (the services exit 0
within 2 s) and kills any that do not.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["RigProcesses", "free_port"]

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class RigProcesses:
    """The services of one local rig. Use as a context manager.

    ``extra``: per-service extra flags, e.g. {"input": ["--seed", "3"]}. ``lockstep``: run the
    lockstep protocol (deterministic, as fast as the pipeline allows).
    """

    rig: str
    port: int = field(default_factory=free_port)
    lockstep: bool = False
    services: tuple[str, ...] = ("robot_sim", "inference", "arbiter", "input")
    extra: dict[str, list[str]] = field(default_factory=dict)
    log_dir: Path = field(default_factory=lambda: Path(tempfile.mkdtemp(prefix="sc-rig-")))
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def command(self, service: str) -> list[str]:
        cmd = [sys.executable, "-m", f"services.{service}", "--rig", self.rig]
        if service == "robot_sim":
            cmd += ["--listen", self.endpoint]
        else:
            cmd += ["--connect", self.endpoint, "--listen", "tcp/127.0.0.1:0"]
        if self.lockstep and service in ("robot_sim", "arbiter"):
            cmd.append("--lockstep")
        if service == "input":
            cmd += ["--source", "simulated"]
        return cmd + self.extra.get(service, [])

    def start(self) -> "RigProcesses":
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        for service in self.services:
            log = open(self.log_dir / f"{service}.log", "w")
            self.procs[service] = subprocess.Popen(self.command(service), cwd=ROOT, env=env, stdout=log,
                                                   stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            log.close()  # the child holds its own descriptor
            if service == "robot_sim":
                time.sleep(0.3)  # let the listener bind before the others connect
        return self

    def dead(self) -> list[str]:
        """Services whose process has exited."""
        return [name for name, p in self.procs.items() if p.poll() is not None]

    def tail(self, service: str, lines: int = 20) -> str:
        path = self.log_dir / f"{service}.log"
        return "\n".join(path.read_text().splitlines()[-lines:]) if path.exists() else ""

    def stop(self, timeout: float = 3.0) -> dict[str, int]:
        """SIGTERM every service, wait, kill stragglers; return the exit codes."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        end = time.monotonic() + timeout
        codes: dict[str, int] = {}
        for name, p in self.procs.items():
            try:
                codes[name] = p.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
        return codes

    def __enter__(self) -> "RigProcesses":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
