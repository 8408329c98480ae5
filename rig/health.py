"""python -m rig health: listen to a rig's stats keys for a few seconds and print one table.

Every service publishes its counters about once a second on ``sc/<rig>/stats/<service>``
(``common/stats.py``). This joins the rig as a probe (no liveliness token, no stats of its own),
takes the newest ServiceStats of each service and its liveliness, and prints per service:
alive, received and sent per second (all keys), rejected payloads (by reason), coalesced
inputs (``Node.counters['coalesced']``), loop overruns, and the handler latency p50/p99 (the
slowest key's). Exit status 1 when an expected service (``--expect``) is not alive or sent no
stats within ``--seconds`` s, else 0.
"""

from __future__ import annotations

import argparse
import sys
import time

from common.health_table import EXPECTED, StatsBoard, format_health, missing
from common.messages import ServiceStats
from common.service import Node
from common.session import SessionOptions

__all__ = ["collect", "format_health", "missing", "main", "EXPECTED"]


def collect(opts: SessionOptions, listen_s: float) -> tuple[dict[str, ServiceStats], frozenset[str]]:
    """The newest ServiceStats of each service heard within ``listen_s`` s, and who is alive."""
    with Node("health", opts, stats_period_s=None) as node:
        board = StatsBoard(node.session, opts.rig)
        node._entities.append(board)
        alive = node.watch_alive()
        time.sleep(listen_s)
        return board.latest(), alive.snapshot()


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--seconds",
        type=float,
        default=3.0,
        metavar="S",
        help="seconds to listen for stats (default 3; services publish about once a second)",
    )
    parser.add_argument(
        "--expect",
        default=",".join(EXPECTED),
        help=f"services that must be there, comma-separated (default {','.join(EXPECTED)})",
    )


def main(args: argparse.Namespace, opts: SessionOptions) -> int:
    if not 0.0 < args.seconds <= 600.0:
        print(f"python -m rig health: error: --seconds {args.seconds} is outside (0, 600]", file=sys.stderr)
        return 2
    expect = tuple(s.strip() for s in args.expect.split(",") if s.strip())
    latest, alive = collect(opts, args.seconds)
    print(format_health(latest, alive, expect))
    gone = missing(latest, alive, expect)
    if gone:
        print(f"missing: {', '.join(gone)} (not alive, or no stats within {args.seconds:g} s)", file=sys.stderr)
        return 1
    return 0
