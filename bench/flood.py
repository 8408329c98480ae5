"""Belief latency while a stranger floods ``input/user_command`` (issue 13: 10,000 UserCommands/s
for 5 s), beside the 20 ms target.

A real-time rig (robot_sim, inference, arbiter as processes); this process stands in for the
rig's input (its node is "input", so its session is the registered one) and sends a
UserCommand every 20 ms, timing each to the Belief that answers it (``user_seq``). First idle,
then while a second process (another zenoh session, like a probing user's) publishes
``--rate`` UserCommands a second for ``--seconds``. Prints p50 / p99 of each phase beside the
target, how many flood commands inference and the arbiter ignored (foreign) or coalesced, and
what the flooder sent.

    .venv/bin/python bench/flood.py [--rate 10000] [--seconds 5]
    .venv/bin/python bench/flood.py --flood-only --rig R --connect tcp/127.0.0.1:PORT   # just the flooder
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.keys import Topic  # noqa: E402
from common.messages import ControlReply, ControlRequest, UserCommand  # noqa: E402
from common.runtime import one_zenoh_thread  # noqa: E402
from common.service import Node  # noqa: E402
from common.session import SessionOptions  # noqa: E402

__all__ = ["flood", "TARGET_P99_MS"]

#: The issue's requirement: belief p99 under 20 ms during the flood.
TARGET_P99_MS = 20.0
#: The own input's period (s): a 50 Hz gamepad.
OWN_PERIOD_S = 0.02


def flood(rig: str, connect: str, rate: float, seconds: float, name: str = "stranger") -> int:
    """Publish ``rate`` UserCommands a second for ``seconds`` from a session of our own (not the
    rig's input); return how many were put. Paced in 1 ms slices, so it stays near ``rate``."""
    opts = SessionOptions(rig=rig, connect=(connect,), listen=("tcp/127.0.0.1:0",))
    with Node(name, opts) as node:
        pub = node.publisher(Topic.USER_COMMAND)
        pub.wait_matched(5.0)
        cmd = UserCommand(twist=(0.0, 0.1, 0.0, 0.0, 0.0, 0.0), active=True, source="flood", stamp_ns=1)
        sent, t0 = 0, time.monotonic()
        while (now := time.monotonic()) - t0 < seconds:
            due = int((now - t0) * rate)
            while sent < due:
                pub.put(cmd)
                sent += 1
            time.sleep(0.001)
    return sent


def _flooder(rig: str, connect: str, rate: float, seconds: float) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            str(Path(__file__).resolve()),
            "--flood-only",
            "--rig",
            rig,
            "--connect",
            connect,
            "--rate",
            str(rate),
            "--seconds",
            str(seconds),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )


def _phase(node: Node, pub, beliefs: dict, seconds: float) -> tuple[np.ndarray, int]:
    """Send own commands every OWN_PERIOD_S for ``seconds``; latencies (ms) of those answered."""
    sent: dict[int, float] = {}
    end = time.monotonic() + seconds
    stamp = time.time_ns()
    while time.monotonic() < end:
        stamp += int(OWN_PERIOD_S * 1e9)
        t0 = time.perf_counter()
        msg = pub.put(UserCommand(twist=(0.05, 0.0, 0.0, 0.0, 0.0, 0.0), active=True, source="bench", stamp_ns=stamp))
        sent[msg.seq] = t0
        time.sleep(OWN_PERIOD_S)
    time.sleep(0.3)
    return np.array([(beliefs[s] - t0) * 1e3 for s, t0 in sent.items() if s in beliefs]), len(sent)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _counters(log: str) -> dict[str, int]:
    m = re.search(r"answered (\d+) user commands \((\d+) coalesced, (\d+) foreign ignored\)", log)
    return dict(zip(("answered", "coalesced", "foreign"), map(int, m.groups()))) if m else {}


def measure(rate: float, seconds: float, rig: str | None = None) -> dict:
    """Belief latencies idle and under a stranger's flood of ``rate`` UserCommands/s for ``seconds``
    on a real-time rig of processes; returns the figures (latencies in ms, CPU per foreign command)."""
    from rig.launcher import RigProcesses

    rig = rig or f"flood{os.getpid()}"
    with RigProcesses(rig=rig, services=("robot_sim", "inference", "arbiter")) as procs:
        opts = SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("input", opts) as node:
            beliefs: dict[int, float] = {}
            node.subscribe(Topic.BELIEF, lambda b: beliefs.setdefault(b.user_seq, time.perf_counter()))
            alive = node.watch_alive()
            node.announce()
            pub = node.publisher(Topic.USER_COMMAND)
            end = time.monotonic() + 30.0
            while not {"robot_sim", "inference", "arbiter"} <= alive.snapshot() and time.monotonic() < end:
                time.sleep(0.05)
            pub.wait_matched(5.0)
            _phase(node, pub, beliefs, 1.0)  # warm up routes and caches
            pids = {s: procs.procs[s].pid for s in ("inference", "arbiter")}
            cpu0 = {s: _cpu_s(pid) for s, pid in pids.items()}
            idle, idle_sent = _phase(node, pub, beliefs, seconds)
            cpu1 = {s: _cpu_s(pid) for s, pid in pids.items()}
            flooder = _flooder(rig, procs.endpoint, rate, seconds + 1.0)
            time.sleep(1.0)  # its session joins and starts
            cpu2 = {s: _cpu_s(pid) for s, pid in pids.items()}
            flooded, flood_sent = _phase(node, pub, beliefs, seconds)
            cpu3 = {s: _cpu_s(pid) for s, pid in pids.items()}
            out, _ = flooder.communicate(timeout=60)
            sent = json.loads(out.strip().splitlines()[-1])["sent"] if out.strip() else 0
            replies = node.get(Topic.ARBITER_CONTROL, ControlReply, ControlRequest(command="get"))
            arbiter = json.loads(replies[0].detail).get("counters", {}) if replies else {}
        procs.stop()
        inference = _counters(procs.tail("inference", 50))
    per_s = sent / (seconds + 1.0)

    def pct(lat: np.ndarray, q: float) -> float:
        return float(np.percentile(lat, q)) if len(lat) else float("nan")

    cpu_us = {}
    for s in pids:
        idle_load, flood_load = (cpu1[s] - cpu0[s]) / seconds, (cpu3[s] - cpu2[s]) / seconds
        cpu_us[s] = ((flood_load - idle_load) / per_s * 1e6 if per_s else float("nan"), idle_load, flood_load)
    return {
        "sent": sent,
        "seconds": seconds,
        "rate": per_s,
        "inference": inference,
        "arbiter": arbiter,
        "phases": {"idle": (idle, idle_sent), "flood": (flooded, flood_sent)},
        "p50": {k: pct(v[0], 50) for k, v in (("idle", (idle,)), ("flood", (flooded,)))},
        "p99": {k: pct(v[0], 99) for k, v in (("idle", (idle,)), ("flood", (flooded,)))},
        "cpu_us": cpu_us,
    }


def run(quick: bool) -> list:
    """The suite's rows (bench/__main__.py): belief p99 under the flood beside the 20 ms target."""
    from bench.table import Row

    f = measure(10_000.0, 2.0 if quick else 5.0)
    inf, arb = f["cpu_us"]["inference"][0], f["cpu_us"]["arbiter"][0]
    return [
        Row(
            "Belief latency during a 10 k/s UserCommand flood, p99",
            f["p99"]["flood"],
            "ms",
            target=TARGET_P99_MS,
            baseline=f"idle p99 {f['p99']['idle']:.2f} ms",
            note=f"{f['sent']} foreign commands at "
            f"{f['rate']:.0f}/s; {inf:.0f} / {arb:.0f} us of CPU each in inference / arbiter",
        )
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=10_000.0, help="flood UserCommands per second (default 10000)")
    ap.add_argument("--seconds", type=float, default=5.0, help="flood length, s (default 5)")
    ap.add_argument("--flood-only", action="store_true", help="only flood --rig at --connect, print the count")
    ap.add_argument("--rig", default=f"flood{os.getpid()}")
    ap.add_argument("--connect", help="with --flood-only: an endpoint of the rig")
    args = ap.parse_args()
    one_zenoh_thread()
    if args.flood_only:
        print(json.dumps({"sent": flood(args.rig, args.connect, args.rate, args.seconds)}), flush=True)
        return 0
    f = measure(args.rate, args.seconds, args.rig)
    sent = f["sent"]
    print(
        f"flood: {sent} foreign UserCommands in {args.seconds + 1:g} s ({f['rate']:.0f}/s); "
        f"own input every {OWN_PERIOD_S * 1e3:.0f} ms"
    )
    print(f"{'phase':<8} {'answered':>10} {'p50 ms':>8} {'p99 ms':>8} {'target p99 ms':>14}")
    for name, (lat, n) in f["phases"].items():
        p50, p99 = f["p50"][name], f["p99"][name]
        print(
            f"{name:<8} {len(lat):>5}/{n:<4} {p50:>8.2f} {p99:>8.2f} {TARGET_P99_MS:>14.0f}"
            f"{'' if p99 < TARGET_P99_MS else '  MISSED'}"
        )
    inference, arbiter = f["inference"], f["arbiter"]
    print(
        f"inference: {inference.get('foreign', '?')} foreign ignored, {inference.get('coalesced', '?')} coalesced; "
        f"arbiter: {arbiter.get('foreign_user_command', 0)} foreign ignored, {arbiter.get('coalesced', 0)} coalesced"
    )
    for s, (extra_us, idle_load, flood_load) in f["cpu_us"].items():
        print(
            f"{s}: CPU {idle_load * 100:.0f} % of a core idle, {flood_load * 100:.0f} % flooded: "
            f"{extra_us:.1f} us per foreign command"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
