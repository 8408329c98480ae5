"""Recording files and the replay source: format round trip, damaged files, timing."""

from __future__ import annotations

import pytest

from common.messages import UserCommand
from services.input.replay import MAGIC, RecordingError, RecordWriter, ReplaySource, read_recording

MS = 1_000_000


def stream(n: int = 10, period_ms: int = 20, t0: int = 5_000 * MS) -> list[UserCommand]:
    """A recorded stream: +x for a while, a gripper close at record 4, seq/stamps as published."""
    return [
        UserCommand(
            seq=i + 1,
            stamp_ns=t0 + i * period_ms * MS,
            twist=(0.01 * i, 0, 0, 0, 0, 0),
            active=i > 0,
            gripper="close" if i == 4 else "none",
            source="gamepad",
            mode="angular" if i >= 8 else "position",
            mode_switches=1 if i >= 8 else 0,
            state_seq=i,
        )
        for i in range(n)
    ]


def test_recording_round_trips_every_field(tmp_path):
    path = tmp_path / "run.ucmd"
    with RecordWriter(path) as rec:
        for cmd in stream():
            rec.write(cmd)
    assert rec.count == 10
    assert path.read_bytes().startswith(MAGIC)
    assert list(read_recording(path)) == stream()


def test_a_truncated_last_record_is_dropped_and_the_rest_kept(tmp_path):
    path = tmp_path / "run.ucmd"
    with RecordWriter(path) as rec:
        for cmd in stream(5):
            rec.write(cmd)
    data = path.read_bytes()
    for cut in (1, 3, 10):  # inside the payload, inside the length prefix
        path.write_bytes(data[:-cut] if cut != 3 else data + b"\x00\x00\x01")
        got = list(read_recording(path))
        assert got == stream(5)[: 4 if cut != 3 else 5]


def test_a_corrupt_record_names_its_index(tmp_path):
    path = tmp_path / "run.ucmd"
    with RecordWriter(path) as rec:
        for cmd in stream(3):
            rec.write(cmd)
    data = bytearray(path.read_bytes())
    tag = data.rfind(b"UserCommand")
    data[tag + 10] = ord("X")  # the last record now claims to be a "UserCommanX"
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="record 2"):
        list(read_recording(path))
    path.write_bytes(b"not a recording")
    with pytest.raises(RecordingError, match="header"):
        list(read_recording(path))


def test_replay_keeps_the_recorded_timing_and_restamps():
    src = ReplaySource(stream(10, period_ms=20))
    start = 1_000 * MS
    got = []
    now = start
    while not src.finished:
        due = src.next_due_ns(now)
        assert due is not None and due >= start
        now = due
        cmd = src.poll(now)
        got.append((now - start, cmd))
    assert [t for t, _ in got] == [i * 20 * MS for i in range(10)]
    for (_, cmd), orig in zip(got, stream(10)):
        assert cmd.twist == orig.twist and cmd.gripper == orig.gripper and cmd.mode == orig.mode
        assert cmd.seq == 0 and cmd.stamp_ns == 0 and cmd.state_seq == 0 and cmd.source == "replay"
    assert src.next_due_ns(now) is None
    end = src.poll(now + 20 * MS)
    assert not end.active and end.twist == (0.0,) * 6 and end.mode == "angular" and end.mode_switches == 1


def test_a_slow_poller_loses_no_gripper_edge_and_a_fast_one_repeats_none():
    src = ReplaySource(stream(10, period_ms=20))
    src.poll(0)
    merged = src.poll(90 * MS)  # records 1-4 due at once
    assert merged.gripper == "close" and merged.twist[0] == pytest.approx(0.04)
    held = src.poll(95 * MS)  # nothing new due: the stick is held, no second close
    assert held.gripper == "none" and held.twist[0] == pytest.approx(0.04) and held.active


def test_an_empty_recording_is_an_error(tmp_path):
    path = tmp_path / "empty.ucmd"
    RecordWriter(path).close()
    with pytest.raises(ValueError, match="no commands"):
        ReplaySource(read_recording(path))
