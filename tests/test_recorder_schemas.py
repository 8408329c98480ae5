"""What the recording holds, channel by channel: every topic's messages JSON-encoded under the
msgspec JSON Schema of its type, round-tripping exactly; the holograms as foxglove.SceneUpdate in
Foxglove's JSON encoding; undecodable samples kept raw; liveliness changes."""

from __future__ import annotations

import base64
import json
import time

import msgspec
import pytest
from mcap.reader import make_reader

from common import codec, keys
from common import messages as m
from common.keys import TOPIC_TYPES, Topic
from services.recorder.foxglove3d import SCENE_UPDATE_SCHEMA, is_keyframe
from services.recorder.read import SegmentInfo, decode, message_type, messages, read_segment
from services.recorder.recording import Liveliness, Recorder, Undecodable, channel_of
from services.recorder.segments import create_segment
from tests.samples import samples

RIG = "schemas"


def _record(tmp_path, feed) -> tuple:
    path, n, f = create_segment(tmp_path, "S1")
    rec = Recorder(f, RIG, "S1", n)
    feed(rec)
    rec.finish()
    return path, rec


def test_every_channel_has_its_types_msgspec_schema_and_messages_round_trip(tmp_path):
    sent = {topic: msgspec.structs.replace(msg, seq=7, stamp_ns=123_456_789) for topic, msg in samples().items()}
    t0 = time.time_ns()
    path, rec = _record(
        tmp_path, lambda r: [r.on_sample(keys.key(RIG, t), codec.encode(msg), t0) for t, msg in sent.items()]
    )
    assert rec.undecodable == 0
    # A stock reader opens the finished file and sees one channel per topic.
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        seen = {}
        for schema, channel, message in reader.iter_messages():
            seen[channel.topic] = (schema, channel, message)
    for topic, msg in sent.items():
        schema, channel, message = seen[channel_of(topic)]
        cls = TOPIC_TYPES[topic]
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema" and schema.name == f"sc.{cls.__name__}"
        # (as JSON: the schema's tuple defaults are arrays)
        assert json.loads(schema.data) == json.loads(msgspec.json.encode(msgspec.json.schema(cls)))
        assert msgspec.json.decode(message.data, type=cls) == msg  # exact, floats included
        assert message.publish_time == msg.stamp_ns and message.sequence == msg.seq and message.log_time >= t0
        assert message_type(channel.topic) is cls
    assert summary is not None and len(summary.channels) >= len(sent)
    log_times = [rec.log_time for rec, _ in messages([path]) if not rec.topic.endswith("_3d")]
    assert log_times == sorted(log_times) and len(set(log_times)) == len(log_times)  # strictly increasing


def test_holograms_are_recorded_as_foxglove_scene_updates(tmp_path):
    sphere = m.Hologram(ns="goal", id=0, kind="sphere", pose=m.Pose((0.5, 0.1, 0.8)), scale=(0.2, 0.2, 0.2))
    letter = m.Hologram(ns="instruction", id=0, kind="text", text="B", pose=m.Pose((0.6, 0.0, 1.0)))
    frames = [
        m.HologramScene(condition="goal", items=[sphere, letter], trial_id=1, stamp_ns=5),
        m.HologramScene(condition="goal", items=[m.Hologram(ns="goal", id=0, action="delete")], trial_id=1, stamp_ns=6),
        m.HologramScene(
            condition="goal",
            items=[
                m.Hologram(ns="goal", id=0, action="deleteall"),
                m.Hologram(ns="instruction", id=0, action="deleteall"),
                letter,
            ],
            trial_id=1,
            stamp_ns=7,
        ),  # a keyframe
    ]
    assert [is_keyframe(f.items) for f in frames] == [False, False, True]
    path, _ = _record(
        tmp_path,
        lambda r: [r.on_sample(keys.key(RIG, Topic.HOLOGRAMS), codec.encode(f), time.time_ns()) for f in frames],
    )
    info = SegmentInfo(path)
    updates = [(rec, decode(rec)) for rec in read_segment(path, ["/holograms_3d"], info)]
    encoding, name, data = info.channels["/holograms_3d"]
    assert (encoding, name, json.loads(data)) == ("json", "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA)
    assert [rec.schema_encoding for rec, _ in updates] == ["jsonschema"] * 3
    first, delete, keyframe = (u for _, u in updates)
    assert {e["id"] for e in first["entities"]} == {"goal/0", "instruction/0"} and first["deletions"] == []
    goal = next(e for e in first["entities"] if e["id"] == "goal/0")
    assert goal["spheres"][0]["pose"]["position"] == {"x": 0.5, "y": 0.1, "z": 0.8}
    for key in ("arrows", "cubes", "cylinders", "lines", "triangles", "texts", "models", "metadata"):
        assert isinstance(goal[key], list)
    assert goal["lifetime"] == {"sec": 0, "nsec": 0} and goal["frame_id"] == "base_link"
    assert [(d["type"], d["id"]) for d in delete["deletions"]] == [(0, "goal/0")]  # MATCHING_ID as its number
    assert keyframe["deletions"][0]["type"] == 1 and [e["id"] for e in keyframe["entities"]] == ["instruction/0"]
    assert keyframe["entities"][0]["texts"][0]["text"] == "B"


def test_scene_and_arm_are_drawn_too(tmp_path):
    scene = samples()[Topic.SCENE]
    state = samples()[Topic.ROBOT_STATE]
    t = time.time_ns()

    def feed(r: Recorder) -> None:
        r.on_scene(scene, t)
        for i in range(5):  # within 0.1 s of log time: the arm is drawn once
            r.on_sample(keys.key(RIG, Topic.ROBOT_STATE), codec.encode(state), t + i * 1_000_000)

    path, rec = _record(tmp_path, feed)
    assert rec.counts["/robot/state"] == 5 and rec.counts["/arm_3d"] == 1 and rec.counts["/scene"] == 1
    scene_3d = [u for _, u in messages([path], ["/scene_3d"])]
    assert {e["id"] for e in scene_3d[0]["entities"]} == {"table"} | {f"object/{o.id}" for o in scene.objects}
    recorded_scene = [s for _, s in messages([path], ["/scene"])]
    assert recorded_scene == [scene]


def test_undecodable_samples_and_liveliness_are_recorded(tmp_path):
    bad_state = codec.encode(m.UserCommand())  # a UserCommand on the robot state's key

    def feed(r: Recorder) -> None:
        r.on_liveliness("robot_sim", True, time.time_ns())
        assert r.on_sample(keys.key(RIG, Topic.ROBOT_STATE), bad_state, time.time_ns()) is False
        r.on_sample(f"sc/{RIG}/someone/else", b"\x01\x02", time.time_ns())
        r.on_liveliness("robot_sim", False, time.time_ns())

    path, rec = _record(tmp_path, feed)
    assert rec.undecodable == 2
    got = [(r.topic, msg) for r, msg in messages([path])]
    alive = [msg for topic, msg in got if topic == "/alive"]
    assert alive == [
        Liveliness(service="robot_sim", alive=True, key=f"sc/{RIG}/alive/robot_sim"),
        Liveliness(service="robot_sim", alive=False, key=f"sc/{RIG}/alive/robot_sim"),
    ]
    bad = [msg for topic, msg in got if topic == "/_undecodable"]
    assert all(isinstance(b, Undecodable) for b in bad)
    assert [b.key for b in bad] == [keys.key(RIG, Topic.ROBOT_STATE), f"sc/{RIG}/someone/else"]
    assert base64.b64decode(bad[0].payload_b64) == bad_state and "UserCommand" in bad[0].error
    assert "no message type" in bad[1].error
    assert "/robot/state" not in {topic for topic, _ in got}  # never passed off as a state


@pytest.mark.parametrize("kind", ["trial_start", "trial_end", "skip", "round_start", "round_end"])
def test_every_trial_event_asks_for_a_flush(tmp_path, kind):
    path, n, f = create_segment(tmp_path, "S1")
    rec = Recorder(f, RIG, "S1", n)
    assert rec.on_sample(keys.key(RIG, Topic.TRIAL_EVENT), codec.encode(m.TrialEvent(kind=kind)), time.time_ns())
    assert not rec.on_sample(keys.key(RIG, Topic.ROBOT_STATE), codec.encode(m.RobotState()), time.time_ns())
    rec.finish()
