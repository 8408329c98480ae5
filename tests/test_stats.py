"""Every announced node publishes its counters on sc/<rig>/stats/<service> (issue 13), over real zenoh."""

from __future__ import annotations

import math
import threading
import time

import msgspec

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
    bad = [b"\xc1garbage", msgspec.msgpack.encode({k: v for k, v in good.items() if k != "twist"}),
           msgspec.msgpack.encode(dict(good, twist=[math.nan] * 6)), msgspec.msgpack.encode(dict(good, type="Belief"))]
    for payload in bad:
        sender.session.put(key, payload)
    for _ in range(5):
        plans.put(m.AssistPlan())
    before = len(got)
    pub.put(m.UserCommand(source="last"))
    assert wait_for(lambda: len(got) > before)
    expected = {"not_msgpack": 1, "missing_field": 1, "out_of_range": 1, "wrong_tag": 1}
    assert wait_for(lambda: "arbiter" in latest and _topic(latest["arbiter"], Topic.USER_COMMAND).rejected == expected,
                    timeout=5.0), latest.get("arbiter")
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
    watcher = make_node("watcher", announce=False)
    latest = _watch_stats(watcher, rig)
    node = make_node("input")
    pub = node.publisher(Topic.USER_COMMAND)
    stop = threading.Event()

    def send() -> None:
        while not stop.wait(0.01):
            pub.put(m.UserCommand())

    t = threading.Thread(target=send, daemon=True)
    t.start()
    try:
        assert wait_for(lambda: "input" in latest and latest["input"].seq >= 3, timeout=6.0)
        rate = _topic(latest["input"], Topic.USER_COMMAND).sent_hz
    finally:
        stop.set()
        t.join()
    assert 40.0 < rate < 110.0  # about 100/s (sleep granularity and load make it less)


def test_counting_costs_little(make_node, capsys):
    """What a received sample costs beyond decoding and the handler (printed with -s)."""
    node = make_node("inference", announce=False)
    key = node.key(Topic.USER_COMMAND)
    node.key_stats(key)
    payload = codec.encode(m.UserCommand(source="x"))

    def cpu_us(fn, n=5000) -> float:
        best = math.inf
        for _ in range(5):
            t0 = time.process_time()
            for _ in range(n):
                fn()
            best = min(best, (time.process_time() - t0) / n * 1e6)
        return best

    bare = cpu_us(lambda: (lambda msg: None)(codec.decode(payload, m.UserCommand)))
    counted = cpu_us(lambda: node._deliver(key, payload, m.UserCommand, lambda msg: None))
    with capsys.disabled():
        print(f"\ndecode+handler {bare:.2f} us, with counting {counted:.2f} us (+{counted - bare:.2f} us)")
    assert counted - bare < 2.0
    assert node.stats[key].received == 25000


def test_the_recorder_records_each_services_stats_on_its_own_channel(tmp_path):
    from services.recorder.read import messages
    from services.recorder.recording import Recorder
    from services.recorder.segments import create_segment

    stats = m.ServiceStats(seq=3, stamp_ns=5_000, service="arbiter", uptime_s=2.0, interval_s=1.0, overruns=1,
                           counters={"coalesced": 4},
                           topics=[m.TopicStats(key="robot/state", received=9, rejected={"wrong_tag": 2})])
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
