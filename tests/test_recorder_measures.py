"""The replay of recorded messages into the orchestrator's TrialLog (services/recorder/measures.py)
and the tables written from it (services/recorder/tables.py), on hand-made streams."""

from __future__ import annotations

import csv
import io
import time

import pytest

from common import codec, keys
from common import messages as m
from common.keys import Topic
from common.measures import TrialLog
from services.recorder.measures import TrialReplay, recorded_trials
from services.recorder.recording import Recorder
from services.recorder.segments import create_segment
from services.recorder.tables import SURVEY_COLUMNS, TRIAL_COLUMNS, survey_rows, write_surveys, write_trials

MOVE = (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)


class Stream:
    """A lockstep-like stream: states with seqs and stamps, each answered by a command."""

    def __init__(self) -> None:
        self.msgs: list[m.Message] = []
        self.seq = 0
        self.cmd_seq = 0

    def event(
        self,
        kind: str,
        trial_id: int,
        obj: str = "B",
        attempt: int = 0,
        success: bool | None = None,
        stamp: int | None = None,
    ) -> m.TrialEvent:
        e = m.TrialEvent(
            kind=kind,
            trial_id=trial_id,
            object=obj,
            alpha=0.5,
            condition="goal",
            round=2,
            attempt=attempt,
            success=success,
            stamp_ns=stamp if stamp is not None else 1000 + trial_id,
        )
        self.msgs.append(e)
        return e

    def state(self, trial_id: int) -> m.RobotState:
        self.seq += 1
        s = m.RobotState(seq=self.seq, stamp_ns=self.seq * 10_000_000, trial_id=trial_id)
        self.msgs.append(s)
        return s

    def cmd(self, state: m.RobotState, active: bool = False, append: bool = True) -> m.UserCommand:
        self.cmd_seq += 1
        c = m.UserCommand(
            seq=self.cmd_seq,
            state_seq=state.seq,
            stamp_ns=state.stamp_ns,
            active=active,
            twist=MOVE if active else m.ZERO_TWIST,
        )
        if append:
            self.msgs.append(c)
        return c

    def grasp(self, state: m.RobotState, outcome: str, obj: str = "B") -> m.GraspEvent:
        g = m.GraspEvent(outcome=outcome, object=obj, trial_id=state.trial_id, stamp_ns=state.stamp_ns, grasp="top")
        self.msgs.append(g)
        return g

    def ticks(self, trial_id: int, n: int, active_from: int = 2) -> list[m.RobotState]:
        out = []
        for i in range(n):
            s = self.state(trial_id)
            self.cmd(s, active=i >= active_from)
            out.append(s)
        return out


def replay(msgs, **kw) -> TrialReplay:
    r = TrialReplay(**kw)
    for msg in msgs:
        r.feed(msg)
    r.finish()
    return r


def test_in_causal_order_the_replay_is_the_orchestrators_trial_log():
    st = Stream()
    st.ticks(0, 3)  # before any trial: ignored
    st.event("trial_start", 1)
    st.event("trial_start", 1)  # the same announcement repeated
    st.ticks(0, 2)  # the simulator not yet reset into trial 1
    log = TrialLog("B", 0.5)
    states = st.ticks(1, 10)
    s = st.state(1)
    st.grasp(s, "success")
    st.cmd(s)
    st.event("trial_end", 1, success=True)
    for msg in st.msgs[st.msgs.index(states[0]) :]:  # what the orchestrator feeds, in this order
        if isinstance(msg, m.RobotState):
            log.on_state(msg)
        elif isinstance(msg, m.UserCommand):
            log.on_user(msg)
        elif isinstance(msg, m.GraspEvent):
            log.on_grasp(msg)
    r = replay(st.msgs)
    assert [t.measures for t in r.trials] == [log.measures()]
    t = r.trials[0]
    assert (t.condition, t.round, t.trial_ids, t.complete) == ("goal", 2, (1,), True)
    assert t.measures.input_ticks == 10 and t.measures.time_to_grasp_s == 0.1


def test_commands_count_by_the_state_they_answer_not_by_arrival():
    st = Stream()
    st.event("trial_start", 1)
    old = st.state(0)
    late_old = st.cmd(old, append=False)  # answers a state before the reset, arrives after it
    first = m.RobotState(seq=st.seq + 1, stamp_ns=(st.seq + 1) * 10_000_000, trial_id=1)
    st.seq += 1
    early = st.cmd(first)  # arrives before the state it answers
    st.msgs.append(first)
    st.msgs.append(late_old)
    st.ticks(1, 5)
    s = st.state(1)
    st.cmd(s)  # answers the success state, recorded before the grasp event
    st.grasp(s, "success")
    st.event("trial_end", 1, success=True)
    r = replay(st.msgs, trace=True)
    counted = {seq for _, seq in r.fed}
    assert early.seq in counted and late_old.seq not in counted
    assert r.trials[0].measures.input_ticks == 6  # the first state's answer and the 5 ticks


def test_attempts_failures_timeouts_and_skips():
    st = Stream()
    st.event("trial_start", 1)
    st.ticks(1, 4)
    st.grasp(st.state(1), "failure")  # a failed grasp: the orchestrator starts attempt 1
    st.event("trial_start", 2, attempt=1)
    st.ticks(2, 4)  # this attempt runs out of time: no message says so
    st.event("trial_start", 3, attempt=2)
    st.ticks(3, 4)
    s = st.state(3)
    st.grasp(s, "success")
    st.event("trial_end", 3, attempt=2, success=True)
    st.event("trial_start", 4, obj="C")
    for attempt in range(4):
        if attempt:
            st.event("trial_start", 4 + attempt, obj="C", attempt=attempt)
        st.ticks(4 + attempt, 2)
        st.grasp(st.state(4 + attempt), "failure", obj="C")
    st.event("skip", 7, obj="C", attempt=4, success=False)
    trials = replay(st.msgs).trials
    assert [(t.measures.object, t.measures.success, t.measures.failures, t.trial_ids) for t in trials] == [
        ("B", True, 2, (1, 2, 3)),
        ("C", False, 4, (4, 5, 6, 7)),
    ]
    assert trials[0].measures.input_ticks == 12  # every attempt's ticks


def test_a_success_recorded_after_the_trial_end_still_counts():
    st = Stream()
    st.event("trial_start", 1)
    st.ticks(1, 3)
    s = st.state(1)
    st.event("trial_end", 1, success=True)
    st.ticks(1, 2)  # after the end: nothing of this is the trial's
    st.grasp(s, "success")
    t = replay(st.msgs).trials[0]
    assert t.measures.success and t.complete and t.measures.input_ticks == 3


def test_gaps_and_unfinished_trials():
    st = Stream()
    st.event("trial_start", 1)
    st.ticks(1, 3)
    r = TrialReplay()
    for msg in st.msgs:
        r.feed(msg)
    r.gap()  # a recorder restart inside the trial
    for msg in [
        st.grasp(st.state(1), "success"),
        st.event("trial_end", 1, success=True),
        st.event("trial_start", 2, obj="C"),
    ]:
        r.feed(msg)
    r.feed(st.event("trial_start", 2, obj="C", stamp=99))  # a restarted orchestrator: a new announcement
    trials = r.finish()
    assert [(t.measures.object, t.complete) for t in trials] == [("B", False)]
    assert r.unfinished == 2  # the C that never ended, twice


@pytest.mark.skipif(not hasattr(m, "ParticipantInfo"), reason="no ParticipantInfo message on this rig")
def test_participant_info_names_the_participant_and_the_seed():
    st = Stream()
    st.msgs.append(m.ParticipantInfo(participant="P09", condition="goal", alphas=[0.0, 0.5], seed=42))
    st.event("trial_start", 1)
    st.ticks(1, 2)
    st.grasp(st.state(1), "success")
    st.event("trial_end", 1, success=True)
    t = replay(st.msgs, participant="fallback").trials[0]
    assert t.participant == "P09" and t.measures.seed == 42


def _recording(tmp_path, msgs_by_topic: list[tuple[Topic, m.Message]]):
    path, n, f = create_segment(tmp_path, "T1")
    rec = Recorder(f, "tables", "T1", n)
    for topic, msg in msgs_by_topic:
        rec.on_sample(keys.key("tables", topic), codec.encode(msg), time.time_ns())
    rec.finish()
    return path


def test_the_trials_table(tmp_path):
    st = Stream()
    st.event("trial_start", 1)
    st.ticks(1, 4)
    st.grasp(st.state(1), "success")
    st.event("trial_end", 1, success=True)
    topic_of = {
        m.TrialEvent: Topic.TRIAL_EVENT,
        m.RobotState: Topic.ROBOT_STATE,
        m.UserCommand: Topic.USER_COMMAND,
        m.GraspEvent: Topic.GRASP_EVENT,
    }
    path = _recording(tmp_path, [(topic_of[type(x)], x) for x in st.msgs])
    buf = io.StringIO()
    assert write_trials(buf, recorded_trials([path])) == 1
    rows = list(csv.DictReader(io.StringIO(buf.getvalue())))
    assert tuple(rows[0]) == TRIAL_COLUMNS
    row = rows[0]
    assert (
        row["participant"],
        row["condition"],
        row["round"],
        row["alpha"],
        row["object"],
        row["success"],
        row["failures"],
        row["input_ticks"],
        row["time_to_correct_goal_s"],
        row["trial_ids"],
        row["complete"],
    ) == ("T1", "goal", "2", "0.5", "B", "true", "0", "4", "", "1", "true")


def test_the_survey_table(tmp_path):
    rows = [{"participant": "P1", "condition": "none", "alpha": 0.25, "item": "sus1", "response": 4, "round": 1}]
    buf = io.StringIO()
    if hasattr(m, "SurveyResponse"):
        answer = m.SurveyResponse(participant="P1", condition="none", alpha=0.5, round=2, item="pred1", response=5)
        path = _recording(tmp_path, [(Topic.SURVEY, answer), (Topic.ROBOT_STATE, m.RobotState())])
        recorded = survey_rows([path])
        assert recorded == [answer]
        rows += recorded
    assert write_surveys(buf, rows) == len(rows)
    got = list(csv.DictReader(io.StringIO(buf.getvalue())))
    assert tuple(got[0]) == SURVEY_COLUMNS
    assert got[0] == {"participant": "P1", "condition": "none", "alpha": "0.25", "item": "sus1", "response": "4"}
    if len(got) > 1:
        assert got[1] == {"participant": "P1", "condition": "none", "alpha": "0.5", "item": "pred1", "response": "5"}
