"""Reading a recording that its writer never finished (services/recorder/read.py): cut anywhere,
it opens and yields every message flushed before the cut, in order, and nothing half-written;
what the mcap package itself does with such a file; recover() makes a finished copy."""

from __future__ import annotations

import io
import time

import pytest
from mcap.reader import NonSeekingReader, make_reader

from common import codec, keys
from common import messages as m
from common.keys import Topic
from services.recorder.read import SegmentInfo, main, messages, read_recording, recover
from services.recorder.recording import Recorder
from services.recorder.segments import create_segment

RIG = "reading"


def _unfinished(tmp_path, flushes: int = 5, per_flush: int = 40) -> tuple:
    """A segment written in ``flushes`` flushed batches plus an unflushed one, never finished:
    its bytes, the file size after each flush, and the states of each batch."""
    path, n, f = create_segment(tmp_path / "src", "R1")
    rec = Recorder(f, RIG, "R1", n)
    rec.flush()
    sizes, batches, seq = [path.stat().st_size], [], 0
    for batch in range(flushes + 1):
        states = []
        for _ in range(per_flush):
            seq += 1
            state = m.RobotState(seq=seq, stamp_ns=seq * 10_000_000, tick=seq, q=[0.1 * batch] * 7)
            rec.on_sample(keys.key(RIG, Topic.ROBOT_STATE), codec.encode(state), time.time_ns())
            states.append(state)
        batches.append(states)
        if batch < flushes:
            rec.flush()
            sizes.append(path.stat().st_size)
    f.flush()  # the open chunk stays in the writer: what a SIGKILL would lose
    return path.read_bytes(), sizes, batches


def test_a_cut_anywhere_yields_exactly_the_messages_flushed_before_it(tmp_path):
    data, sizes, batches = _unfinished(tmp_path)
    step = max(1, (len(data) - sizes[0]) // 150)
    cuts = sorted(set(range(0, len(data) + 1, step)) | set(sizes) | {s - 1 for s in sizes} | {len(data)})
    for cut in cuts:
        part = tmp_path / "cut.mcap"
        part.write_bytes(data[:cut])
        infos: list[SegmentInfo] = []
        got = [msg for _, msg in messages([part], ["/robot/state"], infos)]
        flushed = sum(1 for s in sizes[1:] if s <= cut)  # batches whose flush is wholly in the file
        # ... and the next one if only its message index (written after the chunk) was cut: a
        # chunk is all or nothing
        allowed = [[s for b in batches[:k] for s in b] for k in (flushed, min(flushed + 1, len(sizes) - 1))]
        assert got in allowed, cut
        assert not infos[0].complete
        if cut >= sizes[0]:
            assert infos[0].metadata["sc.recording"]["participant"] == "R1"


def test_what_the_mcap_package_does_with_an_unfinished_file(tmp_path):
    data, sizes, batches = _unfinished(tmp_path)
    flushed = [s for b in batches[:-1] for s in b]
    with pytest.raises(Exception):  # the seeking reader wants the footer first
        list(make_reader(io.BytesIO(data)).iter_messages())
    with pytest.raises(Exception):  # log-time order reads everything before yielding anything
        list(NonSeekingReader(io.BytesIO(data)).iter_messages())
    got = []
    with pytest.raises(Exception):  # file order yields the complete chunks, then stops at the cut
        for _, channel, message in NonSeekingReader(io.BytesIO(data)).iter_messages(log_time_order=False):
            if channel.topic == "/robot/state":
                got.append(message.sequence)
    assert got == [s.seq for s in flushed]


def test_recover_writes_a_finished_copy_of_the_segments(tmp_path, capsys):
    data, sizes, batches = _unfinished(tmp_path)
    first = tmp_path / "participant-R1.mcap"
    first.write_bytes(data)
    path, n, f = create_segment(tmp_path, "R1")
    rec = Recorder(f, RIG, "R1", n)
    rec.on_sample(
        keys.key(RIG, Topic.TRIAL_EVENT), codec.encode(m.TrialEvent(kind="round_start", seq=1)), time.time_ns()
    )
    rec.finish()
    out = tmp_path / "recovered.mcap"
    assert main([str(first), "--recover", str(out)]) == 0  # a segment stands for all of its participant's
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and '"complete": false' in lines[0] and '"complete": true' in lines[1]
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        got = [
            (channel.topic, message.sequence)
            for _, channel, message in reader.iter_messages(log_time_order=False)
            if not channel.topic.endswith("_3d")
        ]
    flushed = [("/robot/state", s.seq) for b in batches[:-1] for s in b]
    assert got == flushed + [("/study/trial_event", 1)]
    assert [msg for _, msg in messages([out])] == [msg for _, msg in messages([first, path])]
    assert list(read_recording([out]))[0].segment == 0
    with pytest.raises(FileExistsError):
        recover([first], out)


def test_reading_some_topics_gives_what_the_mcap_package_reads_of_them(tmp_path):
    """read_segment passes over the messages of other topics unparsed (and the message indexes):
    on a finished recording of several channels mixed in each chunk, the messages of the topics
    asked for are exactly mcap's own reader's, field by field, in file order; and all topics."""
    path, n, f = create_segment(tmp_path, "R2")
    rec = Recorder(f, RIG, "R2", n, chunk_size=4096)  # small chunks: many, each with every channel
    for seq in range(1, 301):
        state = m.RobotState(seq=seq, stamp_ns=seq * 10_000_000, tick=seq, q=[0.01 * seq] * 7)
        rec.on_sample(keys.key(RIG, Topic.ROBOT_STATE), codec.encode(state), time.time_ns())
        rec.on_sample(
            keys.key(RIG, Topic.USER_COMMAND),
            codec.encode(m.UserCommand(seq=seq, stamp_ns=state.stamp_ns)),
            time.time_ns(),
        )
        if seq % 50 == 0:
            rec.on_sample(
                keys.key(RIG, Topic.GRASP_EVENT),
                codec.encode(m.GraspEvent(seq=seq, stamp_ns=state.stamp_ns, outcome="failure", object="A")),
                time.time_ns(),
            )
    rec.finish()
    with open(path, "rb") as fh:
        theirs = [
            (c.topic, msg.log_time, msg.publish_time, msg.sequence, msg.data)
            for _, c, msg in NonSeekingReader(fh).iter_messages(log_time_order=False)
        ]
    for topics in (["/robot/grasp_event"], ["/robot/state", "/robot/grasp_event"], None):
        ours = [(r.topic, r.log_time, r.publish_time, r.sequence, r.data) for r in read_recording([path], topics)]
        assert ours == [t for t in theirs if topics is None or t[0] in topics], topics
    assert sum(t[0] == "/robot/grasp_event" for t in theirs) == 6
