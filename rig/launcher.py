"""Starts the rig's services as separate processes over zenoh on loopback, and stops them.

robot_sim listens on ``tcp/127.0.0.1:<port>``; every other service connects to it (zenoh
peers then find each other through it), so no router and no multicast are needed. With
``router=True`` the embedded router (``python -m services.router``) listens there instead and
every service, robot_sim included, connects to it: the rig's hub then outlives any one
service. Each child's log goes to a file in ``log_dir``; ``stop`` sends SIGTERM to all (the
services exit 0 within 2 s) and kills any that do not.

The log folder is temporary: leaving the ``with`` block of a run that succeeded (no exception,
every service exited 0) removes it, unless ``keep_logs``; a run that failed keeps it and
names it on standard error, so there is something to read and nothing piles up in /tmp.
"""

from __future__ import annotations

import ctypes
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["RigProcesses", "free_port", "spawn"]

ROOT = Path(__file__).resolve().parents[1]
_PR_SET_PDEATHSIG = 1
_libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def _dies_with(parent: int):
    """preexec_fn of a child of ``parent``: SIGTERM when the parent dies. It makes two system
    calls and takes no lock that another thread of the parent could hold at the fork (the
    function and its arguments are made before it), the reason the subprocess docs give for
    preexec_fn being unsafe in a threaded parent."""
    prctl, option, sig = _libc.prctl, _PR_SET_PDEATHSIG, int(signal.SIGTERM)

    def preexec() -> None:
        prctl(option, sig, 0, 0, 0)
        if os.getppid() != parent:  # the parent died before the prctl: no signal will come
            os._exit(1)

    return preexec


class _Spawner:
    """Forks children from one daemon thread that lives as long as the process."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None

    def popen(self, cmd: list[str], **kwargs) -> subprocess.Popen:
        if _libc is None:  # no PR_SET_PDEATHSIG off Linux
            return subprocess.Popen(cmd, **kwargs)
        with self._lock:
            if self._thread is None or not self._thread.is_alive():  # (not alive: in a forked child)
                self._thread = threading.Thread(target=self._run, name="rig-spawn", daemon=True)
                self._thread.start()
        done: Future = Future()
        self._jobs.put((cmd, kwargs, done))
        return done.result()

    def _run(self) -> None:
        while True:
            cmd, kwargs, done = self._jobs.get()
            try:
                done.set_result(subprocess.Popen(cmd, preexec_fn=_dies_with(os.getpid()), **kwargs))
            except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread
                done.set_exception(exc)


_spawner = _Spawner()


def spawn(cmd: list[str], **kwargs) -> subprocess.Popen:
    """``subprocess.Popen(cmd, **kwargs)`` whose child gets SIGTERM when this process dies."""
    return _spawner.popen(cmd, **kwargs)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class RigProcesses:
    """The services of one local rig. Use as a context manager.

    ``extra``: per-service extra flags, e.g. {"input": ["--seed", "3"]}. ``lockstep``: run the
    lockstep protocol (deterministic, as fast as the pipeline allows). ``services`` is also the
    start order, and ``delays`` (s) holds a service back before it starts; every service
    tolerates any order (zenoh retries the connection to robot_sim's listener), which is
    what the start-order tests exercise. ``keep_logs``: keep the log folder after success.
    ``router``: start the embedded router first as the hub on ``port`` (off by default: one
    process more, and robot_sim as the hub is enough while it runs).
    """

    rig: str
    port: int = field(default_factory=free_port)
    lockstep: bool = False
    services: tuple[str, ...] = ("robot_sim", "inference", "arbiter", "input")
    extra: dict[str, list[str]] = field(default_factory=dict)
    delays: dict[str, float] = field(default_factory=dict)
    keep_logs: bool = False
    router: bool = False
    log_dir: Path = field(default_factory=lambda: Path(tempfile.mkdtemp(prefix="sc-rig-")))
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    exit_codes: dict[str, int] = field(default_factory=dict)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def command(self, service: str) -> list[str]:
        cmd = [sys.executable, "-m", f"services.{service}", "--rig", self.rig]
        if service == "router" or (service == "robot_sim" and not self.router):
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
        for service in (("router",) if self.router else ()) + tuple(self.services):
            if self.delays.get(service, 0.0) > 0.0:
                time.sleep(self.delays[service])
            log = open(self.log_dir / f"{service}.log", "w")
            self.procs[service] = spawn(self.command(service), cwd=ROOT, env=env, stdout=log,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            log.close()  # the child holds its own descriptor
            if service == ("router" if self.router else "robot_sim") and not self.delays:
                time.sleep(0.3)  # let the listener bind before the others connect (saves zenoh's retry)
        return self

    def viz_urls(self, timeout: float = 5.0) -> list[str]:
        """The URLs the viz bridge says to open (its "viz_bridge: open URL" lines), once it has
        printed them; [] when it is not part of this rig or stays silent for ``timeout`` s."""
        if "viz_bridge" not in self.procs:
            return []
        path = self.log_dir / "viz_bridge.log"
        end = time.monotonic() + timeout
        while True:
            text = path.read_text() if path.exists() else ""
            urls = [line.split("open ", 1)[1].strip() for line in text.splitlines() if line.startswith("viz_bridge: open ")]
            if len(urls) >= 2 or time.monotonic() >= end or self.procs["viz_bridge"].poll() is not None:
                return urls
            time.sleep(0.05)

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
        self.exit_codes.update(codes)
        return codes

    def finish(self, failed: bool) -> None:
        """Remove the log folder after a clean run; after a failed one keep it and say where."""
        failed = failed or any(code != 0 for code in self.exit_codes.values())
        if failed or self.keep_logs:
            print(f"service logs kept in {self.log_dir}", file=sys.stderr)
        else:
            shutil.rmtree(self.log_dir, ignore_errors=True)

    def __enter__(self) -> "RigProcesses":
        return self.start()

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        self.stop()
        # Ctrl-C ends a demo on purpose (the processes stop cleanly): not a failure.
        self.finish(failed=exc_type is not None and exc_type is not KeyboardInterrupt)
