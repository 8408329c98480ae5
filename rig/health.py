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
import threading
import time

from common import codec, keys
from common.messages import ServiceStats
from common.service import Node
from common.session import SessionOptions

__all__ = ["collect", "format_health", "missing", "main", "EXPECTED"]

#: The services a rig cannot run without (the default of ``--expect``).
EXPECTED = ("robot_sim", "inference", "arbiter", "input")


def collect(opts: SessionOptions, listen_s: float) -> tuple[dict[str, ServiceStats], frozenset[str]]:
    """The newest ServiceStats of each service heard within ``listen_s`` s, and who is alive."""
    latest: dict[str, ServiceStats] = {}
    lock = threading.Lock()
    with Node("health", opts, stats_period_s=None) as node:
        def on_sample(sample) -> None:
            service = keys.stats_service(opts.rig, str(sample.key_expr))
            try:
                stats = codec.decode(sample.payload.to_bytes(), ServiceStats)
            except codec.DecodeFailure:
                return  # a broken stats payload: the service shows as sending none
            if service is not None and stats.service == service:
                with lock:
                    latest[service] = stats

        node._entities.append(node.session.declare_subscriber(keys.stats_prefix(opts.rig), on_sample))
        alive = node.watch_alive()
        time.sleep(listen_s)
        with lock:
            return dict(latest), alive.snapshot()


def _row(service: str, stats: ServiceStats | None, alive: bool) -> list[str]:
    if stats is None:
        return [service, "yes" if alive else "NO", "-", "-", "-", "-", "-", "-", "-"]
    rejected: dict[str, int] = {}
    for t in stats.topics:
        for reason, n in t.rejected.items():
            rejected[reason] = rejected.get(reason, 0) + n
    total = sum(rejected.values())
    why = f"{total} (" + ", ".join(f"{r} {n}" for r, n in sorted(rejected.items())) + ")" if total else "0"
    p50 = max((t.latency_p50_us for t in stats.topics), default=0.0)
    p99 = max((t.latency_p99_us for t in stats.topics), default=0.0)
    return [service, "yes" if alive else "NO", f"{sum(t.received_hz for t in stats.topics):.0f}",
            f"{sum(t.sent_hz for t in stats.topics):.0f}", why, str(stats.counters.get("coalesced", 0)),
            str(stats.overruns), f"{p50 / 1e3:.2f}", f"{p99 / 1e3:.2f}"]


HEADER = ["service", "alive", "in/s", "out/s", "rejected", "coalesced", "overruns", "p50 ms", "p99 ms"]


def format_health(latest: dict[str, ServiceStats], alive: frozenset[str], expect: tuple[str, ...] = EXPECTED) -> str:
    """The table: one row per expected, alive or reporting service."""
    services = sorted(set(expect) | set(alive) | set(latest))
    rows = [HEADER] + [_row(s, latest.get(s), s in alive) for s in services]
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    return "\n".join("  ".join(cell.ljust(w) if i in (0, 4) else cell.rjust(w) for i, (cell, w) in
                               enumerate(zip(row, widths))).rstrip() for row in rows)


def missing(latest: dict[str, ServiceStats], alive: frozenset[str], expect: tuple[str, ...] = EXPECTED) -> list[str]:
    """Expected services that are not alive or sent no stats."""
    return [s for s in expect if s not in alive or s not in latest]


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=3.0, metavar="S",
                        help="seconds to listen for stats (default 3; services publish about once a second)")
    parser.add_argument("--expect", default=",".join(EXPECTED),
                        help=f"services that must be there, comma-separated (default {','.join(EXPECTED)})")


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
