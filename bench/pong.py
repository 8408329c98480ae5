"""The echo half of bench/latency.py's raw zenoh ping-pong: republishes every ping as a pong.
Run by the benchmark itself; ends on SIGTERM."""

from __future__ import annotations

import sys

from common.keys import Topic
from common.runtime import service_main
from common.service import Node


def run(_args, opts, stop) -> None:
    with Node("pong", opts) as node:
        # Raw: forward the payload untouched, without decoding, like zenoh's own z_pong.
        pong = node.session.declare_publisher(node.key(Topic.BENCH_PONG), express=True)
        sub = node.session.declare_subscriber(node.key(Topic.BENCH_PING), lambda s: pong.put(s.payload))
        node.announce()
        stop.wait()
        sub.undeclare()
        pong.undeclare()


if __name__ == "__main__":
    sys.exit(service_main("pong", "zenoh echo for bench/latency.py", None, run))
