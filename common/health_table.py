"""The rig's health table: one row per service (alive, traffic rates, rejections, coalesced inputs,
overruns, handler latency), from the newest ``ServiceStats`` of each service and the liveliness
tokens. ``python -m rig health`` prints it (rig/health.py); the experimenter's console on the viz
bridge shows it live (services/viz_bridge/console.py). ``StatsBoard`` keeps the newest stats of
each service of a rig from its stats keys; the rest is pure formatting.
"""

from __future__ import annotations

import threading

import zenoh

from common import codec, keys
from common.messages import ServiceStats

__all__ = ["EXPECTED", "HEADER", "row", "rows", "format_health", "missing", "StatsBoard"]

#: The services a rig cannot run without (the default of ``rig health --expect``).
EXPECTED = ("robot_sim", "inference", "arbiter", "input")
HEADER = ["service", "alive", "in/s", "out/s", "rejected", "coalesced", "overruns", "p50 ms", "p99 ms"]


def row(service: str, stats: ServiceStats | None, alive: bool) -> list[str]:
    """One service's cells, in ``HEADER``'s order ("-" where it sent no stats)."""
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
    return [
        service,
        "yes" if alive else "NO",
        f"{sum(t.received_hz for t in stats.topics):.0f}",
        f"{sum(t.sent_hz for t in stats.topics):.0f}",
        why,
        str(stats.counters.get("coalesced", 0)),
        str(stats.overruns),
        f"{p50 / 1e3:.2f}",
        f"{p99 / 1e3:.2f}",
    ]


def rows(latest: dict[str, ServiceStats], alive: frozenset[str], expect: tuple[str, ...] = EXPECTED) -> list[list[str]]:
    """The table's rows (no header): one per expected, alive or reporting service, by name."""
    services = sorted(set(expect) | set(alive) | set(latest))
    return [row(s, latest.get(s), s in alive) for s in services]


def format_health(latest: dict[str, ServiceStats], alive: frozenset[str], expect: tuple[str, ...] = EXPECTED) -> str:
    """The table as text, columns aligned."""
    table = [HEADER] + rows(latest, alive, expect)
    widths = [max(len(r[i]) for r in table) for i in range(len(HEADER))]
    return "\n".join(
        "  ".join(
            cell.ljust(w) if i in (0, 4) else cell.rjust(w) for i, (cell, w) in enumerate(zip(r, widths))
        ).rstrip()
        for r in table
    )


def missing(latest: dict[str, ServiceStats], alive: frozenset[str], expect: tuple[str, ...] = EXPECTED) -> list[str]:
    """Expected services that are not alive or sent no stats."""
    return [s for s in expect if s not in alive or s not in latest]


class StatsBoard:
    """The newest ServiceStats of each service of ``rig``, from a subscriber to its stats keys.
    A payload that does not decode, or names another service than its key, is counted in
    ``rejected`` and leaves the service's row as it was."""

    def __init__(self, session: zenoh.Session, rig: str) -> None:
        self.rig = rig
        self.rejected = 0
        self._lock = threading.Lock()
        self._latest: dict[str, ServiceStats] = {}
        self._sub = session.declare_subscriber(keys.stats_prefix(rig), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        service = keys.stats_service(self.rig, str(sample.key_expr))
        try:
            stats = codec.decode(sample.payload.to_bytes(), ServiceStats)
        except codec.DecodeFailure:
            self.rejected += 1
            return
        if service is None or stats.service != service:
            self.rejected += 1
            return
        with self._lock:
            self._latest[service] = stats

    def latest(self) -> dict[str, ServiceStats]:
        with self._lock:
            return dict(self._latest)

    def undeclare(self) -> None:
        self._sub.undeclare()
