"""The small runtime every node uses: typed publishers and subscriptions, a latest-only
channel, queryables, a liveliness token, and peer liveliness tracking.

Subscriptions decode with the topic's strict typed decoder (``common.codec``); an undecodable
payload is counted (``Node.drops`` per key, ``Node.stats`` per key and reason) and logged at most
once per ``LOG_EVERY_S`` per topic, never raised and never handed to the callback. Once announced,
a node publishes its counters about once a second on ``sc/<rig>/stats/<service>``
(``common.stats``). Callbacks run on zenoh's threads: keep them short, or hand work to a
``Latest`` channel and process it on your own thread.

Every put names its sender (``zenoh.SourceInfo``) and every ``announce`` registers the node's
session under its service name (common.senders), so a subscription can take a topic ``only_from``
the service that owns it: a stranger's samples are counted (``counters["foreign_<topic>"]``) and
dropped before they are decoded. Once ``close`` has
begun, an exception in a handler (a put on a publisher just undeclared) is the normal end of the
service and is not logged.

Publishers of the topics in ``keys.BLOCKING`` (trial events and acknowledgements, grasp events,
participant info, survey answers) use zenoh's ``CongestionControl.BLOCK``: a put waits for room
on a congested link rather than dropping the sample for every subscriber. All others use
``CongestionControl.DROP`` (zenoh's default): a late state or command is worse than a lost one.
Both are reliable (zenoh's default reliability) and at the same priority, so they share one
transmission queue per link: a session's samples keep their order across topics (robot_sim's
grasp events stay before its next state, which ``common.measures.CommandGate`` relies on), and a
blocked put holds the dropping samples queued behind it too (zenoh closes a link that stays full
past its ``wait_before_close``). Blocking topics are rare enough that this costs nothing while
the link keeps up.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Any, Callable, Generic, TypeVar

import msgspec
import zenoh

from common import codec, keys
from common.keys import Topic
from common.messages import Message
from common.runtime import loop_overruns
from common.senders import Senders
from common.session import SessionOptions, open_session
from common.stats import STATS_PERIOD_S, KeyStats, StatsReporter
from common.throttle import Throttle

__all__ = ["Node", "Publisher", "Latest", "AliveSet"]

T = TypeVar("T", bound=Message)
V = TypeVar("V")  # what a Latest keeps: a message, or robot_ros' joint samples


class Publisher:
    """Publishes messages of one topic, filling ``seq`` (1, 2, ...) and, when 0, ``stamp_ns``
    (wall clock) so callers only set what they mean. ``block``: wait on congestion instead of
    dropping the sample (``zenoh.CongestionControl.BLOCK``)."""

    def __init__(self, session: zenoh.Session, key: str, express: bool = False, block: bool = False) -> None:
        # Not express: zenoh's batching does not hold a lone sample back (an idle link sends at once),
        # and samples put together (the arbiter's command and plan) share one frame and one wake-up
        # of each receiver. Measured on the lockstep study: -5 % CPU per simulated second, and no
        # slower UserCommand -> RobotCommand (bench/latency.py p50 0.66-0.98 ms vs 0.88-1.08 ms).
        congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pub = session.declare_publisher(key, express=express, congestion_control=congestion)
        # Every sample names its sender (session zid + entity), so consumers can tell the rig's
        # own services from a stranger on the same keys (common.senders). One object, reused.
        self._source = zenoh.SourceInfo(self._pub.id, 0)
        self.blocking = block
        self._seq = 0
        self._lock = threading.Lock()
        self.key = key

    @property
    def sent(self) -> int:
        """Messages published so far."""
        return self._seq

    def put(self, msg: T) -> T:
        """Publish ``msg`` and return it as sent (with its seq and stamp)."""
        with self._lock:
            self._seq += 1
            stamp = msg.stamp_ns or time.time_ns()
            sent = msgspec.structs.replace(msg, seq=self._seq, stamp_ns=stamp)
            self._pub.put(codec.encode(sent), source_info=self._source)
        return sent

    def wait_matched(self, timeout: float = 5.0) -> bool:
        """Block until some subscriber matches this key (declarations propagate asynchronously),
        or ``timeout`` s pass; return whether one does. For tests and start-up, not hot paths."""
        end = time.monotonic() + timeout
        # zenoh's stub says bool; the property returns a zenoh.MatchingStatus
        while not self._pub.matching_status.matching:  # type: ignore[attr-defined]
            if time.monotonic() >= end:
                return False
            time.sleep(0.005)
        return True

    def undeclare(self) -> None:
        self._pub.undeclare()


class Latest(Generic[V]):
    """A ring of one: keeps only the newest message, so a slow consumer sees the latest
    command rather than a backlog. ``wait`` blocks until a message newer than the last
    ``take`` arrives."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._msg: V | None = None
        self._fresh = False
        self.received_at = 0.0  # time.monotonic() of the newest message

    def offer(self, msg: V) -> None:
        with self._cond:
            self._msg, self._fresh, self.received_at = msg, True, time.monotonic()
            self._cond.notify_all()

    def peek(self) -> V | None:
        """The newest message (fresh or not), without consuming it."""
        with self._cond:
            return self._msg

    def take(self) -> V | None:
        """The newest message if one arrived since the last take, else None."""
        with self._cond:
            if not self._fresh:
                return None
            self._fresh = False
            return self._msg

    def wait(self, timeout: float | None = None) -> V | None:
        """Block until a fresh message arrives (or ``timeout`` s) and take it."""
        with self._cond:
            if not self._fresh:
                self._cond.wait(timeout)
            if not self._fresh:
                return None
            self._fresh = False
            return self._msg


class AliveSet:
    """The services of a rig whose liveliness tokens are present, updated by zenoh."""

    def __init__(self, on_change: Callable[[str, bool], None] | None = None) -> None:
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._on_change = on_change

    def _sample(self, sample: zenoh.Sample) -> None:
        service = keys.service_of(str(sample.key_expr))
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            (self._alive.add if alive else self._alive.discard)(service)
        if self._on_change:
            self._on_change(service, alive)

    def __contains__(self, service: str) -> bool:
        with self._lock:
            return service in self._alive

    def snapshot(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._alive)


class Node:
    """A service's presence on the rig: one zenoh session, one liveliness token (declared by
    ``announce`` once the service is wired, never before its subscribers).

    Use as a context manager; ``close`` undeclares everything and closes the session (a
    session left open can keep a process from exiting). Pass ``session`` to share a session
    opened elsewhere; the node then leaves closing it to the caller.
    """

    def __init__(
        self,
        name: str,
        opts: SessionOptions,
        session: zenoh.Session | None = None,
        stats_period_s: float | None = STATS_PERIOD_S,
    ) -> None:
        self.name = name
        self.rig = opts.rig
        self.log = logging.getLogger(f"sc.{name}")
        self._own_session = session is None
        self.session = open_session(opts) if session is None else session
        self.drops: Counter[str] = Counter()  # undecodable payloads per key
        #: The service's own counters (coalesced commands, rejected trial events, loop overruns...),
        #: by name; published on the node's stats key with the traffic counters (``common.stats``).
        self.counters: Counter[str] = Counter()
        #: Traffic per key: received, sent, rejected by reason, handler latency (``common.stats``).
        self.stats: dict[str, KeyStats] = {}
        self._stats_period_s = stats_period_s  # None: publish no stats (a probe, not a service)
        self._reporter: StatsReporter | None = None
        self._drop_logs: dict[str, Throttle] = {}
        self._entities: list = []
        self._token: zenoh.LivelinessToken | None = None
        self._sender_token: zenoh.LivelinessToken | None = None
        self._senders: Senders | None = None
        self._foreign_logs: dict[str, Throttle] = {}
        self._querier_source: zenoh.SourceInfo | None = None
        self.closing = (
            False  # set by close(): messages still arriving are dropped, and what a handler raises is not a bug
        )

    # --- naming ---
    def key(self, topic: Topic) -> str:
        return keys.key(self.rig, topic)

    def key_stats(self, key: str) -> KeyStats:
        """The traffic counters of ``key`` (made on first use)."""
        stats = self.stats.get(key)
        if stats is None:
            stats = self.stats.setdefault(key, KeyStats(key))
        return stats

    # --- pub/sub ---
    def publisher(self, topic: Topic, block: bool | None = None) -> Publisher:
        """A publisher of ``topic``; ``block`` (default: whether ``topic`` is in
        ``keys.BLOCKING``) makes it wait on congestion instead of dropping samples."""
        pub = Publisher(self.session, self.key(topic), block=topic in keys.BLOCKING if block is None else block)
        self._entities.append(pub)
        self.key_stats(pub.key).count_sent(lambda: pub.sent)
        return pub

    # Handlers take Any: a message's type follows from its topic (keys.TOPIC_TYPES), which a type
    # checker cannot see through the Topic enum.
    def subscribe(self, topic: Topic, callback: Callable[[Any], object], only_from: str | None = None) -> None:
        """Call ``callback`` with each valid message of ``topic``; count and drop the rest.
        ``only_from``: take only samples of that service's registered sessions (common.senders);
        others are counted in ``counters["foreign_<topic>"]`` and dropped undecoded."""
        cls = keys.TOPIC_TYPES[topic]
        key = self.key(topic)
        self.key_stats(key)
        if only_from is None:

            def on_sample(sample: zenoh.Sample) -> None:
                self._deliver(key, sample.payload.to_bytes(), cls, callback)
        else:
            senders = self.senders

            def on_sample(sample: zenoh.Sample) -> None:
                if senders.admits(only_from, sample):
                    self._deliver(key, sample.payload.to_bytes(), cls, callback)
                else:
                    self._foreign(topic, only_from)

        self._entities.append(self.session.declare_subscriber(key, on_sample))

    def subscribe_ordered(
        self,
        handlers: dict[Topic, Callable[[Any], object]],
        only_from: dict[Topic, str] | None = None,
        batch_s: float = 0.0,
    ) -> None:
        """Call each topic's handler with its valid messages in the order they arrived, across
        topics: one subscription to the rig's whole key space, taken by one thread. A publisher's
        samples keep their order on the wire (one transmission queue per link), and so they do
        here: robot_sim's grasp event is handled before its next state, which separate
        subscriptions (each with its own delivery thread) do not promise under load. Keys of
        other topics are skipped undecoded. ``only_from``: per topic, as in ``subscribe``.
        ``batch_s`` > 0: take everything waiting, then sleep that long, so that one wake-up takes
        a batch instead of each sample waking the thread (for a consumer that can take its news
        that much later: the study's orchestrator, which hears every key of the rig)."""
        only_from = only_from or {}
        senders = self.senders if only_from else None
        by_key = {self.key(topic): (keys.TOPIC_TYPES[topic], handler) for topic, handler in handlers.items()}
        for key in by_key:
            self.key_stats(key)
        owners = {self.key(topic): (topic, service) for topic, service in only_from.items()}
        sub = self.session.declare_subscriber(keys.rig_wildcard(self.rig), zenoh.handlers.FifoChannel(1 << 16))
        self._entities.append(sub)

        channel = sub.handler  # taken once: a recv on the subscriber itself would hold it borrowed against undeclare

        def take(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            entry = by_key.get(key)
            if entry is not None:
                owner = owners.get(key)
                if owner is not None and not senders.admits(owner[1], sample):  # type: ignore[union-attr]
                    self._foreign(*owner)
                    return
                self._deliver(key, sample.payload.to_bytes(), *entry)

        def pump() -> None:
            while True:
                try:
                    take(channel.recv())
                    if batch_s > 0.0:  # everything waiting, then let the next samples gather
                        while (sample := channel.try_recv()) is not None:
                            take(sample)
                        time.sleep(batch_s)
                except zenoh.ZError:  # undeclared: the node is closing
                    return

        threading.Thread(target=pump, name=f"{self.name}-ordered", daemon=True).start()

    def latest(self, topic: Topic, only_from: str | None = None) -> Latest:
        """A latest-only channel fed by a subscription to ``topic`` (``only_from``: as in ``subscribe``)."""
        chan: Latest = Latest()
        self.subscribe(topic, chan.offer, only_from=only_from)
        return chan

    def _deliver(self, key: str, payload: bytes, cls: type[T], handler: Callable[[T], object]) -> None:
        """Decode ``payload`` (counted and dropped if it does not) and hand it to ``handler``;
        a bug in one handler must not kill the thread that delivers everyone's messages. Counts
        the sample, its rejection or its handler's duration (``Node.stats``)."""
        if self.closing:  # a backlog still being delivered: its handler's publishers are going away
            return
        stats = self.stats[key]
        stats.received += 1
        msg = self._decode(key, payload, cls)
        if msg is not None:
            t0 = time.perf_counter_ns()
            try:
                handler(msg)
            except zenoh.ZError:
                if not self.closing:
                    self.log.exception("handler for %s failed", key)
            except Exception:
                if not self.closing:  # closing: a put on an undeclared publisher, not a bug
                    self.log.exception("handler for %s failed", key)
            stats.handled(time.perf_counter_ns() - t0)

    @property
    def senders(self) -> Senders:
        """The rig's registered sessions per service (one liveliness subscriber, made on first use)."""
        if self._senders is None:
            self._senders = Senders(self.session, self.rig)
            self._entities.append(self._senders)
        return self._senders

    def _foreign(self, topic: Topic, service: str) -> None:
        name = f"foreign_{topic.name.lower()}"
        self.counters[name] += 1
        if self._foreign_logs.setdefault(name, Throttle()).ready():
            self.log.warning(
                "ignored %s from a session that is not the rig's %s (%d so far)",
                topic.value,
                service,
                self.counters[name],
            )

    def _decode(self, key: str, payload: bytes, cls: type[T]) -> T | None:
        try:
            return codec.decode(payload, cls)
        except codec.DecodeFailure as exc:
            self.drops[key] += 1
            self.key_stats(key).reject(exc.reason)
            if self._drop_logs.setdefault(key, Throttle()).ready():
                self.log.warning(
                    "dropped undecodable payload on %s (%d so far; %s): %.300s", key, self.drops[key], exc.reason, exc
                )
            return None

    # --- queries ---
    def queryable(
        self,
        topic: Topic,
        handler: Callable[[Any], msgspec.Struct | None],
        only_from: str | None = None,
        foreign: Callable[[Any], msgspec.Struct | None] | None = None,
    ) -> None:
        """Answer queries on ``topic``: ``handler`` gets the decoded request (None when the query
        has no payload) and returns the reply message. Undecodable requests are counted and get
        no reply. ``only_from``: requests of other sessions than that service's (common.senders)
        go to ``foreign`` instead (it may answer, e.g. a read-only request, or refuse), or, with
        no ``foreign``, are counted in ``counters["foreign_<topic>"]`` and get no reply."""
        cls = keys.TOPIC_TYPES[topic]
        key = self.key(topic)
        stats = self.key_stats(key)
        replies = [0]
        stats.count_sent(lambda: replies[0])
        senders = self.senders if only_from is not None else None

        def on_query(query: zenoh.Query) -> None:
            stats.received += 1
            admitted = senders is None or senders.admits(only_from, query)  # type: ignore[arg-type]
            if not admitted and foreign is None:
                self._foreign(topic, only_from)  # type: ignore[arg-type]
                return
            request = None
            if query.payload is not None:
                request = self._decode(key, query.payload.to_bytes(), cls)
                if request is None:
                    return
            try:
                reply = handler(request) if admitted else foreign(request)  # type: ignore[misc]
            except Exception:
                self.log.exception("queryable %s failed", key)
                return
            if reply is not None:
                query.reply(key, codec.encode(reply))
                replies[0] += 1

        self._entities.append(self.session.declare_queryable(key, on_query))

    def get(self, topic: Topic, reply_type: type[T], request: Message | None = None, timeout: float = 2.0) -> list[T]:
        """Query ``topic`` and return the valid replies (decoded as ``reply_type``). The query
        names this node's session as its sender, as every put does (common.senders)."""
        key = self.key(topic)
        stats = self.key_stats(key)
        payload = codec.encode(request) if request is not None else None
        out: list[T] = []
        for reply in self.session.get(key, payload=payload, timeout=timeout, source_info=self._query_source(key)):
            if reply.ok is not None:
                stats.received += 1
                msg = self._decode(key, reply.ok.payload.to_bytes(), reply_type)
                if msg is not None:
                    out.append(msg)
        return out

    def _query_source(self, key: str) -> zenoh.SourceInfo:
        """The SourceInfo of this node's queries: an entity of its session (a querier, declared on
        the first query; zenoh has no other way to name one)."""
        if self._querier_source is None:
            querier = self.session.declare_querier(key)
            self._entities.append(querier)
            self._querier_source = zenoh.SourceInfo(querier.id, 0)
        return self._querier_source

    # --- liveliness ---
    def announce(self) -> None:
        """Declare this node's liveliness token: the rig may now count on it. Call it once the
        node's subscribers and queryables are declared (every service does, last thing in its
        wiring): a peer that sees the token then finds them matched, instead of publishing a
        trial event into the 10-30 ms before they are. Idempotent."""
        if self._token is None:
            # The sender registration first: a peer that sees this node alive already knows its session.
            self._sender_token = self.session.liveliness().declare_token(
                keys.sender_key(self.rig, self.name, str(self.session.zid()))
            )
            self._token = self.session.liveliness().declare_token(keys.alive_key(self.rig, self.name))
            if self._stats_period_s is not None and self._reporter is None:
                self._reporter = StatsReporter(
                    self.session, self.rig, self.name, self.stats, self.counters, loop_overruns, self._stats_period_s
                )

    def watch_alive(self, on_change: Callable[[str, bool], None] | None = None) -> AliveSet:
        """Track which services of the rig are alive (history included)."""
        alive = AliveSet(on_change)
        sub = self.session.liveliness().declare_subscriber(keys.alive_prefix(self.rig), alive._sample, history=True)
        self._entities.append(sub)
        return alive

    # --- lifecycle ---
    def close(self) -> None:
        """Stop handling, undeclare subscribers and queryables, then publishers (a handler still
        running must not publish on an undeclared publisher: the shutdown tracebacks of issue
        13), then the token; close the session if this node opened it."""
        self.closing = True
        if self._reporter is not None:  # first: its thread must not put on a closing session
            self._reporter.close()
            self._reporter = None
        is_pub = lambda e: isinstance(e, (Publisher, zenoh.Publisher))  # noqa: E731
        for entity in [e for e in reversed(self._entities) if not is_pub(e)] + [e for e in self._entities if is_pub(e)]:
            try:
                entity.undeclare()
            except Exception:  # already gone with the session
                pass
        self._entities.clear()
        for token in (self._token, self._sender_token):
            if token is not None:
                try:
                    token.undeclare()
                except Exception:
                    pass
        self._token = self._sender_token = None
        if self._own_session and not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> "Node":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
