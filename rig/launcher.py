"""Starts the rig's services as separate processes over zenoh on loopback, and stops them.

robot_sim listens on ``tcp/127.0.0.1:<port>``; every other service connects to it (zenoh
peers then find each other through it), so no router and no multicast are needed. With
``router=True`` the embedded router (``python -m services.router``) listens there instead and
every service, robot_sim included, connects to it: the rig's hub then outlives any one
service. Each child's log goes to a file in ``log_dir``; ``stop`` sends SIGTERM to all (the
services exit 0 within 2 s) and kills any that do not.

Supervision (``supervise``, on by default): a service that fails while the rig runs (a crash,
a SIGKILL, the OOM killer: any exit but 0 and 2, see ``NOT_RESTARTED``) is started again with the same command, after
``RestartPolicy``'s
backoff (0 s for the first restart, then doubling from 0.5 s to at most 4 s), at most
``max_restarts`` times per service; each restart is logged (and noted in the service's log,
which the new process appends to) and kept in ``restarts``. A restarted service gets
``SC_RECOVER_S`` in its environment: it asks the study orchestrator for the running trial
before it acts (common/context.py). Past the limit the service stays down and whoever needs
it sees it gone (the orchestrator's RigNotReady).

The log folder is temporary: leaving the ``with`` block of a run that succeeded (no exception,
every service exited 0, nothing restarted) removes it, unless ``keep_logs``; a run that failed
keeps it and names it on standard error, so there is something to read and nothing piles up in
/tmp.
"""

from __future__ import annotations

import ctypes
import logging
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

from common.context import RECOVER_ENV, RESTART_RECOVER_S

__all__ = ["RigProcesses", "RestartPolicy", "Restart", "free_port", "spawn"]

ROOT = Path(__file__).resolve().parents[1]
log = logging.getLogger("sc.rig")
#: Exit codes the supervisor leaves alone: 0, a service that stopped because it was asked to
#: (SIGINT/SIGTERM: a Ctrl-C reaches the whole process group before ``stop``), and 2, a
#: configuration the service refused (a restart would refuse it again).
NOT_RESTARTED = (0, 2)
#: The services that take part in the lockstep protocol (each has a ``--lockstep`` flag).
LOCKSTEP_SERVICES = ("robot_sim", "arbiter", "input", "viz_bridge")
_PR_SET_PDEATHSIG = 1
_libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def _dies_with(parent: int):
    """preexec_fn of a child of ``parent``: SIGTERM when the parent dies. It makes two system
    calls and takes no lock that another thread of the parent could hold at the fork (the
    function and its arguments are made before it), the reason the subprocess docs give for
    preexec_fn being unsafe in a threaded parent."""
    assert _libc is not None  # Linux only, as its caller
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


def opened_urls(text: str) -> list[str]:
    """The URLs in the viz bridge's "viz_bridge: open URL" lines of ``text`` (its output)."""
    return [line.split("open ", 1)[1].strip() for line in text.splitlines() if line.startswith("viz_bridge: open ")]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    """Whether a TCP socket listens on loopback ``port``. On Linux read from /proc/net/tcp (no
    connection made: a probe's half-open link would be a stranger to the zenoh listener);
    elsewhere try to connect."""
    table = Path("/proc/net/tcp")
    if table.exists():
        want = f":{port:04X}"
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            if fields[1].endswith(want) and fields[3] == "0A":  # 0A: TCP_LISTEN
                return True
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_listening(port: int, proc: subprocess.Popen, timeout: float = 30.0) -> bool:
    """Wait until ``proc`` listens on ``port`` (True), has exited, or ``timeout`` s passed (False)."""
    end = time.monotonic() + timeout
    while not _listening(port):
        if proc.poll() is not None or time.monotonic() >= end:
            return False
        time.sleep(0.02)
    return True


@dataclass(frozen=True)
class RestartPolicy:
    """How the launcher restarts a service that died. ``max_restarts`` per service and run;
    the n-th restart waits ``min(max_backoff_s, first_backoff_s * 2 ** (n - 2))`` (the first
    none: a study waits on it); ``poll_s``: how often the children are checked."""

    max_restarts: int = 5
    first_backoff_s: float = 0.5
    max_backoff_s: float = 4.0
    poll_s: float = 0.05

    def __post_init__(self) -> None:
        if not 0 <= self.max_restarts <= 100:
            raise ValueError(f"max_restarts: {self.max_restarts} is outside 0..100")
        if not (0.0 <= self.first_backoff_s <= self.max_backoff_s <= 60.0 and 0.0 < self.poll_s <= 1.0):
            raise ValueError("backoff: need 0 <= first_backoff_s <= max_backoff_s <= 60 and 0 < poll_s <= 1")

    def backoff_s(self, n: int) -> float:
        """The wait before the ``n``-th restart (1, 2, ...) of a service."""
        return 0.0 if n <= 1 else min(self.max_backoff_s, self.first_backoff_s * 2 ** (n - 2))


@dataclass(frozen=True)
class Restart:
    """One restart: which service, how its process ended (``exit_code``; -9 is SIGKILL), when
    (``time.monotonic()`` it was seen gone), after what wait, and the new process' pid."""

    service: str
    exit_code: int
    seen_at: float
    backoff_s: float
    pid: int


@dataclass
class RigProcesses:
    """The services of one local rig. Use as a context manager.

    ``extra``: per-service extra flags, e.g. {"input": ["--seed", "3"]}. ``lockstep``: run the
    lockstep protocol (deterministic, as fast as the pipeline allows). ``services`` is also the
    start order, and ``delays`` (s) holds a service back before it starts; every service
    tolerates any order (zenoh retries the connection to robot_sim's listener), which is
    what the start-order tests exercise. ``keep_logs``: keep the log folder after success.
    ``router``: start the embedded router first as the hub on ``port`` (off by default: one
    process more, and robot_sim as the hub is enough while it runs). ``join``: the endpoint of
    a rig that is already running (its router or robot_sim): every service started here
    connects to it, and none is the hub. ``supervise``: restart a
    service that dies (see the module docstring), by ``restart``.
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
    supervise: bool = True
    join: str | None = None
    stdin_of: tuple[str, ...] = ()  # services that read this process' stdin (the terminal keyboard)
    restart: RestartPolicy = field(default_factory=RestartPolicy)
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    exit_codes: dict[str, int] = field(default_factory=dict)
    restarts: list[Restart] = field(default_factory=list)
    given_up: list[str] = field(default_factory=list)  # services past max_restarts, left down

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._supervisor: threading.Thread | None = None

    @property
    def endpoint(self) -> str:
        return self.join or f"tcp/127.0.0.1:{self.port}"

    def command(self, service: str) -> list[str]:
        cmd = [sys.executable, "-m", f"services.{service}", "--rig", self.rig]
        if self.join is None and (service == "router" or (service == "robot_sim" and not self.router)):
            cmd += ["--listen", self.endpoint]
        else:
            cmd += ["--connect", self.endpoint, "--listen", "tcp/127.0.0.1:0"]
        if self.lockstep and service in LOCKSTEP_SERVICES:
            cmd.append("--lockstep")
        if service == "input":
            cmd += ["--source", "simulated"]
        return cmd + self.extra.get(service, [])

    def _spawn(self, service: str, restarted: bool = False) -> subprocess.Popen:
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        if restarted:
            env[RECOVER_ENV] = str(RESTART_RECOVER_S)
        out = open(self.log_dir / f"{service}.log", "a" if restarted else "w")
        try:
            return spawn(
                self.command(service),
                cwd=ROOT,
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=None if service in self.stdin_of else subprocess.DEVNULL,
            )
        finally:
            out.close()  # the child holds its own descriptor

    def start(self) -> "RigProcesses":
        for service in (("router",) if self.router else ()) + tuple(self.services):
            if self.delays.get(service, 0.0) > 0.0:
                time.sleep(self.delays[service])
            with self._lock:
                self.procs[service] = self._spawn(service)
            if self.join is None and service == ("router" if self.router else "robot_sim") and not self.delays:
                # The hub listens before anyone connects, the others and a client the caller
                # opens next alike (a client's open fails when nothing listens yet).
                if not wait_listening(self.port, self.procs[service]):
                    log.warning(
                        "rig %s: %s is not listening on %s (log %s)",
                        self.rig,
                        service,
                        self.endpoint,
                        self.log_dir / f"{service}.log",
                    )
        if self.supervise and self._supervisor is None:
            self._supervisor = threading.Thread(target=self._supervise, name="rig-supervisor", daemon=True)
            self._supervisor.start()
        return self

    def _supervise(self) -> None:
        """Restart each service that exits before ``stop`` (see the module docstring)."""
        pending: dict[str, tuple[float, int, float]] = {}  # service -> (restart at, exit code, seen at)
        while not self._stopping.wait(self.restart.poll_s):
            now = time.monotonic()
            with self._lock:
                for service, proc in self.procs.items():
                    code = proc.poll()
                    if code in (None,) + NOT_RESTARTED or service in pending or service in self.given_up:
                        continue
                    n = sum(r.service == service for r in self.restarts) + 1
                    if n > self.restart.max_restarts:
                        self.given_up.append(service)
                        log.error(
                            "rig %s: %s exited with %s; not restarted again (%d restarts already; log %s)",
                            self.rig,
                            service,
                            code,
                            n - 1,
                            self.log_dir / f"{service}.log",
                        )
                        continue
                    wait = self.restart.backoff_s(n)
                    pending[service] = (now + wait, code, now)
                    log.warning(
                        "rig %s: %s exited with %s; restarting it (%d of at most %d) in %.1f s",
                        self.rig,
                        service,
                        code,
                        n,
                        self.restart.max_restarts,
                        wait,
                    )
                for service, (at, code, seen) in list(pending.items()):
                    if now < at or self._stopping.is_set():
                        continue
                    del pending[service]
                    with open(self.log_dir / f"{service}.log", "a") as f:
                        f.write(f"--- rig: exited with {code}; restarted by the launcher ---\n")
                    proc = self.procs[service] = self._spawn(service, restarted=True)
                    self.restarts.append(Restart(service, code, seen, round(at - seen, 3), proc.pid))

    def viz_urls(self, timeout: float = 5.0) -> list[str]:
        """The URLs the viz bridge says to open (its "viz_bridge: open URL" lines), once it has
        printed them; [] when it is not part of this rig or stays silent for ``timeout`` s."""
        if "viz_bridge" not in self.procs:
            return []
        path = self.log_dir / "viz_bridge.log"
        end = time.monotonic() + timeout
        while True:
            text = path.read_text() if path.exists() else ""
            urls = opened_urls(text)
            if len(urls) >= 2 or time.monotonic() >= end or self.procs["viz_bridge"].poll() is not None:
                return urls
            time.sleep(0.05)

    def dead(self) -> list[str]:
        """Services whose process has exited (and is not restarted yet)."""
        with self._lock:
            return [name for name, p in self.procs.items() if p.poll() is not None]

    def pid(self, service: str) -> int:
        """The pid of ``service``'s current process."""
        with self._lock:
            return self.procs[service].pid

    def tail(self, service: str, lines: int = 20) -> str:
        path = self.log_dir / f"{service}.log"
        return "\n".join(path.read_text().splitlines()[-lines:]) if path.exists() else ""

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """SIGTERM every service, wait, kill stragglers; return the exit codes. A service stops
        well within a second on an idle machine; ``timeout`` is for a loaded one (the recorder
        drains its queue and writes the segment's summary, which a kill would cost it)."""
        self._stopping.set()  # no restarts from here on
        if self._supervisor is not None:
            self._supervisor.join()
            self._supervisor = None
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
        """Remove the log folder after a clean run; after a failed one (or one with restarts: what
        made a service die is in its log) keep it and say where."""
        failed = failed or bool(self.restarts or self.given_up) or any(code != 0 for code in self.exit_codes.values())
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
