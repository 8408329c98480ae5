"""Recording UserCommand streams to files and replaying them with their original timing.

File format (``.ucmd``), chosen to be trivially readable from any language and robust to a
crash mid-write:

    magic   8 bytes  b"SCUCMD1\\n"
    record  4-byte big-endian unsigned length N, then N bytes: one UserCommand encoded by
            common.codec (MessagePack, tagged), exactly as it was published (seq, stamp_ns)
    ...     repeated until end of file

A truncated last record (the recorder was killed mid-write) is ignored with a warning; a
record that does not decode raises ``RecordingError`` naming its index and byte offset.

Replay keeps the recorded inter-message timing: record i is due ``stamp_i - stamp_0`` after
the first poll. The replayed commands are re-stamped by the publisher (their recorded seq and
stamp are dropped) and carry ``source="replay"`` and ``state_seq=0`` (they answer no state of
this run).
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path
from typing import BinaryIO, Iterator

import msgspec

from common import codec
from common.messages import ZERO_TWIST, UserCommand
from services.input.source import CommandSource

__all__ = ["MAGIC", "RecordingError", "RecordWriter", "read_recording", "ReplaySource"]

MAGIC = b"SCUCMD1\n"
_LEN = struct.Struct(">I")
#: A record larger than this is corruption, not a command (a UserCommand is ~100 bytes).
MAX_RECORD = 1 << 20

log = logging.getLogger("sc.input.replay")


class RecordingError(ValueError):
    """A recording file that cannot be read; the message says where."""


class RecordWriter:
    """Appends UserCommands to a recording file. Flushes every ``flush_every`` records, so a
    crash loses at most that many."""

    def __init__(self, path: str | Path, flush_every: int = 50) -> None:
        self.path = Path(path)
        self._file: BinaryIO | None = open(self.path, "wb")
        self._file.write(MAGIC)
        self._flush_every = max(1, flush_every)
        self.count = 0

    def write(self, cmd: UserCommand) -> None:
        if self._file is None:
            raise ValueError(f"record: {self.path} is closed")
        payload = codec.encode(cmd)
        self._file.write(_LEN.pack(len(payload)) + payload)
        self.count += 1
        if self.count % self._flush_every == 0:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> "RecordWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_recording(path: str | Path) -> Iterator[UserCommand]:
    """The UserCommands of a recording file, in order."""
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise RecordingError(f"{path}: not a UserCommand recording (no {MAGIC!r} header)")
    offset, index = len(MAGIC), 0
    while offset < len(data):
        if offset + _LEN.size > len(data):
            log.warning("%s: truncated record %d at byte %d ignored", path, index, offset)
            return
        (n,) = _LEN.unpack_from(data, offset)
        if n > MAX_RECORD:
            raise RecordingError(f"{path}: record {index} at byte {offset} claims {n} bytes (corrupt)")
        if offset + _LEN.size + n > len(data):
            log.warning("%s: truncated record %d at byte %d ignored", path, index, offset)
            return
        payload = data[offset + _LEN.size : offset + _LEN.size + n]
        try:
            yield codec.decode(payload, UserCommand)
        except codec.DecodeFailure as exc:
            raise RecordingError(f"{path}: record {index} at byte {offset}: {exc}") from exc
        offset += _LEN.size + n
        index += 1


class ReplaySource(CommandSource):
    """Replays ``commands`` (e.g. ``read_recording(path)``) on the poll clock.

    ``poll(now)`` returns the newest record that is due. If several became due since the
    last poll (the poller is slower than the recording), their gripper requests and
    activity are kept (edges are never lost); if none did, the last twist is held with
    no gripper edge, like a stick held still; after the last record it is inactive.
    ``next_due_ns()`` lets a caller poll exactly
    when each record is due, which replays every record once at its recorded time.
    """

    name = "replay"

    def __init__(self, commands: list[UserCommand] | Iterator[UserCommand]) -> None:
        self.commands = list(commands)
        if not self.commands:
            raise ValueError("replay: the recording holds no commands")
        self._t0 = self.commands[0].stamp_ns
        self._start_ns: int | None = None
        self._next = 0
        self._last = UserCommand(source=self.name)

    @property
    def finished(self) -> bool:
        return self._next >= len(self.commands)

    def next_due_ns(self, now_ns: int) -> int | None:
        """Poll-clock time at which the next record is due (None after the last)."""
        if self.finished:
            return None
        start = now_ns if self._start_ns is None else self._start_ns
        return start + self.commands[self._next].stamp_ns - self._t0

    def poll(self, now_ns: int) -> UserCommand:
        if self._start_ns is None:
            self._start_ns = now_ns
        due: list[UserCommand] = []
        while not self.finished and self.commands[self._next].stamp_ns - self._t0 <= now_ns - self._start_ns:
            due.append(self.commands[self._next])
            self._next += 1
        if not due and self.finished:  # the recording is over: the operator lets go
            return UserCommand(mode=self._last.mode, source=self.name, mode_switches=self._last.mode_switches)
        if not due:
            return msgspec.structs.replace(self._last, gripper="none", active=self._last.twist != ZERO_TWIST)
        newest = due[-1]
        gripper = next((c.gripper for c in reversed(due) if c.gripper != "none"), "none")
        cmd = msgspec.structs.replace(
            newest, seq=0, stamp_ns=0, state_seq=0, source=self.name, gripper=gripper, active=any(c.active for c in due)
        )
        self._last = cmd
        return cmd
