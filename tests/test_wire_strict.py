"""Strict wire decoding (issue 13): every field, the tag and the schema version required on the
wire, every list, dict and string bounded, each rejection with a reason; and what it costs."""

from __future__ import annotations

import math

import msgspec
import pytest

from common import codec, messages as m
from common.keys import TOPIC_TYPES, Topic
from tests.samples import samples

SAMPLES = samples()
USER = msgspec.to_builtins(SAMPLES[Topic.USER_COMMAND])


def _without(data: dict, field: str) -> dict:
    return {k: v for k, v in data.items() if k != field}


def _reason(payload: bytes, cls: type) -> str:
    with pytest.raises(codec.DecodeFailure) as info:
        codec.decode(payload, cls)
    return info.value.reason


@pytest.mark.parametrize(
    "cls", sorted({*TOPIC_TYPES.values(), m.ServiceStats}, key=lambda c: c.__name__), ids=lambda c: c.__name__
)
def test_every_field_of_every_message_is_required_on_the_wire(cls):
    sample = next((s for s in SAMPLES.values() if type(s) is cls), None) or m.ServiceStats(service="arbiter")
    data = msgspec.to_builtins(sample)
    assert codec.decode(msgspec.msgpack.encode(data), cls) == sample
    for field in cls.__struct_fields__:
        with pytest.raises(codec.DecodeFailure, match=f"`{field}`") as info:
            codec.decode(msgspec.msgpack.encode(_without(data, field)), cls)
        assert info.value.reason == ("wrong_schema" if field == "schema" else "missing_field")


def test_a_missing_field_inside_a_nested_struct_is_rejected():
    state = msgspec.to_builtins(SAMPLES[Topic.ROBOT_STATE])
    state["gripper_pose"] = [state["gripper_pose"][0]]  # a Pose without its orientation
    assert _reason(msgspec.msgpack.encode(state), m.RobotState) == "missing_field"
    scene = msgspec.to_builtins(SAMPLES[Topic.HOLOGRAMS])
    del scene["items"][0]["rgba"]
    with pytest.raises(codec.DecodeFailure, match=r"rgba"):
        codec.decode(msgspec.msgpack.encode(scene), m.HologramScene)


def test_the_python_constructors_keep_their_defaults():
    assert m.UserCommand().twist == m.ZERO_TWIST and m.Pose((1.0, 2.0, 3.0)).orientation == (0.0, 0.0, 0.0, 1.0)
    # what a publisher sends always carries every field, so it decodes
    assert codec.decode(codec.encode(m.UserCommand()), m.UserCommand) == m.UserCommand()


def test_the_tag_is_required_and_must_name_the_topics_type():
    assert _reason(msgspec.msgpack.encode(_without(USER, "type")), m.UserCommand) == "wrong_tag"
    assert _reason(msgspec.msgpack.encode(dict(USER, type="RobotCommand")), m.UserCommand) == "wrong_tag"
    # the probe: a 13-byte untagged trial event
    assert _reason(msgspec.msgpack.encode({"kind": "round_end"}), m.TrialEvent) == "wrong_tag"


def test_the_schema_version_is_checked():
    assert _reason(msgspec.msgpack.encode(dict(USER, schema=m.SCHEMA_VERSION + 1)), m.UserCommand) == "wrong_schema"


BAD = {
    "not_msgpack": b"\xc1\x00not msgpack",
    "truncated": codec.encode(SAMPLES[Topic.USER_COMMAND])[:-2],
    "wrong_type": msgspec.msgpack.encode(dict(USER, active="yes")),
    "nan": msgspec.msgpack.encode(dict(USER, twist=[math.nan] + [0.0] * 5)),
    "inf": msgspec.msgpack.encode(dict(USER, twist=[0.0] * 5 + [math.inf])),
    "huge_float": msgspec.msgpack.encode(dict(USER, twist=[1e300] + [0.0] * 5)),
    "huge_int": msgspec.msgpack.encode(dict(USER, state_seq=2**64 - 1)),
    "negative_seq": msgspec.msgpack.encode(dict(USER, seq=-5)),
    "long_string": msgspec.msgpack.encode(dict(USER, source="x" * (m.MAX_ID + 1))),
    "unknown_mode": msgspec.msgpack.encode(dict(USER, mode="teleport")),
    "an_array": msgspec.msgpack.encode([1, 2, 3]),
}
EXPECTED = {
    "not_msgpack": "not_msgpack",
    "truncated": "not_msgpack",
    "wrong_type": "wrong_type",
    "nan": "out_of_range",
    "inf": "out_of_range",
    "huge_float": "out_of_range",
    "huge_int": "out_of_range",
    "negative_seq": "out_of_range",
    "long_string": "too_large",
    "unknown_mode": "invalid_value",
    "an_array": "wrong_type",
}


@pytest.mark.parametrize("kind", list(BAD))
def test_each_rejection_has_its_reason(kind):
    assert _reason(BAD[kind], m.UserCommand) == EXPECTED[kind]
    assert EXPECTED[kind] in codec.REASONS


def test_lists_dicts_and_strings_are_bounded():
    state = msgspec.to_builtins(SAMPLES[Topic.ROBOT_STATE])
    pose = state["gripper_pose"]
    for field, value in (
        ("q", [0.0] * (m.MAX_JOINTS + 1)),
        ("link_poses", [["l", pose]] * (m.MAX_LINKS + 1)),
        ("object_poses", {f"o{i}": pose for i in range(m.MAX_OBJECTS + 1)}),
        ("held_object", "B" * (m.MAX_ID + 1)),
    ):
        with pytest.raises(codec.DecodeFailure, match=field) as info:
            codec.decode(msgspec.msgpack.encode(dict(state, **{field: value})), m.RobotState)
        assert info.value.reason == "too_large"
    belief = msgspec.to_builtins(SAMPLES[Topic.BELIEF])
    n = m.MAX_GRASP_STATES + 1
    huge = dict(belief, grasp_ids=[f"g{i}" for i in range(n)], grasp_probabilities=[0.0] * n)
    assert _reason(msgspec.msgpack.encode(huge), m.Belief) == "too_large"


def test_a_payload_over_the_bound_is_rejected_unread():
    assert _reason(b"\x00" * (codec.MAX_PAYLOAD + 1), m.UserCommand) == "too_large"


def test_the_largest_scene_the_bounds_allow_fits_the_payload_bound():
    pose = m.Pose((0.5, 0.1, 0.8), (0.0, 0.7071067811865476, 0.0, 0.7071067811865476))
    grasp = m.Grasp(id="g" * m.MAX_ID, keypoints=[m.Keypoint(label="approach", pose=pose)] * m.MAX_KEYPOINTS)
    obj = m.SceneObject(
        id="o" * m.MAX_ID, name="n" * m.MAX_NAME, pose=pose, size=(0.1, 0.1, 0.1), grasps=[grasp] * m.MAX_GRASPS
    )
    scene = m.Scene(table=m.Table(pose=pose, size=(1.0, 1.0, 0.1)), objects=[obj] * m.MAX_OBJECTS, start_pose=pose)
    payload = codec.encode(scene)
    assert len(payload) <= codec.MAX_PAYLOAD
    assert codec.decode(payload, m.Scene) == scene
