"""A service's counters, kept where messages cross zenoh and published on its stats key.

``Node`` (common/service.py) keeps one ``KeyStats`` per key it subscribes to, publishes on,
queries or answers: samples received (valid or not), sent, rejected by reason
(``common.codec.REASONS``), and how long the handler took. ``StatsReporter`` publishes them
about once a second (``STATS_PERIOD_S``) as a ``ServiceStats`` on ``sc/<rig>/stats/<service>``,
with ``Node.counters`` (the service's own: coalesced commands, rejected trial events, ...) and
the fixed-rate loops' overruns, so every service reports the same table with no code of its own;
``python -m rig health`` prints it for the whole rig.

Cheap at the study's rates: a received sample costs one integer increment and two
``perf_counter_ns`` calls (~0.2 us, ``tests/test_stats.py``); the handler latencies of an
interval go into a fixed ring of ``LATENCY_RING`` samples (the newest ones when more arrive),
sorted once per interval for the percentiles.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Callable

import zenoh

from common import codec, keys
from common.messages import MAX_ENTRIES, ServiceStats, TopicStats

__all__ = ["KeyStats", "StatsReporter", "STATS_PERIOD_S", "LATENCY_RING"]

#: How often a service publishes its stats (s).
STATS_PERIOD_S = 1.0
#: A counter shown past this (the wire's Count bound, int64) is shown at it: a count is never worth a crash.
COUNT_MAX = 2**63 - 1
#: Handler durations kept per key and interval for the percentiles (the newest ones).
LATENCY_RING = 2048

log = logging.getLogger("sc.stats")


class KeyStats:
    """The traffic of one key at one node. ``received``/``handled`` are bumped by the delivering
    thread (one per subscription, so no lock); ``reject`` takes a lock (rare, and exact counts
    of rejections are what the fuzz test checks)."""

    __slots__ = ("key", "received", "rejected", "_lat", "_n", "_lock", "_sent_fns", "_last_received", "_last_sent")

    def __init__(self, key: str) -> None:
        self.key = key
        self.received = 0
        self.rejected: Counter[str] = Counter()
        self._lat = [0] * LATENCY_RING
        self._n = 0  # handler calls this interval
        self._lock = threading.Lock()
        self._sent_fns: list[Callable[[], int]] = []
        self._last_received = 0
        self._last_sent = 0

    def reject(self, reason: str) -> None:
        with self._lock:
            self.rejected[reason] += 1

    def handled(self, duration_ns: int) -> None:
        self._lat[self._n % LATENCY_RING] = duration_ns
        self._n += 1

    def count_sent(self, sent: Callable[[], int]) -> None:
        """Add a source of this key's sent count (a publisher's sequence number)."""
        self._sent_fns.append(sent)

    @property
    def sent(self) -> int:
        return sum(fn() for fn in self._sent_fns)

    def snapshot(self, interval_s: float, relative_to: str) -> TopicStats:
        """This key's TopicStats for the interval just ended (rates, latencies), and start the next."""
        n, self._n = self._n, 0
        durations = sorted(self._lat[: min(n, LATENCY_RING)])
        received, sent = self.received, self.sent
        with self._lock:
            rejected = dict(self.rejected)
        rate = (lambda now, last: max(0, now - last) / interval_s) if interval_s > 0 else (lambda now, last: 0.0)
        stats = TopicStats(
            key=self.key[len(relative_to) :][-64:],
            received=received,
            sent=sent,
            rejected=rejected,
            received_hz=rate(received, self._last_received),
            sent_hz=rate(sent, self._last_sent),
            latency_p50_us=_percentile(durations, 0.50),
            latency_p99_us=_percentile(durations, 0.99),
            latency_max_us=durations[-1] / 1e3 if durations else 0.0,
        )
        self._last_received, self._last_sent = received, sent
        return stats


def _percentile(sorted_ns: list[int], q: float) -> float:
    """The q-quantile (nearest rank) of ``sorted_ns``, in us; 0 for none."""
    if not sorted_ns:
        return 0.0
    return sorted_ns[min(len(sorted_ns) - 1, int(q * len(sorted_ns)))] / 1e3


class StatsReporter:
    """Publishes ``node``'s ServiceStats every ``period_s`` on its own thread until ``stop``.

    ``book``: the node's KeyStats by key; ``counters``: ``Node.counters``; ``overruns``: a
    callable giving the loop overruns so far. A put that fails because the session is closing
    ends the thread quietly (no shutdown tracebacks)."""

    def __init__(
        self,
        session: zenoh.Session,
        rig: str,
        service: str,
        book: dict[str, KeyStats],
        counters: Counter[str],
        overruns: Callable[[], int],
        period_s: float = STATS_PERIOD_S,
    ) -> None:
        if not 0.0 < period_s <= 3600.0:
            raise ValueError(f"stats period: {period_s} is outside (0, 3600]")
        self.service, self.book, self.counters, self.overruns = service, book, counters, overruns
        self.period_s = period_s
        self.key = keys.stats_key(rig, service)
        self._prefix = keys.rig_wildcard(rig)[:-2]  # "sc/<rig>/": keys are reported below it
        self._pub = session.declare_publisher(self.key, express=True)
        self._seq = 0
        self._started = time.monotonic()
        self._last = self._started
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{service}-stats", daemon=True)
        self._thread.start()

    def snapshot(self) -> ServiceStats:
        """The stats of the interval since the last snapshot (as published)."""
        now = time.monotonic()
        interval, self._last = now - self._last, now
        topics = [self.book[k].snapshot(interval, self._prefix) for k in sorted(self.book)[:MAX_ENTRIES]]
        counters = dict(sorted(self.counters.items())[:MAX_ENTRIES])
        self._seq += 1
        return ServiceStats(
            seq=self._seq,
            stamp_ns=time.time_ns(),
            service=self.service,
            uptime_s=now - self._started,
            interval_s=interval,
            topics=topics,
            counters={k[:64]: min(max(0, int(v)), COUNT_MAX) for k, v in counters.items()},
            overruns=self.overruns(),
        )

    def publish(self) -> ServiceStats:
        stats = self.snapshot()
        self._pub.put(codec.encode(stats))
        return stats

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.publish()
            except zenoh.ZError:  # the session is closing
                return
            except Exception:  # noqa: BLE001 - stats must never take a service down
                log.exception("publishing %s failed", self.key)

    def close(self) -> None:
        """Stop the thread (waiting for a put under way) and undeclare the publisher."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        try:
            self._pub.undeclare()
        except Exception:  # noqa: BLE001 - already gone with the session
            pass
