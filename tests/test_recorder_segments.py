"""One file per participant, and a restart never destroys it: a second recorder run for the same
participant writes the next segment, and the reader and the measures take all segments in order."""

from __future__ import annotations

import hashlib
import signal
import time
from pathlib import Path

import pytest

from common import messages as m
from common.keys import Topic
from services.recorder.measures import recorded_trials
from services.recorder.read import SegmentInfo, messages, read_recording
from services.recorder.segments import (
    check_participant,
    create_segment,
    expand_recordings,
    parse_segment,
    segment_path,
    segments_of,
)
from tests.conftest import spawned, wait_for


def test_segment_names_and_order(tmp_path):
    assert segment_path(tmp_path, "P1").name == "participant-P1.mcap"
    assert segment_path(tmp_path, "P1", 3).name == "participant-P1.3.mcap"
    assert parse_segment(Path("participant-P1.mcap")) == ("P1", 1)
    assert parse_segment(Path("x/participant-P_1-b.12.mcap")) == ("P_1-b", 12)
    assert parse_segment(Path("trial.mcap")) is None
    for bad in ("", "P.1", "../x", "a b"):
        with pytest.raises(ValueError, match="participant"):
            check_participant(bad)
    made = []
    for _ in range(11):
        path, n, f = create_segment(tmp_path, "P1")
        f.close()
        made.append((path.name, n))
    assert made[:3] == [("participant-P1.mcap", 1), ("participant-P1.2.mcap", 2), ("participant-P1.3.mcap", 3)]
    create_segment(tmp_path, "P10")[2].close()  # another participant whose id starts alike
    assert [p.name for p in segments_of(tmp_path, "P1")] == [name for name, _ in made]  # 10 after 9, not after 1
    groups = expand_recordings([tmp_path / "participant-P1.3.mcap"])
    assert list(groups) == ["P1"] and [p.name for p in groups["P1"]] == [name for name, _ in made]
    assert set(expand_recordings([tmp_path])) == {"P1", "P10"}
    with pytest.raises(FileNotFoundError):
        expand_recordings([tmp_path / "participant-P9.mcap"])


def _run_trial(pubs, trial_id: int, obj: str) -> None:
    pubs[Topic.TRIAL_EVENT].put(
        m.TrialEvent(kind="trial_start", trial_id=trial_id, object=obj, alpha=0.5, condition="none", round=trial_id)
    )
    stamp = trial_id * 10_000_000_000
    for i in range(20):
        stamp += 10_000_000
        state = pubs[Topic.ROBOT_STATE].put(m.RobotState(trial_id=trial_id, stamp_ns=stamp))
        if i == 19:
            pubs[Topic.GRASP_EVENT].put(m.GraspEvent(outcome="success", object=obj, trial_id=trial_id, stamp_ns=stamp))
        pubs[Topic.USER_COMMAND].put(
            m.UserCommand(
                active=5 < i < 15,
                twist=(0.1, 0, 0, 0, 0, 0) if 5 < i < 15 else m.ZERO_TWIST,
                state_seq=state.seq,
                stamp_ns=stamp,
            )
        )
        time.sleep(0.001)
    pubs[Topic.TRIAL_EVENT].put(
        m.TrialEvent(
            kind="trial_end", trial_id=trial_id, object=obj, alpha=0.5, condition="none", round=trial_id, success=True
        )
    )


def _ends(path: Path) -> list[int]:
    return [e.trial_id for _, e in messages([path], ["/study/trial_event"]) if e.kind == "trial_end"]


@pytest.mark.timeout(120)
def test_a_restart_writes_a_new_segment_and_the_reader_takes_both_in_order(rig, endpoint, make_node, tmp_path):
    study = make_node("study")
    alive = study.watch_alive()
    pubs = {
        t: study.publisher(t, block=True)
        for t in (Topic.TRIAL_EVENT, Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.GRASP_EVENT)
    }
    out = tmp_path / "rec"
    args = (
        "--rig",
        rig,
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--out",
        str(out),
        "--participant",
        "P03",
    )
    paths = []
    for run, (how, obj) in enumerate([(signal.SIGKILL, "A"), (signal.SIGTERM, "B")], start=1):
        with spawned("services.recorder", *args) as recorder:
            line = recorder.stdout.readline().decode()
            assert line.startswith("recorder: recording "), recorder.stderr.read().decode()
            paths.append(Path(line.split("recording ", 1)[1].strip()))
            assert wait_for(lambda: "recorder" in alive, 20.0)
            assert all(pub.wait_matched(10.0) for pub in pubs.values())
            _run_trial(pubs, run, obj)
            assert wait_for(lambda: _ends(paths[-1]) == [run], 10.0, every=0.05)
            if run == 1:
                first_bytes = hashlib.sha256(paths[0].read_bytes()).hexdigest()
            recorder.send_signal(how)
            code = recorder.wait(timeout=15.0)
            assert code == (-signal.SIGKILL if how == signal.SIGKILL else 0)
        assert wait_for(lambda: "recorder" not in alive, 10.0)  # its token is gone before the restart
    assert paths == [out / "participant-P03.mcap", out / "participant-P03.2.mcap"]
    assert hashlib.sha256(paths[0].read_bytes()).hexdigest() == first_bytes  # the first segment is untouched
    assert segments_of(out, "P03") == paths

    infos: list[SegmentInfo] = []
    recs = list(read_recording(segments_of(out, "P03"), infos=infos))
    assert [i.complete for i in infos] == [False, True]  # killed, then finished
    assert [i.metadata["sc.recording"]["segment"] for i in infos] == ["1", "2"]
    segs = [r.segment for r in recs]
    assert segs == sorted(segs) and set(segs) == {0, 1}  # all of the first segment, then all of the second
    states = [r.log_time for r in recs if r.topic == "/robot/state"]
    assert states == sorted(states)
    trials = recorded_trials(expand_recordings([out])["P03"])
    assert [(t.participant, t.measures.object, t.round, t.trial_ids, t.complete) for t in trials] == [
        ("P03", "A", 1, (1,), True),
        ("P03", "B", 2, (2,), True),
    ]
    # 20 states, each answered; the answer to the success state comes after the success: 19 ticks
    assert all(t.measures.success and t.measures.input_ticks == 19 for t in trials)


@pytest.mark.parametrize("flags,named", [(["--participant", "P.1"], "participant"), (["--flush-s", "0"], "flush-s")])
def test_bad_flags_exit_2_naming_the_flag(tmp_path, flags, named):
    args = ["--out", str(tmp_path / "rec"), "--participant", "P1", *flags]
    with spawned("services.recorder", *args) as recorder:
        assert recorder.wait(timeout=30.0) == 2
        assert named in recorder.stderr.read().decode()
    assert not (tmp_path / "rec").exists() or not any((tmp_path / "rec").iterdir())
