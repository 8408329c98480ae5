"""Latency from a UserCommand put to the RobotCommand that answers it, across processes,
beside a raw zenoh ping-pong between two processes measured in the same run.

The rig's path: this process (standing in for input) -> arbiter process -> this process
(subscribed to robot/command exactly as robot_sim is). That is two zenoh hops, like the
ping-pong (this process -> pong process -> this process), so the ratio is the rig's own cost.
robot_sim (real time) and inference run too, so the arbiter works with live states and beliefs.

    .venv/bin/python bench/latency.py [--samples 2000]
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.table import Row, number  # noqa: E402
from common.keys import Topic  # noqa: E402
from common.messages import RobotCommand, UserCommand  # noqa: E402
from common.service import Node  # noqa: E402
from common.session import SessionOptions  # noqa: E402
from rig.launcher import RigProcesses, free_port, spawn  # noqa: E402


def measure(node: Node, send: Topic, reply: Topic, samples: int, match) -> np.ndarray:
    """Send ``samples`` UserCommands on ``send``; time each until ``match(msg, seq)`` on ``reply``."""
    got = threading.Event()
    want = {"seq": -1, "t": 0.0}

    def on_reply(msg) -> None:
        if match(msg, want["seq"]):
            want["t"] = time.perf_counter()
            got.set()

    node.subscribe(reply, on_reply)
    pub = node.publisher(send)
    out = []
    for i in range(samples + 50):  # the first 50 warm up routes and caches
        got.clear()
        want["seq"] = pub._seq + 1
        t0 = time.perf_counter()
        pub.put(UserCommand(twist=(0.05, 0.0, 0.0, 0.0, 0.0, 0.0), active=True, source="bench"))
        if got.wait(1.0) and i >= 50:
            out.append(want["t"] - t0)
        time.sleep(0.002)  # one command in flight at a time: measure latency, not queueing
    return np.array(out) * 1e6


def measure_pair(samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(raw zenoh ping-pong, UserCommand -> RobotCommand), microseconds, ``samples`` each, in one
    run of the rig's processes."""
    with RigProcesses(rig=f"bench{free_port()}", services=("robot_sim", "inference", "arbiter")) as procs:
        pong = spawn(
            [
                sys.executable,
                str(Path(__file__).with_name("pong.py")),
                "--rig",
                procs.rig,
                "--connect",
                procs.endpoint,
                "--log-level",
                "WARNING",
            ],
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        try:
            opts = SessionOptions(rig=procs.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
            with Node("input", opts) as node:
                alive = node.watch_alive()
                end = time.monotonic() + 30
                while not {"robot_sim", "inference", "arbiter", "pong"} <= alive.snapshot() and time.monotonic() < end:
                    time.sleep(0.05)
                time.sleep(1.0)
                raw = measure(node, Topic.BENCH_PING, Topic.BENCH_PONG, samples, lambda m, s: m.seq == s)
                rig = measure(
                    node,
                    Topic.USER_COMMAND,
                    Topic.ROBOT_COMMAND,
                    samples,
                    lambda m, s: isinstance(m, RobotCommand) and m.user_seq == s,
                )
        finally:
            pong.send_signal(signal.SIGTERM)
            pong.wait(5)
    if len(raw) == 0 or len(rig) == 0:
        raise RuntimeError(f"no answers: {len(raw)} pongs, {len(rig)} RobotCommands (logs in {procs.log_dir})")
    return raw, rig


#: A RobotCommand later than one robot_sim tick (10 ms at 100 Hz) misses the tick it answers.
TARGET_US = 10_000.0


def run(quick: bool) -> list[Row]:
    """The suite's rows: the rig's p50 and p99 beside the raw round trip of the same run."""
    raw, rig = measure_pair(200 if quick else 1000)
    rows = []
    for q in (50, 99):
        r, z = float(np.percentile(rig, q)), float(np.percentile(raw, q))
        rows.append(
            Row(
                f"UserCommand -> RobotCommand, p{q}",
                r,
                "us",
                target=TARGET_US,
                baseline=f"raw zenoh round trip p{q} {number(z)} us; x{number(r / z)}",
                note=f"input -> arbiter -> robot_sim's key, across processes; n = {len(rig)}",
            )
        )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()
    raw, rig = measure_pair(args.samples)
    for name, v in (("raw zenoh ping-pong (2 hops)", raw), ("UserCommand -> RobotCommand", rig)):
        print(f"{name:30s} n={len(v):5d}  p50 {np.percentile(v, 50):7.0f} us  p99 {np.percentile(v, 99):7.0f} us")
    print(
        f"{'ratio rig / raw':30s}          p50 {np.percentile(rig, 50) / np.percentile(raw, 50):7.2f}     "
        f"p99 {np.percentile(rig, 99) / np.percentile(raw, 99):7.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
