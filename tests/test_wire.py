"""Every message crosses zenoh through its typed decoder; bad payloads are counted and dropped."""

from __future__ import annotations

import time

import math
import threading

import msgspec
import pytest

from common import codec, messages as m
from common.keys import TOPIC_TYPES, Topic
from tests.conftest import wait_for
from tests.samples import samples

SAMPLES = samples()


def test_every_topic_has_a_sample():
    assert set(SAMPLES) == set(Topic)
    assert {type(v) for v in SAMPLES.values()} == set(TOPIC_TYPES.values())


@pytest.mark.parametrize("topic", list(Topic), ids=lambda t: t.name)
def test_message_round_trips_over_zenoh(make_node, topic):
    sender, receiver = make_node("sender"), make_node("receiver")
    got: list[m.Message] = []
    receiver.subscribe(topic, got.append)
    pub = sender.publisher(topic)
    sent = []
    # Publish until the subscription is matched (declaration propagates asynchronously).
    assert wait_for(lambda: sent.append(pub.put(SAMPLES[topic])) or got, timeout=5.0)
    assert got[0] in sent  # the first ones may have been sent before the match
    assert got[0].seq >= 1 and got[0].stamp_ns > 0
    assert receiver.drops[receiver.key(topic)] == 0


def _bad_payloads() -> dict[str, bytes]:
    good = msgspec.to_builtins(SAMPLES[Topic.USER_COMMAND])
    wrong_type = dict(good, active="yes")
    nan = dict(good, twist=[math.nan, 0, 0, 0, 0, 0])
    inf = dict(good, twist=[0, 0, 0, 0, math.inf, 0])
    wrong_tag = dict(good, type="RobotCommand")
    return {
        "garbage": b"\xc1\x00not msgpack",
        "wrong_type_field": msgspec.msgpack.encode(wrong_type),
        "nan_where_finite": msgspec.msgpack.encode(nan),
        "inf_where_finite": msgspec.msgpack.encode(inf),
        "wrong_message_type": msgspec.msgpack.encode(wrong_tag),
    }


@pytest.mark.parametrize("kind", list(_bad_payloads()))
def test_bad_payload_is_counted_and_dropped_and_next_valid_arrives(make_node, kind):
    sender, receiver = make_node("sender"), make_node("receiver")
    got: list[m.UserCommand] = []
    receiver.subscribe(Topic.USER_COMMAND, got.append)
    key = sender.key(Topic.USER_COMMAND)
    pub = sender.publisher(Topic.USER_COMMAND)
    assert wait_for(lambda: pub.put(m.UserCommand(source="probe")) and got, timeout=5.0)
    before = len(got)
    sender.session.put(key, _bad_payloads()[kind])
    valid = pub.put(m.UserCommand(source="after", active=True))
    assert wait_for(lambda: any(g.source == "after" for g in got[before:]))
    assert wait_for(lambda: receiver.drops[key] == 1)
    # Nothing half-valid reached the callback: after the probes, only the valid message.
    assert [g.seq for g in got[before:] if g.source != "probe"] == [valid.seq]


def test_decoder_error_names_the_field():
    bad = _bad_payloads()["nan_where_finite"]
    with pytest.raises(codec.DecodeFailure, match=r"\$\.twist\[0\]"):
        codec.decode(bad, m.UserCommand)


def test_handler_exception_does_not_stop_delivery(make_node):
    sender, receiver = make_node("sender"), make_node("receiver")
    got = []

    def flaky(msg):
        got.append(msg)
        if len(got) == 1:
            raise RuntimeError("bug in a handler")

    receiver.subscribe(Topic.TRIAL_EVENT, flaky)
    pub = sender.publisher(Topic.TRIAL_EVENT)
    assert wait_for(lambda: pub.put(m.TrialEvent(kind="round_start")) and len(got) >= 2)


def test_liveliness_appears_and_disappears(make_node, rig, endpoint):
    from common.service import Node
    from common.session import SessionOptions

    watcher = make_node("watcher")
    changes: list[tuple[str, bool]] = []
    alive = watcher.watch_alive(lambda s, up: changes.append((s, up)))
    node = Node("inference", SessionOptions(rig=rig, connect=(endpoint,)))
    try:
        time.sleep(0.3)
        assert "inference" not in alive  # a node is not alive before it announces (its wiring is done)
        node.announce()
        node.announce()  # idempotent
        assert wait_for(lambda: "inference" in alive)
    finally:
        node.close()
    assert wait_for(lambda: "inference" not in alive)
    assert ("inference", True) in changes and changes[-1] == ("inference", False)


def test_scene_is_served_to_late_joiners(make_node):
    from common.scene import fetch_scene, load_scene, serve_scene

    server = make_node("robot_sim")
    scene = load_scene()
    serve_scene(server, scene)
    late = make_node("headset")
    assert wait_for(lambda: fetch_scene(late, timeout=0.5) == scene, timeout=5.0)


def test_latest_channel_keeps_only_the_newest():
    from common.service import Latest

    chan: Latest = Latest()
    for i in range(1, 6):
        chan.offer(m.UserCommand(seq=i))
    assert chan.take().seq == 5
    assert chan.take() is None
    assert chan.peek().seq == 5
    t = threading.Timer(0.05, chan.offer, args=(m.UserCommand(seq=6),))
    t.start()
    assert chan.wait(2.0).seq == 6
    t.join()


def test_publisher_waits_until_a_subscriber_matches(make_node):
    sender, receiver = make_node("sender"), make_node("receiver")
    pub = sender.publisher(Topic.GRASP_EVENT)
    assert not pub.wait_matched(timeout=0.2)  # nobody subscribes yet
    got = []
    receiver.subscribe(Topic.GRASP_EVENT, got.append)
    assert pub.wait_matched(timeout=5.0)
    pub.put(m.GraspEvent(outcome="release", object="A"))
    assert wait_for(lambda: got)
