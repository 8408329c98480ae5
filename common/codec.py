"""MessagePack encoding and one strict, typed decoder per message type, built once.

Strict on the wire, lenient in Python: a message's Python constructor keeps its defaults, but a
payload must carry every field, its tag (``type``) and ``schema == SCHEMA_VERSION``, and every
list, dict and string within its bound (``common.messages``). Each message type gets a strict
mirror (``strict_mirror``): the same fields, types, bounds and tag, generated with
``msgspec.defstruct`` without defaults, nested Structs mirrored too, plus the wire's own check
that parallel lists (``PARALLEL_LISTS``: a Belief's ids and probabilities) have one entry each.
A payload is decoded by the mirror first (that validates everything and names what is wrong),
then by the real type (what consumers get). Why two passes rather than one: msgspec fills a
missing field's default and cannot say it did, and the mirror's instances are not the real type
(equality, ``isinstance``, recorded schema names); the second pass keeps both honest. It costs
about one more decode (``bench/wire_cost.py`` prints it: a RobotState of the default
scene +7.1 us (x2.1), a UserCommand +1.0 us, a Belief +1.9 us, CPU time on this 2-core machine).

A payload that fails raises ``DecodeFailure`` with msgspec's reason (it names the field, e.g.
``Object missing required field `twist```) and a short ``reason`` from ``REASONS``, by which
callers at the network boundary count it; nothing past the decoder sees a half-valid message.
"""

from __future__ import annotations

import types
import typing
from functools import cache
from typing import Annotated, Literal, TypeVar, Union, get_args, get_origin

import msgspec

from common.keys import TOPIC_TYPES, Topic
from common.messages import SCHEMA_VERSION, Message

__all__ = ["encode", "decode", "decoder", "DecodeFailure", "REASONS", "MAX_PAYLOAD", "strict_mirror", "classify"]

T = TypeVar("T", bound=Message)

#: Largest payload decoded at all (bytes); bigger ones are rejected as ``too_large`` unread.
#: The largest message the bounds allow (a Scene of MAX_OBJECTS x MAX_GRASPS x MAX_KEYPOINTS)
#: is about 0.7 MB; everything the rig sends per tick is under 4 kB.
MAX_PAYLOAD = 1 << 20

#: Why a payload was rejected (the keys of ``TopicStats.rejected``).
REASONS = (
    "not_msgpack",
    "wrong_tag",
    "wrong_schema",
    "missing_field",
    "wrong_type",
    "out_of_range",
    "too_large",
    "invalid_value",
    "mismatched_lengths",
)

#: Lists that go together on the wire (one entry per id): checked by the strict mirror only, so
#: a Python constructor may still build a broken message (to test a consumer's own checks).
PARALLEL_LISTS: dict[str, tuple[tuple[str, str], ...]] = {
    "Belief": (("grasp_ids", "grasp_probabilities"), ("goal_ids", "goal_probabilities")),
    "AssistPlan": (("grasp_ids", "grasp_distribution"),),
}
_MISMATCH = "mismatched lengths"


def _parallel_check(pairs: tuple[tuple[str, str], ...]):
    def __post_init__(self) -> None:
        for a, b in pairs:
            if len(getattr(self, a)) != len(getattr(self, b)):
                raise ValueError(f"{_MISMATCH}: {a} has {len(getattr(self, a))}, {b} {len(getattr(self, b))}")

    return __post_init__


_encoder = msgspec.msgpack.Encoder()


class DecodeFailure(ValueError):
    """A payload that is not a valid message of the expected type; ``reason`` is one of
    ``REASONS``."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


def encode(msg: msgspec.Struct) -> bytes:
    """MessagePack bytes of ``msg``."""
    return _encoder.encode(msg)


# --- strict mirrors ---------------------------------------------------------------------------


def _mirror_type(tp: object) -> object:
    """``tp`` with every Struct in it replaced by its strict mirror (Annotated bounds kept)."""
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return strict_mirror(tp)
    origin = get_origin(tp)
    if origin is None or origin is Literal:
        return tp
    if origin is Annotated:
        inner, *meta = get_args(tp)
        return Annotated[(_mirror_type(inner), *meta)]
    args = tuple(_mirror_type(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return Union[args]
    if origin in (list, tuple, dict, set, frozenset):
        return origin[args]
    raise TypeError(f"no strict mirror for {tp!r}")


class _Never(msgspec.Struct, tag="\x00never"):
    """Never sent: a union of a mirror with it makes msgspec require the tag (a single tagged
    type alone accepts a payload without one)."""


@cache
def strict_mirror(cls: type[msgspec.Struct]) -> type[msgspec.Struct]:
    """The strict twin of Struct ``cls``: same fields, types, bounds, tag and layout; no
    defaults; a Message's ``schema`` must be ``SCHEMA_VERSION``."""
    config = cls.__struct_config__
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = []
    for name in cls.__struct_fields__:
        tp = Literal[SCHEMA_VERSION] if name == "schema" and issubclass(cls, Message) else _mirror_type(hints[name])
        fields.append((name, tp))
    pairs = PARALLEL_LISTS.get(cls.__name__)
    namespace = {"__post_init__": _parallel_check(pairs)} if pairs else None
    return msgspec.defstruct(
        f"Strict{cls.__name__}",
        fields,
        frozen=True,
        kw_only=not config.array_like,
        array_like=config.array_like,
        tag=config.tag,
        tag_field=config.tag_field,
        module=__name__,
        namespace=namespace,
    )


class _Decoders(typing.NamedTuple):
    strict: msgspec.msgpack.Decoder
    real: msgspec.msgpack.Decoder


@cache
def _decoders_for_type(cls: type[msgspec.Struct]) -> _Decoders:
    mirror = strict_mirror(cls)
    strict = Union[mirror, _Never] if cls.__struct_config__.tag is not None else mirror
    return _Decoders(msgspec.msgpack.Decoder(strict), msgspec.msgpack.Decoder(cls))


def decoder(topic: Topic) -> msgspec.msgpack.Decoder:
    """The (cached) typed decoder of ``topic``'s real type, without the strict checks: for
    payloads already checked (``decode`` is the one for the network)."""
    return _decoders_for_type(TOPIC_TYPES[topic]).real


# --- reasons ------------------------------------------------------------------------------------


def classify(error: str) -> str:
    """The ``REASONS`` entry for one of msgspec's error messages."""
    if _MISMATCH in error:
        return "mismatched_lengths"
    if error.startswith("MessagePack data is malformed") or error.startswith("Input data was truncated"):
        return "not_msgpack"
    if "`$.type`" in error or "required field `type`" in error:
        return "wrong_tag"
    if "`$.schema`" in error or "required field `schema`" in error:
        return "wrong_schema"
    if "missing required field" in error or "of at least length" in error:  # (the latter: an array-like Struct)
        return "missing_field"
    if "length <=" in error:
        return "too_large"
    if (
        "Expected `int` <=" in error
        or "Expected `int` >=" in error
        or "Expected `float` <=" in error
        or "Expected `float` >=" in error
        or "out of range" in error
    ):
        return "out_of_range"
    if error.startswith("Expected"):
        return "wrong_type"
    return "invalid_value"  # an unknown enum value, a string not matching its pattern, ...


def decode(payload: bytes, cls: type[T]) -> T:
    """Decode ``payload`` as ``cls`` or raise DecodeFailure saying why."""
    if len(payload) > MAX_PAYLOAD:
        raise DecodeFailure(f"payload of {len(payload)} bytes is over MAX_PAYLOAD ({MAX_PAYLOAD})", "too_large")
    decoders = _decoders_for_type(cls)
    try:
        decoders.strict.decode(payload)
        return decoders.real.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        text = str(exc)
        raise DecodeFailure(text, classify(text)) from exc
