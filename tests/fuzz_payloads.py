"""Hostile payloads for the fuzz test (tests/test_fuzz.py), seeded: invalid ones of every kind
the issue lists, and valid messages with hostile content.

Messages are mutated as msgspec builtins (the tagged dicts and arrays of the wire), so a mutation
can do what no Python constructor allows: drop a field, put a string where a float goes, make a
list a million long.
"""

from __future__ import annotations

import math
import random
from typing import Callable

import msgspec

from common import codec, messages as m
from common.keys import Topic
from tests.samples import samples

SAMPLES = samples()
Path = tuple  # keys and indices from the message's root to one value


def _paths(value: object, path: Path = ()) -> list[tuple[Path, object]]:
    """Every (path, value) in ``value``, containers and leaves, the root excluded."""
    out: list[tuple[Path, object]] = []
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for k, v in items:
        out.append((path + (k,), v))
        out.extend(_paths(v, path + (k,)))
    return out


def _set(data: object, path: Path, value: object) -> None:
    for k in path[:-1]:
        data = data[k]
    data[path[-1]] = value


def _delete(data: object, path: Path) -> None:
    for k in path[:-1]:
        data = data[k]
    del data[path[-1]]


#: Fuzzed RobotStates carry a tick from here on, so robot_sim's own states can be told apart
#: (a mutation of the tick itself makes the payload invalid: it is a non-negative int64).
FUZZ_TICK = 10**15


def base(topic: Topic) -> dict:
    """A fresh builtins copy of the topic's sample message (tag included)."""
    data = msgspec.to_builtins(SAMPLES[topic])
    if topic == Topic.ROBOT_STATE:
        data["tick"] = FUZZ_TICK
    return data


def _encode(data: object) -> bytes:
    return msgspec.msgpack.encode(data)


# --- invalid -----------------------------------------------------------------------------------


def random_bytes(rng: random.Random, topic: Topic) -> bytes:
    n = rng.choice((0, 1, 2, 5, 13, 40, 200, 1500))
    head = rng.choice((b"", b"\x8a", b"\xde\x00\x10", b"\x93"))  # sometimes what looks like a map or an array
    return head + rng.randbytes(n)


def not_a_message(rng: random.Random, topic: Topic) -> bytes:
    return _encode(
        rng.choice(
            [
                None,
                0,
                -1,
                2**64 - 1,
                1.5,
                "UserCommand",
                [],
                [1, 2, 3],
                {},
                {"type": None},
                {"kind": "round_end"},
                [base(topic)],
                True,
            ]
        )
    )


def _wrong_value(value: object, rng: random.Random) -> object:
    if isinstance(value, bool):
        return rng.choice(["yes", 1.5, [True]])
    if isinstance(value, (int, float)):
        return rng.choice(["0.1", [value], {"v": value}, None if not isinstance(value, float) else "nan"])
    if isinstance(value, str):
        return rng.choice([12345, ["x"], {"x": 1}, b"bytes"])
    if isinstance(value, list):
        return rng.choice(["x", 7, {"0": value}])
    if isinstance(value, dict):
        return rng.choice([[1, 2], "x", 3])
    return rng.choice([{"a": 1}, [[]], 3.5])  # None where something else may go


def wrong_type(rng: random.Random, topic: Topic) -> bytes:
    data = base(topic)
    path, value = rng.choice([pv for pv in _paths(data) if pv[0] != ("type",)])
    _set(data, path, _wrong_value(value, rng))
    return _encode(data)


def missing_field(rng: random.Random, topic: Topic) -> bytes:
    data = base(topic)
    fields = [pv for pv in _paths(data) if isinstance(pv[0][-1], str) and pv[0] != ("type",)]
    path, _ = rng.choice(fields)
    _delete(data, path)
    return _encode(data)


BAD_NUMBERS = (
    math.nan,
    math.inf,
    -math.inf,
    1e300,
    -1e300,
    1.7976931348623157e308,
    2**64 - 1,
    -(2**63),
    2**63,
    1e13,
    -1e13,
)


def bad_number(rng: random.Random, topic: Topic) -> bytes:
    data = base(topic)
    numbers = [
        pv
        for pv in _paths(data)
        if isinstance(pv[1], (int, float)) and not isinstance(pv[1], bool) and pv[0] != ("schema",)
    ]
    path, _ = rng.choice(numbers)
    _set(data, path, rng.choice(BAD_NUMBERS))
    return _encode(data)


def huge(rng: random.Random, topic: Topic) -> bytes:
    data = base(topic)
    if rng.random() < 0.002:  # now and then a payload over codec.MAX_PAYLOAD altogether
        return _encode(dict(data, padding=_OVERSIZED))
    sized = [pv for pv in _paths(data) if isinstance(pv[1], (str, list, dict)) and pv[0] != ("type",)]
    path, value = rng.choice(sized)
    # just over the bounds (common.messages: 64 for ids, 1000 for text, 1024 states), now and then far over
    n = rng.choice((m.MAX_ID + 1, m.MAX_ID + 1, m.MAX_TEXT + 1, m.MAX_GRASP_STATES + 1, 3000))
    if isinstance(value, str):
        grown: object = "\U0001f916" * n if rng.random() < 0.2 else "x" * n
    elif isinstance(value, list):
        grown = (value * (n // max(1, len(value)) + 1))[:n] if value else [0.0] * n
    else:
        some = next(iter(value.values()), 1)
        grown = {f"k{i}": some for i in range(min(n, 100))}
    _set(data, path, grown)
    return _encode(data)


_OVERSIZED = "x" * (codec.MAX_PAYLOAD + 10)


def bad_header(rng: random.Random, topic: Topic) -> bytes:
    data = base(topic)
    choice = rng.randrange(4)
    if choice == 0:
        del data["type"]
    elif choice == 1:
        data["type"] = rng.choice(["RobotCommand", "Scene", "", "userCommand", "x" * 100])
        if data["type"] == type(SAMPLES[topic]).__name__:
            data["type"] = "Nothing"
    elif choice == 2:
        data["schema"] = rng.choice([0, 2, 99, -1, "1"])
    else:
        del data["schema"]
    return _encode(data)


INVALID: dict[str, Callable[[random.Random, Topic], bytes]] = {
    "random_bytes": random_bytes,
    "not_a_message": not_a_message,
    "wrong_type": wrong_type,
    "missing_field": missing_field,
    "bad_number": bad_number,
    "huge": huge,
    "bad_header": bad_header,
}


# --- valid, with hostile content -----------------------------------------------------------------


FOREIGN_IDS = ("Z", "", "../../etc", "A/", "/", "A/nope", "\u00e9\u00e9", "x" * m.MAX_ID, "B/front", "D")


def _strings_to_foreign(data: dict, rng: random.Random) -> None:
    for path, value in _paths(data):
        if isinstance(value, str) and path[0] not in ("type",) and rng.random() < 0.5:
            parent = data
            for k in path[:-1]:
                parent = parent[k]
            _set(data, path, rng.choice(FOREIGN_IDS))


def unknown_objects(rng: random.Random, topic: Topic) -> dict:
    data = base(topic)
    _strings_to_foreign(data, rng)
    return data


def mismatched_ids(rng: random.Random, topic: Topic) -> dict:
    """Lists whose lengths disagree, ids repeated or shuffled, ids of other trials."""
    data = base(topic)
    for name, value in list(data.items()):
        if isinstance(value, list) and value and rng.random() < 0.6:
            data[name] = value[: rng.randrange(len(value))] if rng.random() < 0.5 else value + value[:1]
    for name in ("trial_id", "state_seq", "user_seq", "command_seq", "round", "attempt"):
        if name in data:
            data[name] = rng.choice([0, 1, 7, 2**40, 2**63 - 1])
    return data


def odd_stamps(rng: random.Random, topic: Topic) -> dict:
    """Stale, repeated and far-future stamps and sequence numbers."""
    data = base(topic)
    data["stamp_ns"] = rng.choice([0, 1, 10**9, 2**62, 2**63 - 1])
    data["seq"] = rng.choice([0, 1, 1, 2**63 - 1])
    return data


def stray_trial_events(rng: random.Random, topic: Topic) -> dict:
    data = base(Topic.TRIAL_EVENT)
    data.update(
        kind=rng.choice(["round_start", "trial_start", "trial_end", "round_end", "skip"]),
        trial_id=rng.choice([0, 1, 3, 999, 2**63 - 1]),
        object=rng.choice(["A", "B", "Z", None, ""]),
        alpha=rng.choice([None, 0.0, 1.0, 0.5]),
        stamp_ns=rng.randrange(1, 2**62),
    )
    return data


def extreme_values(rng: random.Random, topic: Topic) -> dict:
    """Finite numbers at the edge of what the wire allows: twists of 1e12, joints far out, 0/1."""
    data = base(topic)
    for path, value in _paths(data):
        if isinstance(value, float) and rng.random() < 0.7:
            parent_is_rgba = (
                "rgba" in path or "probabilities" in str(path) or "distribution" in str(path) or path[-1] in ("alpha",)
            )
            _set(data, path, rng.choice([0.0, 1.0]) if parent_is_rgba else rng.choice([1e12, -1e12, 1e-300, 0.0]))
    return data


HOSTILE_VALID: dict[str, Callable[[random.Random, Topic], dict]] = {
    "unknown_objects": unknown_objects,
    "mismatched_ids": mismatched_ids,
    "odd_stamps": odd_stamps,
    "stray_trial_events": stray_trial_events,
    "extreme_values": extreme_values,
}


def expected_reason(payload: bytes, topic: Topic) -> str | None:
    """Why the rig's decoder rejects ``payload`` on ``topic`` (None: it is valid)."""
    from common.keys import TOPIC_TYPES

    try:
        codec.decode(payload, TOPIC_TYPES[topic])
    except codec.DecodeFailure as exc:
        return exc.reason
    return None
