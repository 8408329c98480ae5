"""Two hosts in Linux network namespaces (issue 12): robot_sim on one, the router and every other
service on the other, one veth cable between them. Cutting the cable stops the arm within
robot_sim's command timeout; plugging it back in resumes the rig.

The test makes its own pair of network namespaces, ``scmh<pid>a`` (the robot's host) and
``scmh<pid>b`` (the rig's host), joined by a veth pair (each end named after its namespace,
created inside it) whose addresses, a /30 of 10.254.0.0/16, exist only there: nothing on the
host's own network changes and no packet leaves the two namespaces.

- Host B: the router (``python -m services.router``, listening on B's veth address for robot_sim
  and on B's loopback for the rest), inference, arbiter, input (the simulated operator) and a
  study process (the orchestrator's trials, and a log of the robot states and liveliness B
  sees), all in client mode through the router, as the README's "Several machines" says.
- Host A: robot_sim, connected to the router across the cable, and an observer: a zenoh client of
  robot_sim on A's loopback logging every state robot_sim publishes, so what the arm does while
  the cable is out is seen from robot_sim's side. robot_sim runs as a peer (as the launcher runs
  it) only so that the observer has something on A to connect to; it listens on A's loopback
  alone, and its only connection across the cable is the one to the router (checked with ``ss``).

Real time, not lockstep: the command timeout is a real-time safety property (in lockstep the
arm waits for the next command anyway). The cable is cut by taking A's end down (what ``ip link
set DEV down`` does, sent as one netlink request, see LinkSwitch): this kernel has no
``sch_netem`` (``tc qdisc add ... netem`` answers "Specified qdisc kind is unknown"), and a
downed link is the robot's host losing its network: A has no route to B, B's end no carrier, and
both TCP ends see silence, no reset. Two cuts, each in the middle of a trial:

1. 3 s, inside zenoh's 10 s lease: every session survives; the arm stops, and once the link is
   back TCP delivers again, robot_sim's commands resume and the same trial completes.
2. Until B sees robot_sim's liveliness token go (the lease, 10 s) and 1 s more: the router drops
   robot_sim's session, the running trial ends as a fault of the rig (RigNotReady, not a failed
   grasp), robot_sim reconnects once the link is back (zenoh's connect retry), and a new trial
   completes.

Each prints the measured stop and resume times. Every process runs in its own process group and
is killed at the end; both namespaces (and with them the veth pair) are deleted in the fixture's
teardown, and ``scmh*`` namespaces of earlier runs whose test process is gone (a crash, a
``kill -9``) are removed, with anything still running in them, before the test starts.
"""

from __future__ import annotations

import ctypes
import ipaddress
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import pytest

from rig.launcher import spawn
from services.robot_sim.config import SimConfig

ROOT = Path(__file__).resolve().parents[1]
PREFIX = "scmh"
ROUTER_PORT = 7447
SIM_LOCAL_PORT = 7448  # robot_sim's listener on A's loopback, for the observer
COMMAND_TIMEOUT_S = SimConfig().command_timeout_s  # robot_sim's default, which the rig runs with
SHORT_CUT_S = 3.0  # the short cut: well inside zenoh's lease, so every session survives it
LEASE_S = 10.0  # zenoh's default lease (transport/link/tx/lease, 10000 ms)
RETRY_MAX_S = 4.0  # zenoh's default longest wait between connection attempts (connect/retry/period_max_ms)


# --- namespaces ---------------------------------------------------------------------------------


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    res = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if check and res.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {res.stderr.strip()} (exit {res.returncode})")
    return res


def _netns_list() -> list[str]:
    out = _ip("netns", "list", check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def _kill_netns(name: str) -> None:
    """Kill whatever still runs in namespace ``name`` (its processes are this test's), then delete it."""
    pids = _ip("netns", "pids", name, check=False).stdout.split()
    for pid in pids:
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass
    _ip("netns", "del", name, check=False)


def _remove_stale() -> None:
    """Namespaces of this test left by an earlier run whose process is gone (a crash, a kill -9)."""
    for name in _netns_list():
        m = re.fullmatch(rf"{PREFIX}(\d+)[ab]", name)
        if m and not Path(f"/proc/{m.group(1)}").exists():
            _kill_netns(name)


def _subnet() -> ipaddress.IPv4Network:
    """A /30 for this run in 10.254.0.0/16, none of whose addresses the host itself uses."""
    host = _ip("-4", "-o", "addr", "show", check=False).stdout
    used = [ipaddress.ip_interface(a).network for a in re.findall(r"inet (\S+)", host)]
    pool = ipaddress.ip_network("10.254.0.0/16")
    if any(pool.overlaps(n) for n in used):
        pool = ipaddress.ip_network("172.31.252.0/22")
    blocks = list(pool.subnets(new_prefix=30))
    return blocks[os.getpid() % len(blocks)]


CLONE_NEWNET = 0x40000000
RTM_NEWLINK, NLMSG_ERROR = 16, 2
NLM_F_REQUEST, NLM_F_ACK = 0x1, 0x4
IFF_UP = 0x1


class LinkSwitch:
    """Sets one link of a namespace up or down with a netlink request from this process: the
    request ``ip link set DEV up|down`` sends, without forking ``ip``, so the instant of the cut
    is known to within the system call (forking and running ``ip`` itself took up to 150 ms on
    the loaded two-core machine). The socket is made in a short-lived thread that joined the
    namespace (``setns`` affects only its thread); a socket stays in the namespace it was made in."""

    def __init__(self, ns: str, dev: str) -> None:
        self.index = int(_ip("-n", ns, "-o", "link", "show", "dev", dev).stdout.split(":", 1)[0])
        self.seq = 0
        made: dict[str, object] = {}

        def make() -> None:
            try:
                libc = ctypes.CDLL(None, use_errno=True)
                fd = os.open(f"/run/netns/{ns}", os.O_RDONLY)
                try:
                    if libc.setns(fd, CLONE_NEWNET) != 0:
                        raise OSError(ctypes.get_errno(), f"setns into {ns}")
                finally:
                    os.close(fd)
                made["sock"] = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, socket.NETLINK_ROUTE)
            except Exception as exc:  # noqa: BLE001 - raised below, in the caller's thread
                made["error"] = exc

        thread = threading.Thread(target=make, name=f"netns-{ns}")
        thread.start()
        thread.join()
        if "error" in made:
            raise made["error"]  # type: ignore[misc]
        self.sock: socket.socket = made["sock"]  # type: ignore[assignment]
        self.sock.bind((0, 0))

    def set(self, up: bool) -> tuple[float, float]:
        """Bring the link up or down; returns (monotonic time before, after) the request."""
        self.seq += 1
        body = struct.pack("=BxHiII", socket.AF_UNSPEC, 0, self.index, IFF_UP if up else 0, IFF_UP)
        msg = struct.pack("=IHHII", 16 + len(body), RTM_NEWLINK, NLM_F_REQUEST | NLM_F_ACK, self.seq, 0) + body
        before = time.monotonic()
        self.sock.send(msg)  # the kernel changes the link inside this call
        after = time.monotonic()
        reply = self.sock.recv(65536)
        kind = struct.unpack_from("=H", reply, 4)[0]
        error = struct.unpack_from("=i", reply, 16)[0]
        if kind != NLMSG_ERROR or error != 0:
            raise OSError(-error, f"netlink: setting link {self.index} {'up' if up else 'down'} failed")
        return before, after

    def close(self) -> None:
        self.sock.close()


@dataclass
class Hosts:
    """The two namespaces, their veth ends and addresses."""

    a: str
    b: str
    addr_a: str
    addr_b: str

    def run(self, ns: str, *cmd: str, check: bool = True) -> subprocess.CompletedProcess:
        return subprocess.run(
            ["ip", "netns", "exec", ns, *cmd], capture_output=True, text=True, check=check, timeout=10
        )


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces (ip netns add)")
    for tool in ("ip", "ss"):
        if shutil.which(tool) is None:
            pytest.skip(f"needs {tool} (iproute2)")
    _remove_stale()
    tag = f"{PREFIX}{os.getpid()}"
    a, b = tag + "a", tag + "b"
    made: list[str] = []
    try:
        for ns in (a, b):
            res = _ip("netns", "add", ns, check=False)
            if res.returncode != 0:
                pytest.skip(f"cannot create a network namespace: ip netns add {ns}: {res.stderr.strip()}")
            made.append(ns)
        # The veth pair is created with each end already inside its namespace: it never exists on the host.
        _ip("link", "add", a, "netns", a, "type", "veth", "peer", "name", b, "netns", b)
        net = _subnet()
        addr_a, addr_b = (str(h) for h in list(net.hosts())[:2])
        for ns, addr in ((a, addr_a), (b, addr_b)):
            _ip("-n", ns, "addr", "add", f"{addr}/{net.prefixlen}", "dev", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", ns, "up")
        yield Hosts(a, b, addr_a, addr_b)
    finally:
        for ns in made:
            _kill_netns(ns)
        left = [ns for ns in made if ns in _netns_list()]
        assert not left, f"network namespaces not removed: {left}"


# --- processes ----------------------------------------------------------------------------------

OBSERVER_A = r"""
import json, sys, time, threading
from common.keys import Topic
from common.service import Node
from common.session import SessionOptions
rig, ep = sys.argv[1], sys.argv[2]
out = sys.stdout
lock = threading.Lock()
with Node("observer", SessionOptions(rig=rig, mode="client", connect=(ep,))) as node:
    def on_state(s):
        line = json.dumps({"t": time.monotonic(), "tick": s.tick, "stamp": s.stamp_ns, "cmd": s.command_seq,
                           "dq": max((abs(v) for v in s.dq), default=0.0), "q": list(s.q), "trial": s.trial_id})
        with lock:
            out.write(line + "\n")
            out.flush()
    node.subscribe(Topic.ROBOT_STATE, on_state)
    print(json.dumps({"ev": "up"}), flush=True)
    sys.stdin.read()
"""

STUDY_B = r"""
import json, sys, time, threading
from common.keys import Topic
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from services.study.orchestrator import Orchestrator
rig, ep = sys.argv[1], sys.argv[2]
lock = threading.Lock()
def emit(**kw):
    line = json.dumps(kw)
    with lock:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()
with Node("study", SessionOptions(rig=rig, mode="client", connect=(ep,))) as node:
    node.watch_alive(lambda service, alive: emit(ev="alive", t=time.monotonic(), service=service, alive=alive))
    node.subscribe(Topic.ROBOT_STATE, lambda s: emit(ev="state", t=time.monotonic(), stamp=s.stamp_ns))
    orch = Orchestrator(node, load_scene(), max_attempt_s=60.0)
    orch.on_fault = lambda f: emit(ev="fault", t=time.monotonic(), service=f.service, reason=f.reason)
    orch.wait_ready(60.0)
    emit(ev="ready", t=time.monotonic())
    for line in sys.stdin:
        obj, alpha, seed = line.split()
        try:
            orch.wait_ready(30.0)
            m = orch.run_trial(obj, float(alpha), seed=int(seed))
            emit(ev="trial", t=time.monotonic(), **m.as_dict())
        except Exception as exc:
            emit(ev="trial_error", t=time.monotonic(), error=f"{type(exc).__name__}: {exc}")
"""


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path
    lines: list[dict] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    reader: threading.Thread | None = None

    def read(self) -> None:
        for raw in self.popen.stdout:
            try:
                item = json.loads(raw)
            except ValueError:
                continue
            with self.lock:
                self.lines.append(item)

    def snapshot(self) -> list[dict]:
        with self.lock:
            return list(self.lines)

    def tail(self, n: int = 30) -> str:
        return "\n".join(self.log.read_text().splitlines()[-n:]) if self.log.exists() else ""


class Rig:
    """The processes of the test, each in its own process group, all killed by ``close``."""

    def __init__(self, hosts: Hosts, log_dir: Path) -> None:
        self.hosts, self.log_dir = hosts, log_dir
        self.procs: dict[str, Proc] = {}
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("SC_")}
        self.env.update(PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")

    def start(self, name: str, ns: str, argv: list[str], piped: bool = False) -> Proc:
        log = self.log_dir / f"{name}.log"
        with open(log, "w") as err:
            popen = spawn(
                ["ip", "netns", "exec", ns, sys.executable, *argv],
                cwd=ROOT,
                env=self.env,
                stdout=subprocess.PIPE if piped else err,
                stderr=err,
                stdin=subprocess.PIPE if piped else subprocess.DEVNULL,
                start_new_session=True,
                text=True,
            )
        proc = self.procs[name] = Proc(name, popen, log)
        if piped:
            proc.reader = threading.Thread(target=proc.read, name=f"read-{name}", daemon=True)
            proc.reader.start()
        return proc

    def wait_log(self, name: str, text: str, timeout: float) -> None:
        proc = self.procs[name]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in proc.log.read_text():
                return
            if proc.popen.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{name} never logged {text!r}:\n{proc.tail()}")

    def dead(self) -> dict[str, str]:
        return {n: p.tail() for n, p in self.procs.items() if p.popen.poll() is not None}

    def close(self) -> None:
        for proc in self.procs.values():
            if proc.popen.poll() is None:
                try:
                    os.killpg(proc.popen.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        end = time.monotonic() + 3.0
        for proc in self.procs.values():
            try:
                proc.popen.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(proc.popen.pid, signal.SIGKILL)  # the group: anything the process left behind
            except ProcessLookupError:
                pass
            proc.popen.wait()
            if proc.reader is not None:
                proc.reader.join(timeout=2.0)  # it reads to the end of the pipe, then the pipe is closed
            for stream in (proc.popen.stdin, proc.popen.stdout):
                if stream is not None:
                    try:
                        stream.close()
                    except BrokenPipeError:  # stdin of a process that is gone
                        pass


def wait_until(predicate, timeout: float, every: float = 0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    return predicate()


# --- the test -----------------------------------------------------------------------------------


@dataclass
class Cut:
    start: float  # just before the request to take the link down
    down: float  # when it returned: the link is down (the cut's instant, for the measures)
    restored: float  # when the request to bring it up returned


class Watch:
    """What the two observers saw: robot states in A (robot_sim's side), states, commands,
    liveliness and trial results in B."""

    def __init__(self, obs: Proc, study: Proc) -> None:
        self.obs, self.study = obs, study

    def a(self) -> list[dict]:
        return [x for x in self.obs.snapshot() if "tick" in x]

    def b(self, ev: str) -> list[dict]:
        return [x for x in self.study.snapshot() if x.get("ev") == ev]

    def moving_in_new_trial(self, asked: float, seconds: float) -> bool:
        """robot_sim was reset into a trial newer than the one it was in at ``asked`` (the reset
        is the trial's last step before the operator's attempt), then applied a command and
        moved the joints on every tick of the last ``seconds``."""
        s = self.a()
        then = max((x["trial"] for x in s if x["t"] <= asked), default=0)
        if not s or s[-1]["t"] - asked < seconds:
            return False
        recent = [x for x in s if x["t"] > s[-1]["t"] - seconds]
        return all(x["trial"] > then and x["cmd"] and x["dq"] > 0.0 for x in recent)

    def trial(self, after: float) -> dict | None:
        return next((x for x in self.study.snapshot() if x.get("ev", "").startswith("trial") and x["t"] > after), None)


def first(items, predicate):
    return next((x for x in items if predicate(x)), None)


def cut_link(switch: LinkSwitch, until) -> Cut:
    """Take A's end of the cable down, wait for ``until(cut)`` to hold, bring it back up."""
    cut = Cut(*switch.set(up=False), 0.0)
    try:
        until(cut)
    finally:
        cut.restored = switch.set(up=True)[1]
    return cut


@dataclass(frozen=True)
class Stop:
    wall_s: float  # from the link going down to the observer's receipt of the first held state
    message_s: float  # robot_sim's message time from the newest state the observer had at the cut to that state


def check_stopped(watch: Watch, cut: Cut) -> Stop:
    """The arm was moving at the cut, stopped within the command timeout (seen in A) and held
    still until the link came back."""
    # (the observer's lines reach this process through a pipe: wait for those of the restore)
    assert wait_until(lambda: watch.a()[-1]["t"] > cut.restored, 10.0), "the observer in A fell silent"
    s = watch.a()
    before = [x for x in s if cut.start - 0.2 < x["t"] <= cut.start]
    assert before and all(x["cmd"] and x["dq"] > 0.0 for x in before), "the arm was not moving when the link was cut"
    at_cut = [x for x in s if x["t"] <= cut.down][-1]
    stop = first(s, lambda x: x["t"] > cut.start and x["cmd"] == 0 and x["dq"] == 0.0)
    assert stop is not None, "the arm never stopped after the cut"
    held = [x for x in s if stop["t"] <= x["t"] <= cut.restored]
    # (0.5 s: robot_sim's loop overran by up to 56 ms at a time on the loaded machine)
    assert held[-1]["t"] > cut.restored - 0.5, "robot_sim stopped publishing states while the link was out"
    assert all(x["cmd"] == 0 and x["dq"] == 0.0 and x["q"] == stop["q"] for x in held), (
        "the arm moved while the link was out"
    )
    took = Stop(stop["t"] - cut.down, (stop["stamp"] - at_cut["stamp"]) * 1e-9)
    # robot_sim's rule, in its message time: the last command it got (stamped no later than the
    # cut) turns stale one tick after the timeout: 110 ms. Measured from the newest state the
    # observer had at the cut, which lags robot_sim by its delivery and scheduling (0-3 ticks on
    # the loaded two-core machine): 100 ms allowed for that.
    tick = 1.0 / SimConfig().rate_hz
    assert took.message_s <= COMMAND_TIMEOUT_S + tick + 0.1, took
    assert took.wall_s <= 0.5, took  # wall time too (robot_sim's loop may lag under load, not by seconds)
    return took


def check_resumed(watch: Watch, cut: Cut, timeout: float) -> dict[str, float]:
    """After the link is back: states published after the restore reach B, robot_sim applies
    commands again and the arm moves. Returns each delay (s after the link came up)."""
    newest_then = max(x["stamp"] for x in watch.a() if x["t"] <= cut.restored)

    def delays():
        b = first(watch.b("state"), lambda x: x["t"] > cut.restored and x["stamp"] > newest_then)
        cmd = first(watch.a(), lambda x: x["t"] > cut.restored and x["cmd"])
        move = first(watch.a(), lambda x: x["t"] > cut.restored and x["dq"] > 0.0)
        return (b, cmd, move) if b and cmd and move else None

    got = wait_until(delays, timeout)
    assert got, f"the rig did not resume within {timeout:.0f} s of the link coming back"
    b, cmd, move = got
    return {
        "states in B": b["t"] - cut.restored,
        "commands applied by robot_sim": cmd["t"] - cut.restored,
        "arm moving": move["t"] - cut.restored,
    }


def run_trial(study: Proc, obj: str, seed: int) -> float:
    t = time.monotonic()
    study.popen.stdin.write(f"{obj} 0.99 {seed}\n")
    study.popen.stdin.flush()
    return t


@pytest.mark.timeout(120)
def test_robot_sim_on_another_host_stops_when_the_link_is_cut_and_resumes_when_restored(hosts, tmp_path, rig):
    t0 = time.monotonic()
    remote = f"tcp/{hosts.addr_b}:{ROUTER_PORT}"  # the router as robot_sim sees it, across the cable
    local_b = f"tcp/127.0.0.1:{ROUTER_PORT}"  # the router for B's own services
    procs = Rig(hosts, tmp_path)
    switch = LinkSwitch(hosts.a, hosts.a)  # A's end of the cable
    try:
        procs.start("router", hosts.b, ["-m", "services.router", "--rig", rig, "--listen", remote, "--listen", local_b])
        procs.wait_log("router", "router ready", 20.0)
        procs.start(
            "robot_sim",
            hosts.a,
            [
                "-m",
                "services.robot_sim",
                "--rig",
                rig,
                "--connect",
                remote,
                "--listen",
                f"tcp/127.0.0.1:{SIM_LOCAL_PORT}",
            ],
        )
        for service in ("inference", "arbiter", "input"):
            extra = ["--source", "simulated", "--seed", "1"] if service == "input" else []
            procs.start(
                service,
                hosts.b,
                ["-m", f"services.{service}", "--rig", rig, "--mode", "client", "--connect", local_b, *extra],
            )
        procs.wait_log("robot_sim", "robot_sim up", 30.0)
        obs = procs.start("observer_a", hosts.a, ["-c", OBSERVER_A, rig, f"tcp/127.0.0.1:{SIM_LOCAL_PORT}"], piped=True)
        study = procs.start("study_b", hosts.b, ["-c", STUDY_B, rig, local_b], piped=True)
        watch = Watch(obs, study)
        assert wait_until(lambda: watch.b("ready"), 60.0), (procs.dead(), study.tail())
        print(f"\nrig up across the link after {time.monotonic() - t0:.1f} s")

        # robot_sim's only TCP connection across the cable is to the router.
        ss = hosts.run(hosts.a, "ss", "-Htn", "state", "established").stdout
        across = [line.split()[-1] for line in ss.splitlines() if hosts.addr_b in line]
        assert across and all(peer == f"{hosts.addr_b}:{ROUTER_PORT}" for peer in across), ss

        # 1. A short cut (a dropped cable, 3 s: well inside zenoh's 10 s lease) in the middle of a trial.
        asked = run_trial(study, "B", 1)
        assert wait_until(lambda: watch.moving_in_new_trial(asked, 1.0), 30.0), (procs.dead(), watch.a()[-3:])
        cut = cut_link(switch, lambda c: time.sleep(SHORT_CUT_S))
        stop = check_stopped(watch, cut)
        # TCP retransmits into the silence with a doubling timeout, so the first retransmission
        # after the restore may come up to about as long again as the cut (+ its 200 ms minimum).
        resumed = check_resumed(watch, cut, SHORT_CUT_S + 3.0)
        trial = wait_until(lambda: watch.trial(asked), 40.0)
        assert trial and trial["ev"] == "trial" and trial["success"], (trial, procs.dead())
        print(
            f"short cut ({cut.restored - cut.down:.1f} s): arm stopped {stop.wall_s * 1000:.0f} ms after the link "
            f"went down ({stop.message_s * 1000:.0f} ms of robot_sim's time; command timeout "
            f"{COMMAND_TIMEOUT_S * 1000:.0f} ms); "
            f"after it came back: "
            + ", ".join(f"{k} {v:.2f} s" for k, v in resumed.items())
            + f"; the trial completed (time to grasp {trial['time_to_grasp_s']} s)"
        )

        # 2. A long cut: past zenoh's lease, so the router drops robot_sim's session (and its
        # liveliness token: the running trial is interrupted, a fault of the rig) and robot_sim
        # must reconnect when the link comes back; then the orchestrator runs the trial again
        # from its start, to the end.
        asked = run_trial(study, "C", 2)
        assert wait_until(lambda: watch.moving_in_new_trial(asked, 1.0), 30.0), (procs.dead(), watch.a()[-3:])

        def until_gone(c: Cut) -> None:
            gone = wait_until(
                lambda: first(
                    watch.b("alive"), lambda x: x["t"] > c.down and x["service"] == "robot_sim" and not x["alive"]
                ),
                LEASE_S + 5.0,
            )
            assert gone, "B never noticed robot_sim was gone"
            time.sleep(1.0)  # robot_sim's own lease of the router runs out about as fast

        cut = cut_link(switch, until_gone)
        gone = first(watch.b("alive"), lambda x: x["t"] > cut.down and x["service"] == "robot_sim")
        stop = check_stopped(watch, cut)
        back = wait_until(
            lambda: first(
                watch.b("alive"), lambda x: x["t"] > cut.restored and x["service"] == "robot_sim" and x["alive"]
            ),
            RETRY_MAX_S + 6.0,
        )
        assert back, "robot_sim's liveliness never came back to B"
        resumed = check_resumed(watch, cut, RETRY_MAX_S + 6.0)
        trial = wait_until(lambda: watch.trial(asked), 60.0)
        assert trial and trial["ev"] == "trial" and trial["success"], (trial, procs.dead())
        faults = [x for x in watch.b("fault") if x["t"] > cut.down]
        assert [f["service"] for f in faults] == ["robot_sim"], faults  # the interrupted run, recorded once
        print(
            f"long cut ({cut.restored - cut.down:.1f} s): arm stopped {stop.wall_s * 1000:.0f} ms after the link "
            f"went down ({stop.message_s * 1000:.0f} ms of robot_sim's time); "
            f"B saw robot_sim gone {gone['t'] - cut.down:.1f} s after the cut; after the link came back: robot_sim "
            f"alive in B {back['t'] - cut.restored:.2f} s, "
            + ", ".join(f"{k} {v:.2f} s" for k, v in resumed.items())
            + f"; the interrupted trial ran again and completed (time to grasp {trial['time_to_grasp_s']} s)"
        )
        assert not procs.dead(), procs.dead()
        print(f"wall time {time.monotonic() - t0:.1f} s")
    except BaseException:
        for name, proc in procs.procs.items():
            print(f"--- {name} (exit {proc.popen.poll()}):\n{proc.tail(15)}", file=sys.stderr)
        raise
    finally:
        switch.close()
        procs.close()
