"""MessagePack encoding and one typed decoder per topic, built once.

A payload that fails to decode raises ``DecodeFailure`` with the reason msgspec gives (it
names the field, e.g. ``Expected float <= 1e12 - at $.twist[0]``); callers at the network
boundary count and drop it, so nothing past the decoder ever sees a half-valid message.
"""

from __future__ import annotations

from functools import cache
from typing import TypeVar

import msgspec

from common.keys import TOPIC_TYPES, Topic
from common.messages import Message

__all__ = ["encode", "decode", "decoder", "DecodeFailure"]

T = TypeVar("T", bound=Message)

_encoder = msgspec.msgpack.Encoder()


class DecodeFailure(ValueError):
    """A payload that is not a valid message of the expected type."""


def encode(msg: msgspec.Struct) -> bytes:
    """MessagePack bytes of ``msg``."""
    return _encoder.encode(msg)


@cache
def _decoder_for_type(cls: type) -> msgspec.msgpack.Decoder:
    return msgspec.msgpack.Decoder(cls)


def decoder(topic: Topic) -> msgspec.msgpack.Decoder:
    """The (cached) typed decoder of ``topic``."""
    return _decoder_for_type(TOPIC_TYPES[topic])


def decode(payload: bytes, cls: type[T]) -> T:
    """Decode ``payload`` as ``cls`` or raise DecodeFailure saying why."""
    try:
        return _decoder_for_type(cls).decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise DecodeFailure(str(exc)) from exc
