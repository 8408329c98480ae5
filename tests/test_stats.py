"""Every announced node publishes its counters on sc/<rig>/stats/<service> (issue 13), over real zenoh."""

from __future__ import annotations

import math
import threading
import time

import msgspec
import pytest

from common import codec, keys, messages as m
from common.keys import Topic
from common.runtime import RateLoop
from tests.conftest import wait_for


def _watch_stats(node, rig: str, history: list | None = None) -> dict[str, m.ServiceStats]:
    latest: dict[str, m.ServiceStats] = {}

    def on_sample(sample) -> None:
        service = keys.stats_service(rig, str(sample.key_expr))
        latest[service] = codec.decode(sample.payload.to_bytes(), m.ServiceStats)
        if history is not None:
            history.append(latest[service])

    node._entities.append(node.session.declare_subscriber(keys.stats_prefix(rig), on_sample))
    return latest


def _topic(stats: m.ServiceStats, topic: Topic) -> m.TopicStats:
    return next(t for t in stats.topics if t.key == topic.value)


def test_a_node_publishes_received_sent_rejected_counters_latency_and_overruns(make_node, rig):
    watcher = make_node("watcher", announce=False)
    history: list[m.ServiceStats] = []
    latest = _watch_stats(watcher, rig, history)
    service = make_node("arbiter", announce=False)
    got: list[m.UserCommand] = []
    service.subscribe(Topic.USER_COMMAND, lambda msg: (got.append(msg), time.sleep(0.002)))
    plans = service.publisher(Topic.ASSIST_PLAN)
    service.counters["coalesced"] += 3
    stop = threading.Event()
    loop = RateLoop(1000.0, stop)
    loop.overruns = 2  # as a loop that fell behind twice would report
    service.announce()
    sender = make_node("sender", announce=False)
    pub = sender.publisher(Topic.USER_COMMAND)
    assert wait_for(lambda: pub.put(m.UserCommand(source="probe")) and got, timeout=5.0)
    key = sender.key(Topic.USER_COMMAND)
    good = msgspec.to_builtins(m.UserCommand())
    bad = [
        b"\xc1garbage",
        msgspec.msgpack.encode({k: v for k, v in good.items() if k != "twist"}),
        msgspec.msgpack.encode(dict(good, twist=[math.nan] * 6)),
        msgspec.msgpack.encode(dict(good, type="Belief")),
    ]
    for payload in bad:
        sender.session.put(key, payload)
    for _ in range(5):
        plans.put(m.AssistPlan())
    before = len(got)
    pub.put(m.UserCommand(source="last"))
    assert wait_for(lambda: len(got) > before)
    expected = {"not_msgpack": 1, "missing_field": 1, "out_of_range": 1, "wrong_tag": 1}
    assert wait_for(
        lambda: "arbiter" in latest and _topic(latest["arbiter"], Topic.USER_COMMAND).rejected == expected, timeout=5.0
    ), latest.get("arbiter")
    stats = latest["arbiter"]
    user = _topic(stats, Topic.USER_COMMAND)
    assert user.received == len(got) + len(bad)
    assert _topic(stats, Topic.ASSIST_PLAN).sent == 5
    assert stats.counters == {"coalesced": 3}
    assert stats.overruns >= 2
    assert stats.service == "arbiter" and stats.seq >= 1 and 0.5 < stats.interval_s < 3.0
    # the handler sleeps 2 ms: the intervals that saw messages say so, the others report 0
    latencies = [_topic(s, Topic.USER_COMMAND).latency_p50_us for s in history if s.service == "arbiter"]
    assert any(lat >= 2000 for lat in latencies), latencies
    assert all(lat == 0 or lat >= 2000 for lat in latencies), latencies
    # nodes that never announce (probes like the watcher) publish none
    assert "watcher" not in latest and "sender" not in latest


def test_rates_are_per_interval(make_node, rig):
    """sent_hz is what was sent in the last interval over its length: it equals the growth of the
    cumulative count between two reports, and falls to 0 once sending stops (a rate since the
    start would not). Counts, not wall-clock rates: no bound that load could break."""
    watcher = make_node("watcher", announce=False)
    history: list[m.ServiceStats] = []
    _watch_stats(watcher, rig, history)
    node = make_node("input")
    pub = node.publisher(Topic.USER_COMMAND)
    stop = threading.Event()

    def send() -> None:
        while not stop.wait(0.01):
            pub.put(m.UserCommand())

    def reports() -> list[tuple[m.ServiceStats, m.TopicStats]]:
        return [
            (s, _topic(s, Topic.USER_COMMAND))
            for s in list(history)
            if s.service == "input" and any(t.key == Topic.USER_COMMAND.value for t in s.topics)
        ]

    t = threading.Thread(target=send, daemon=True)
    t.start()
    try:
        assert wait_for(lambda: sum(ts.sent_hz > 0 for _, ts in reports()) >= 2, timeout=20.0)
    finally:
        stop.set()
        t.join()
    assert wait_for(lambda: (r := reports()) and r[-1][1].sent_hz == 0.0 and r[-1][1].sent > 0, timeout=20.0)
    got = reports()
    for (before, a), (after, b) in zip(got, got[1:]):
        assert after.seq == before.seq + 1  # consecutive reports (none lost on loopback)
        assert b.sent_hz == pytest.approx((b.sent - a.sent) / after.interval_s, rel=1e-9, abs=1e-9)


def test_delivery_counts_each_sample_once(make_node):
    """Each delivered sample is counted once, a broken one as received and rejected, and each
    handled one as a handler duration. (What counting costs is a figure: bench/wire_cost.py.)"""
    node = make_node("inference", announce=False)
    key = node.key(Topic.USER_COMMAND)
    node.key_stats(key)
    payload = codec.encode(m.UserCommand(source="x"))
    handled: list[m.UserCommand] = []
    for _ in range(250):
        node._deliver(key, payload, m.UserCommand, handled.append)
    node._deliver(key, b"\xc1", m.UserCommand, handled.append)
    stats = node.stats[key].snapshot(1.0, f"sc/{node.rig}/")  # a node that never announced reports none itself
    assert len(handled) == 250 and handled[0].source == "x"
    assert stats.received == 251 and sum(stats.rejected.values()) == 1
    assert stats.received_hz == 251.0  # over the 1 s interval given


def test_the_recorder_records_each_services_stats_on_its_own_channel(tmp_path):
    from services.recorder.read import messages
    from services.recorder.recording import Recorder
    from services.recorder.segments import create_segment

    stats = m.ServiceStats(
        seq=3,
        stamp_ns=5_000,
        service="arbiter",
        uptime_s=2.0,
        interval_s=1.0,
        overruns=1,
        counters={"coalesced": 4},
        topics=[m.TopicStats(key="robot/state", received=9, rejected={"wrong_tag": 2})],
    )
    path, n, f = create_segment(tmp_path, "S1")
    rec = Recorder(f, "rec", "S1", n)
    rec.on_sample(keys.stats_key("rec", "arbiter"), codec.encode(stats), time.time_ns())
    rec.on_sample(keys.stats_key("rec", "arbiter"), b"\xc1", time.time_ns())  # a broken one: kept as undecodable
    rec.finish()
    got = [(r.topic, msg) for r, msg in messages([path]) if not r.topic.endswith("_3d")]
    assert ("/stats/arbiter", stats) in got
    assert rec.undecodable == 1


def test_the_secured_router_lets_each_service_put_its_stats_and_no_other():
    from services.router.secure import SERVICES, access_control

    acl = access_control("lab")
    rules = {r["id"]: r for r in acl["rules"]}
    for service in SERVICES:
        rule = rules[f"{service}-stats"]
        assert rule["messages"] == ["put"] and rule["key_exprs"] == [keys.stats_key("lab", service)]
        policy = next(p for p in acl["policies"] if p["id"] == service)
        assert f"{service}-stats" in policy["rules"]
