"""The recorder's core: the rig's raw samples in, one MCAP segment out (no zenoh here).

Channels (every one ``json``-encoded, each with a ``jsonschema`` schema):

- one per topic of ``common.keys.Topic``, named ``/<topic>`` (``/robot/state``,
  ``/study/trial_event``, ...): the payload decoded with the topic's type (``TOPIC_TYPES``) and
  re-encoded with ``msgspec.json``; schema ``sc.<Type>`` = ``msgspec.json.schema(Type)``; so
  ``msgspec.json.decode(data, type=Type)`` gives back the message exactly (floats included).
  ``log_time`` is the wall time (ns) the recorder took it from zenoh, strictly increasing in file
  order (the order the recorder received the samples in; a 3-D message shares the log time of
  the sample it is drawn from); ``publish_time`` is the message's
  ``stamp_ns`` (the rig's clock); ``sequence`` its ``seq``. ``/scene`` holds the Scene as
  robot_sim answered the recorder's query (the scene is served, never published).
- ``/study/rig_fault`` (``sc.RigFault``, common/context.py): the orchestrator interrupted a
  trial because the rig failed (a service went away); flushed at once like a TrialEvent.
- ``/alive`` (``sc.recorder.Liveliness``): each change of a liveliness token
  ``sc/<rig>/alive/<service>`` (the services present when recording starts come first).
- ``/_undecodable`` (``sc.recorder.Undecodable``): a sample that is not a valid message of its
  key's type, or whose key has no type, kept raw (base64) with the decoder's reason: recorded,
  counted in ``undecodable``, never dropped, never fed to the measures.
- ``/holograms_3d``, ``/scene_3d``, ``/arm_3d``: foxglove.SceneUpdate (``foxglove3d``).

Writing: chunked (``chunk_size``, compressed), messages buffered in the open chunk until it is
full or ``flush`` closes it. ``on_sample`` says when a sample must be flushed at once: every
TrialEvent (trial_start, trial_end, skip, round_start, round_end), ParticipantInfo and
SurveyResponse. ``flush(fsync=True)`` closes the chunk, writes it and fsyncs the file; a
reader then finds everything up to it even if the process is killed before ``finish`` (see
``services.recorder.read``).
"""

from __future__ import annotations

import base64
import json
import os
import time
from collections import Counter
from functools import cache
from typing import IO

import msgspec
from mcap.writer import CompressionType, Writer

from common import codec, keys
from common import context
from common import messages as m
from common.keys import TOPIC_TYPES, Topic
from services.recorder.foxglove3d import SCENE_UPDATE_SCHEMA, Scene3D

__all__ = [
    "Liveliness",
    "Undecodable",
    "Recorder",
    "EXTRA_CHANNELS",
    "channel_of",
    "json_schema",
    "schema_name",
    "FLUSH_TYPES",
    "COMPRESSIONS",
    "TOPIC_ALIVE",
    "TOPIC_UNDECODABLE",
    "RECORDING_METADATA",
    "STATS_METADATA",
]

TOPIC_ALIVE, TOPIC_UNDECODABLE = "/alive", "/_undecodable"
#: Channels of messages that are not a ``Topic``'s (common/context.py): channel -> type.
EXTRA_CHANNELS: dict[str, type] = {"/" + context.FAULT: context.RigFault}
RECORDING_METADATA, STATS_METADATA = "sc.recording", "sc.recorder_stats"
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
#: Message types written and then flushed at once: the trial boundaries and the study's records.
FLUSH_TYPES: tuple[type, ...] = tuple(
    t
    for t in (m.TrialEvent, getattr(m, "ParticipantInfo", None), getattr(m, "SurveyResponse", None), context.RigFault)
    if t is not None
)


_json = msgspec.json.Encoder()


class Liveliness(msgspec.Struct, frozen=True, kw_only=True):
    """A liveliness token of the rig appeared (``alive``) or went away."""

    service: str
    alive: bool
    key: str


class Undecodable(msgspec.Struct, frozen=True, kw_only=True):
    """A sample under ``sc/<rig>/`` that did not decode as its key's type (``error`` says why)."""

    key: str
    error: str
    payload_b64: str


def channel_of(topic: Topic) -> str:
    """The MCAP channel of a topic: ``/`` + its path below ``sc/<rig>/``."""
    return "/" + topic.value


class Recorder:
    """Writes one segment to ``stream`` (an open binary file; closed by ``finish``)."""

    def __init__(
        self,
        stream: IO[bytes],
        rig: str,
        participant: str,
        segment: int = 1,
        *,
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        period_3d_ns: int = 100_000_000,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression: {compression!r} is not one of {', '.join(COMPRESSIONS)}")
        self.rig, self.participant, self.segment = keys.check_rig(rig), participant, segment
        self._stream = stream
        self._writer = Writer(stream, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self._writer.start(profile="", library="sc-rig recorder (mcap-python)")
        self._writer.add_metadata(
            RECORDING_METADATA,
            {
                "rig": rig,
                "participant": participant,
                "segment": str(segment),
                "started_ns": str(time.time_ns()),
                "schema_version": str(m.SCHEMA_VERSION),
            },
        )
        self._by_key = {keys.key(rig, t): t for t in Topic}
        self._extra = {f"{keys.ROOT}/{rig}{channel}": (channel, cls) for channel, cls in EXTRA_CHANNELS.items()}
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._last_ns = 0
        self._unflushed = 0
        self._3d = Scene3D(period_3d_ns)
        self.counts: Counter[str] = Counter()  # messages written per channel
        self.undecodable = 0
        self.flushes = 0
        self.finished = False

    # --- channels ---
    def _channel(self, topic: str, schema_name: str, schema: dict) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = self._schemas[schema_name] = self._writer.register_schema(
                    schema_name, "jsonschema", json.dumps(schema).encode()
                )
            cid = self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        return cid

    def _stamp(self, recv_ns: int) -> int:
        self._last_ns = max(recv_ns, self._last_ns + 1)
        return self._last_ns

    def _write(
        self, topic: str, schema_name: str, schema: dict, data: bytes, log_ns: int, publish_ns: int, seq: int = 0
    ) -> None:
        cid = self._channel(topic, schema_name, schema)
        self._writer.add_message(
            cid, log_time=log_ns, data=data, publish_time=max(0, publish_ns), sequence=seq & 0xFFFFFFFF
        )
        self.counts[topic] += 1
        self._unflushed += 1

    def _write_struct(self, topic: str, msg: msgspec.Struct, log_ns: int, publish_ns: int, seq: int = 0) -> None:
        cls = type(msg)
        self._write(topic, schema_name(cls), json_schema(cls), _json.encode(msg), log_ns, publish_ns, seq)

    def _write_3d(self, updates: list[tuple[str, dict]], log_ns: int) -> None:
        for topic, update in updates:
            self._write(topic, "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA, _json.encode(update), log_ns, log_ns)

    # --- input ---
    def on_sample(self, key: str, payload: bytes, recv_ns: int) -> bool:
        """Record one sample received at ``recv_ns`` (wall ns); True when it must be flushed now."""
        t = self._stamp(recv_ns)
        topic = self._by_key.get(key)
        if topic is not None:
            channel, cls = channel_of(topic), TOPIC_TYPES[topic]
        elif key in self._extra:
            channel, cls = self._extra[key]
        else:
            service = keys.stats_service(self.rig, key)
            if service is not None:  # a service's counters (common/stats.py): on /stats/<service>
                try:
                    stats = codec.decode(payload, keys.STATS_TYPE)
                except codec.DecodeFailure as exc:
                    self._undecodable(key, str(exc), payload, t)
                    return False
                self._write_struct(f"/stats/{service}", stats, t, stats.stamp_ns, stats.seq)
                return False
            self._undecodable(key, "no message type for this key", payload, t)
            return False
        try:
            msg = codec.decode(payload, cls)
        except codec.DecodeFailure as exc:
            self._undecodable(key, str(exc), payload, t)
            return False
        self._write_struct(channel, msg, t, msg.stamp_ns, msg.seq)
        if isinstance(msg, m.HologramScene):
            self._write_3d(self._3d.on_holograms(msg, t), t)
        elif isinstance(msg, m.RobotState):
            self._write_3d(self._3d.on_state(msg, t), t)
        return isinstance(msg, FLUSH_TYPES)

    def _undecodable(self, key: str, error: str, payload: bytes, t: int) -> None:
        self.undecodable += 1
        self._write_struct(
            TOPIC_UNDECODABLE, Undecodable(key=key, error=error, payload_b64=base64.b64encode(payload).decode()), t, t
        )

    def on_liveliness(self, service: str, alive: bool, recv_ns: int) -> None:
        t = self._stamp(recv_ns)
        self._write_struct(
            TOPIC_ALIVE, Liveliness(service=service, alive=alive, key=keys.alive_key(self.rig, service)), t, t
        )

    def on_scene(self, scene: m.Scene, recv_ns: int) -> None:
        """The rig's scene (fetched from its queryable): on ``/scene``, and drawn on ``/scene_3d``."""
        t = self._stamp(recv_ns)
        self._write_struct(channel_of(Topic.SCENE), scene, t, scene.stamp_ns, scene.seq)
        self._write_3d(self._3d.on_scene(scene, t), t)

    # --- output ---
    @property
    def unflushed(self) -> int:
        """Messages written since the last flush."""
        return self._unflushed

    def flush(self, fsync: bool = True) -> None:
        """Close the open chunk, write it and (``fsync``) make it durable."""
        self._writer.flush()
        if fsync:
            os.fsync(self._stream.fileno())
        self._unflushed = 0
        self.flushes += 1

    def finish(self) -> None:
        """Write the statistics, the summary and the footer; close the file. Idempotent."""
        if self.finished:
            return
        self.finished = True
        self._writer.flush()
        self._writer.add_metadata(
            STATS_METADATA,
            {
                "undecodable": str(self.undecodable),
                "flushes": str(self.flushes),
                "finished_ns": str(time.time_ns()),
                "counts": json.dumps(dict(self.counts)),
            },
        )
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()


@cache
def json_schema(cls: type) -> dict:
    """``msgspec.json.schema(cls)``, computed once per type."""
    return msgspec.json.schema(cls)


def schema_name(cls: type) -> str:
    """``sc.<Type>`` for the rig's messages, ``sc.recorder.<Type>`` for the recorder's own."""
    return f"sc.recorder.{cls.__name__}" if cls in (Liveliness, Undecodable) else f"sc.{cls.__name__}"
