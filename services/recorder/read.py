"""Reading a recording robustly, whether its recorder finished it or was killed.

A recorder that stops cleanly ``finish``es its segment (summary, indexes, footer): any MCAP
reader opens it. A recorder that was SIGKILLed (or lost power) leaves a segment with no footer,
whose tail may be a partly written record; what the ``mcap`` package (1.6) does with that:

- ``mcap.reader.make_reader(f)`` on a file (seekable) returns a ``SeekingReader``, which reads
  the footer at the end first: on an unfinished file it raises (EndOfFile, or
  RecordLengthLimitExceeded on whatever bytes are there) before yielding a single message.
- ``NonSeekingReader(f).iter_messages(log_time_order=False)`` reads the records in file order and
  yields every message of every complete chunk, then raises at the cut (EndOfFile, struct.error,
  a decompression error for a cut chunk). With the default ``log_time_order=True`` it sorts, so it
  collects everything first and raises before yielding anything.

``read_segment`` is the lenient path: mcap's ``StreamReader`` with chunks handed over whole,
each chunk decompressed and checked against its CRC (mcap's ``get_chunk_data_stream``), and the
first error of any kind taken as the end of the readable data (``SegmentInfo.complete`` False, ``error`` naming it).
So it yields, in
file order (the order the recorder received them), every message of every chunk written in full,
and nothing of a chunk that was cut.

What survives a SIGKILL of the recorder, exactly: every message the recorder wrote before its last
flush (it flushes, closing the chunk and fsyncing, right after writing each TrialEvent,
ParticipantInfo or SurveyResponse, and at least every ``--flush-s`` seconds), plus every chunk
it completed by size (1 MiB) after that and the OS had received. Lost: the open chunk, i.e. at
most the last ``--flush-s`` seconds of samples, and any samples still queued for the writer.
A kill can therefore never lose a trial whose trial_end or skip the recorder had written; the
trial in progress is kept up to the last flush, and the tables leave it out (it has no end).
The fsync at each flush also makes it survive a power cut up to that flush.

``recover`` writes a finished, indexed copy of possibly-unfinished segments (for tools that need
the footer); ``python -m services.recorder.read FILE... [--recover OUT]`` says what each segment
holds.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
from io import BytesIO
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import msgspec
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from mcap.writer import Writer

from common.keys import STATS_TYPE, TOPIC_TYPES, Topic
from services.recorder.recording import EXTRA_CHANNELS, TOPIC_ALIVE, TOPIC_UNDECODABLE, Liveliness, Undecodable
from services.recorder.segments import expand_recordings

__all__ = [
    "RecordedMessage",
    "SegmentInfo",
    "read_segment",
    "read_recording",
    "message_type",
    "decode",
    "messages",
    "recover",
    "main",
]


@dataclass(frozen=True)
class RecordedMessage:
    """One message as recorded: its channel topic, times, raw JSON and schema."""

    topic: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    segment: int  # index of its segment in the sequence read (0 is the first)


@dataclass
class SegmentInfo:
    """What reading one segment found: ``complete`` when the footer was reached (the recorder
    finished it); otherwise ``error`` says where reading stopped."""

    path: Path
    complete: bool = False
    error: str | None = None
    messages: int = 0
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[str, tuple[str, str, bytes]] = field(default_factory=dict)  # topic -> (encoding, schema name, data)


_RECORD = struct.Struct("<BQ")  # a record's opcode and content length (the MCAP format)
_MESSAGE = struct.Struct("<HIQQ")  # a Message's channel id, sequence, log time and publish time


class _Records(StreamReader):
    """mcap's StreamReader, passing over the message indexes that follow each chunk unparsed
    (the chunks themselves say what they hold; parsing every index entry in Python was a third
    of a table's reading time). ``_read_record`` is StreamReader's own dispatch by opcode: a
    record it returns None for is not yielded, and the bytes read here are its whole length."""

    def _read_record(self, opcode: int, length: int):  # noqa: ANN202 - StreamReader's signature
        if opcode == Opcode.MESSAGE_INDEX:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)


def _chunk_records(chunk: Chunk, channels: dict[int, Channel], wanted: set[str] | None) -> list:
    """The records of one chunk, as mcap's ``breakup_chunk`` gives them (decompressed, CRC
    checked, schemas and channels by mcap's own parsers), except that a message on a channel
    whose topic is not ``wanted`` is passed over unparsed: a recording's chunks mix every
    channel, a table needs a few of them, and building the others' Message records was most of
    the time reading took (27 participants' tables: 24 s). Channels are added to ``channels``
    as they come, so a chunk's own channels count for its messages."""
    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(size) if size else b""
    records: list = []
    pos = 0
    while pos < size:
        opcode, length = _RECORD.unpack_from(data, pos)
        start, pos = pos + _RECORD.size, pos + _RECORD.size + length
        if pos > size:
            raise ValueError(f"a record of {length} bytes runs past its chunk's end")
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE.size:
                raise ValueError(f"a message record of {length} bytes")
            channel_id, sequence, log_time, publish_time = _MESSAGE.unpack_from(data, start)
            channel = channels.get(channel_id)
            if wanted is not None and channel is not None and channel.topic not in wanted:
                continue
            records.append(
                Message(
                    channel_id=channel_id,
                    log_time=log_time,
                    data=data[start + _MESSAGE.size : pos],
                    publish_time=publish_time,
                    sequence=sequence,
                )
            )
        elif opcode == Opcode.CHANNEL:
            channel = Channel.read(ReadDataStream(BytesIO(data[start:pos])))
            channels[channel.id] = channel
            records.append(channel)
        elif opcode == Opcode.SCHEMA:
            records.append(Schema.read(ReadDataStream(BytesIO(data[start:pos]))))
    return records


def read_segment(
    path: Path | str, topics: Iterable[str] | None = None, info: SegmentInfo | None = None, segment: int = 0
) -> Iterator[RecordedMessage]:
    """Yield the messages of one segment in file order (those on ``topics`` only, if given),
    stopping quietly at the end of what is readable; ``info`` (if given) is filled in."""
    info = info if info is not None else SegmentInfo(Path(path))
    wanted = None if topics is None else set(topics)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        records = iter(_Records(f, emit_chunks=True).records)
        while True:
            try:
                record = next(records)
                inner = _chunk_records(record, channels, wanted) if isinstance(record, Chunk) else [record]
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - any error is the end of the readable data
                info.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                break
            for rec in inner:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    schema = schemas.get(rec.schema_id)
                    info.channels[rec.topic] = (
                        rec.message_encoding,
                        schema.name if schema else "",
                        schema.data if schema else b"",
                    )
                elif isinstance(rec, Metadata):
                    info.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Message):
                    channel = channels.get(rec.channel_id)
                    if channel is None or (wanted is not None and channel.topic not in wanted):
                        continue
                    schema = schemas.get(channel.schema_id)
                    info.messages += 1
                    yield RecordedMessage(
                        channel.topic,
                        rec.log_time,
                        rec.publish_time,
                        rec.sequence,
                        rec.data,
                        channel.message_encoding,
                        schema.name if schema else "",
                        schema.encoding if schema else "",
                        schema.data if schema else b"",
                        segment,
                    )
                elif isinstance(rec, (DataEnd, Footer)):
                    info.complete = True
            if info.complete:
                break  # the summary section repeats what was read


def read_recording(
    paths: Iterable[Path | str], topics: Iterable[str] | None = None, infos: list[SegmentInfo] | None = None
) -> Iterator[RecordedMessage]:
    """Every message of the segments ``paths``, segment after segment, each in file order.
    ``infos`` (if given) gets one SegmentInfo per segment read."""
    topics = None if topics is None else list(topics)
    for n, path in enumerate(paths):
        info = SegmentInfo(Path(path))
        if infos is not None:
            infos.append(info)
        yield from read_segment(path, topics, info, segment=n)


_RECORDER_TYPES: dict[str, type] = {TOPIC_ALIVE: Liveliness, TOPIC_UNDECODABLE: Undecodable, **EXTRA_CHANNELS}


def message_type(topic: str) -> type | None:
    """The Struct type of a recorded channel (``/robot/state`` -> RobotState), or None for the
    3-D channels (plain JSON) and unknown ones."""
    if topic in _RECORDER_TYPES:
        return _RECORDER_TYPES[topic]
    if topic.startswith("/stats/"):  # a service's counters (common/stats.py)
        return STATS_TYPE
    try:
        return TOPIC_TYPES[Topic(topic.lstrip("/"))]
    except ValueError:
        return None


def decode(rec: RecordedMessage):
    """The recorded message as its Struct (or a dict on a channel with no Struct type)."""
    cls = message_type(rec.topic)
    return msgspec.json.decode(rec.data) if cls is None else msgspec.json.decode(rec.data, type=cls)


def messages(
    paths: Iterable[Path | str], topics: Iterable[str] | None = None, infos: list[SegmentInfo] | None = None
) -> Iterator[tuple[RecordedMessage, object]]:
    """(recorded message, decoded message) of the segments ``paths`` in order."""
    for rec in read_recording(paths, topics, infos):
        yield rec, decode(rec)


def recover(paths: Iterable[Path | str], out: Path | str) -> list[SegmentInfo]:
    """Write every readable message of the segments ``paths`` (in order) into one finished,
    indexed MCAP ``out`` (which must not exist); return what was read of each segment."""
    infos: list[SegmentInfo] = []
    with open(out, "xb") as f:
        writer = Writer(f)
        writer.start(profile="", library="sc-rig recorder recover (mcap-python)")
        schema_ids: dict[tuple[str, bytes], int] = {}
        channel_ids: dict[str, int] = {}
        for rec in read_recording(paths, infos=infos):
            cid = channel_ids.get(rec.topic)
            if cid is None:
                key = (rec.schema_name, rec.schema_data)
                if key not in schema_ids:
                    schema_ids[key] = writer.register_schema(rec.schema_name, rec.schema_encoding, rec.schema_data)
                cid = channel_ids[rec.topic] = writer.register_channel(rec.topic, rec.message_encoding, schema_ids[key])
            writer.add_message(
                cid, log_time=rec.log_time, data=rec.data, publish_time=rec.publish_time, sequence=rec.sequence
            )
        for info in infos:
            for name, data in info.metadata.items():
                writer.add_metadata(f"{name}#{info.path.name}", data)
        writer.finish()
    return infos


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m services.recorder.read",
        description="Say what recorded segments hold (finished or cut), optionally write a finished copy of them.",
    )
    p.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING",
        help="segment files or directories (a segment stands for all of its participant's)",
    )
    p.add_argument("--recover", metavar="OUT", help="write a finished, indexed MCAP of the segments (one participant)")
    args = p.parse_args(argv)
    groups = expand_recordings(args.recordings)
    if args.recover:
        if len(groups) != 1:
            p.error("--recover takes the segments of one participant")
        (paths,) = groups.values()
        infos = recover(paths, args.recover)
    else:
        infos = []
        for paths in groups.values():
            for _ in read_recording(paths, infos=infos):
                pass
    for info in infos:
        print(
            json.dumps(
                {
                    "path": str(info.path),
                    "complete": info.complete,
                    "messages": info.messages,
                    "error": info.error,
                    "metadata": info.metadata,
                }
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
