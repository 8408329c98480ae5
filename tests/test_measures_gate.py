"""common.measures.CommandGate: which UserCommands are a trial's, by what they answer, whatever the
order in which the operator's and the robot's messages arrive (the live orchestrator and the
recorder's replay both count through it)."""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import given, settings, strategies as st

from common import messages as m
from common.measures import CommandGate, TrialLog

MOVE = (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
TURN = (0.0, 0.0, 0.0, 0.0, 0.0, 0.5)


def state(seq: int, trial_id: int) -> m.RobotState:
    return m.RobotState(seq=seq, stamp_ns=seq * 10_000_000, trial_id=trial_id)


def answer(s: m.RobotState, seq: int | None = None, **kw) -> m.UserCommand:
    return m.UserCommand(seq=seq or s.seq, state_seq=s.seq, stamp_ns=s.stamp_ns, **kw)


def grasp(s: m.RobotState, outcome: str) -> m.GraspEvent:
    return m.GraspEvent(outcome=outcome, object="B", trial_id=s.trial_id, stamp_ns=s.stamp_ns)


def counted(gate: CommandGate, msgs: list) -> list[int]:
    """Feed ``msgs`` (("start", trial_id) starts an attempt) and return the seqs counted, in order."""
    out: list[m.UserCommand] = []
    for msg in msgs:
        if isinstance(msg, tuple):
            gate.start(msg[1])
        elif isinstance(msg, m.RobotState):
            out += gate.on_state(msg)
        elif isinstance(msg, m.UserCommand):
            out += gate.on_user(msg)
        elif isinstance(msg, m.GraspEvent):
            gate.on_grasp(msg)
    out += gate.release_all()
    return [c.seq for c in out]


def test_the_answer_to_the_first_state_counts_even_when_it_arrives_before_it():
    pre, first, second = state(1, 0), state(2, 1), state(3, 1)
    assert counted(CommandGate(), [pre, ("start", 1), answer(pre), answer(first), first, answer(second), second]) == [
        2,
        3,
    ]


def test_the_answer_to_the_last_state_before_the_reset_never_counts():
    pre, first, second = state(1, 0), state(2, 1), state(3, 1)
    # it arrives after the first state of the trial, even after the second
    assert counted(CommandGate(), [("start", 1), pre, first, answer(pre), second, answer(first)]) == [2]
    assert counted(CommandGate(), [("start", 1), pre, first, second, answer(pre), answer(first)]) == [2]


def test_the_answer_to_the_success_state_never_counts_the_one_before_always_does():
    s1, s2, s3 = state(1, 1), state(2, 1), state(3, 1)
    for order in (
        [s1, answer(s1), s2, answer(s2), grasp(s2, "success"), s3],  # causal
        [s1, s2, answer(s1), answer(s2), grasp(s2, "success"), s3],  # s2's answer before its grasp event
        [s1, s2, grasp(s2, "success"), answer(s1), s3, answer(s2)],  # s1's answer after the success
        [s1, s2, answer(s1), grasp(s2, "success"), answer(s2)],
    ):  # the trial ends with s2's answer held
        assert counted(CommandGate(), [("start", 1), *order]) == [1], order


def test_an_attempt_ends_at_its_failure_and_the_next_one_starts_with_its_own_first_state():
    a1, a2, f = state(1, 1), state(2, 1), state(3, 1)  # attempt 1 fails at state 3
    after = state(4, 1)  # the simulator still in attempt 1 while the orchestrator announces attempt 2
    b1, b2 = state(5, 2), state(6, 2)
    msgs = [
        ("start", 1),
        a1,
        answer(a1),
        a2,
        answer(a2),
        f,
        grasp(f, "failure"),
        answer(f),
        after,
        ("start", 2),
        b1,
        answer(after),
        answer(b1),
        b2,
        answer(b2),
    ]
    assert counted(CommandGate(), msgs) == [1, 2, 5, 6]


def test_an_attempt_ends_at_its_timeout():
    states = [state(i, 1) for i in range(1, 8)]  # 10 ms apart: 0.035 s after the first: states 1-4
    msgs = [("start", 1)] + [x for s in states for x in (s, answer(s))]
    assert counted(CommandGate(max_attempt_s=0.035), msgs) == [1, 2, 3, 4]
    assert counted(CommandGate(), msgs) == list(range(1, 8))


def test_live_sources_count_by_arrival_within_the_attempt():
    s1, s2, s3 = state(1, 1), state(2, 1), state(3, 1)
    pad = lambda seq: m.UserCommand(seq=seq, source="gamepad")  # noqa: E731
    msgs = [("start", 1), pad(100), s1, pad(101), s2, pad(102), grasp(s2, "success"), pad(103), s3, pad(104)]
    assert counted(CommandGate(), msgs) == [101, 102]


def test_memory_is_bounded():
    gate = CommandGate(memory=50)
    gate.start(1)
    for i in range(1, 1001):
        gate.on_state(state(i, 1))
    for i in range(2000, 3000):  # answers to states not yet seen (a stalled simulator)
        gate.on_user(m.UserCommand(seq=i, state_seq=i))
    assert len(gate._states) == 50 and len(gate._held) == 50
    assert gate.on_user(answer(state(10, 1))) == []  # its state fell out of memory: not counted
    assert [c.seq for c in gate.on_user(answer(state(990, 1)))] == [990]


# --- any order of arrival gives the same trial ---------------------------------------------


@dataclass
class Run:
    robot: list  # what robot_sim publishes, in order (a start marker before each reset's first state)
    user: list[m.UserCommand]  # the operator's commands, in order


@st.composite
def runs(draw) -> Run:
    """A lockstep trial: a few states before the reset, attempts that fail (and run on a little
    while the next is announced), a last one that succeeds or runs out; every state answered
    (or, sometimes, not), some answers active, some pressing the gripper or switching mode."""
    robot: list = []
    user: list[m.UserCommand] = []
    seq = 0

    def tick(trial_id: int, outcome: str | None = None) -> None:
        nonlocal seq
        seq += 1
        s = state(seq, trial_id)
        robot.append(s)
        if outcome:
            robot.append(grasp(s, outcome))
        if draw(st.integers(0, 9)):  # 1 in 10 unanswered
            twist = draw(st.sampled_from([m.ZERO_TWIST, MOVE, TURN]))
            user.append(
                answer(
                    s,
                    seq=len(user) + 1,
                    twist=twist,
                    active=twist != m.ZERO_TWIST,
                    gripper=draw(st.sampled_from(["none"] * 8 + ["close", "open"])),
                    mode=draw(st.sampled_from(["position"] * 5 + ["rotation"])),
                )
            )

    for _ in range(draw(st.integers(0, 3))):
        tick(0)
    attempts = draw(st.integers(1, 3))
    for k in range(1, attempts + 1):
        robot.append(("start", k))
        n = draw(st.integers(1, 8))
        last = k == attempts
        end = "failure" if not last else draw(st.sampled_from(["success", None]))
        for i in range(n):
            tick(k, end if i == n - 1 else None)
        for _ in range(draw(st.integers(0, 3)) if not last or end is None else 0):
            tick(k)
    return Run(robot, user)


def _measures(run: Run, picks: list[bool], max_attempt_s: float | None):
    """Merge the two streams as ``picks`` says (True: the next robot message), feed a gate and a
    TrialLog as the orchestrator does, and return the counted seqs and the measures."""
    gate, log = CommandGate(max_attempt_s), TrialLog("B", 0.5)
    robot, user = list(run.robot), list(run.user)
    current, fed = 0, []
    picks = iter(picks)
    while robot or user:
        take_robot = bool(robot) and (not user or next(picks, True))
        msg = robot.pop(0) if take_robot else user.pop(0)
        released: list[m.UserCommand] = []
        if isinstance(msg, tuple):
            gate.start(msg[1])
            current = msg[1]
        elif isinstance(msg, m.RobotState):
            released = gate.on_state(msg)
            if msg.trial_id == current:
                log.on_state(msg)
        elif isinstance(msg, m.GraspEvent):
            gate.on_grasp(msg)
            if msg.trial_id == current:
                log.on_grasp(msg)
        else:
            released = gate.on_user(msg)
        for cmd in released:
            log.on_counted_user(cmd)
            fed.append(cmd.seq)
    for cmd in gate.release_all():
        log.on_counted_user(cmd)
        fed.append(cmd.seq)
    return fed, log.measures()


@settings(max_examples=300, deadline=None)
@given(runs(), st.lists(st.booleans(), max_size=80), st.sampled_from([None, 0.03]))
def test_any_arrival_order_gives_the_causal_orders_measures(run, picks, max_attempt_s):
    causal = _causal(run)
    assert _measures(run, picks, max_attempt_s) == _measures(causal, [], max_attempt_s)
    fed, _ = _measures(causal, [], max_attempt_s)
    # and what counts is what the rule says: answers to attempts' states before their end
    expected = []
    ends = {e.trial_id: e.stamp_ns for e in run.robot if isinstance(e, m.GraspEvent)}
    firsts: dict[int, int] = {}
    for s in run.robot:
        if isinstance(s, m.RobotState):
            firsts.setdefault(s.trial_id, s.stamp_ns)
    by_seq = {s.seq: s for s in run.robot if isinstance(s, m.RobotState)}
    for cmd in run.user:
        s = by_seq[cmd.state_seq]
        if s.trial_id == 0 or s.stamp_ns >= ends.get(s.trial_id, 1 << 62):
            continue
        if max_attempt_s is not None and (s.stamp_ns - firsts[s.trial_id]) * 1e-9 > max_attempt_s:
            continue
        expected.append(cmd.seq)
    assert fed == expected


def _causal(run: Run) -> Run:
    """The same run, each command right after the state it answers (and its grasp events)."""
    robot: list = []
    answers = {c.state_seq: c for c in run.user}
    for i, msg in enumerate(run.robot):
        robot.append(msg)
        nxt = run.robot[i + 1] if i + 1 < len(run.robot) else None
        last_of_state = isinstance(msg, (m.RobotState, m.GraspEvent)) and not isinstance(nxt, m.GraspEvent)
        if last_of_state:
            s = (
                msg
                if isinstance(msg, m.RobotState)
                else next(x for x in reversed(robot) if isinstance(x, m.RobotState))
            )
            if s.seq in answers:
                robot.append(answers[s.seq])
    return Run(robot, [])


def test_time_to_correct_goal_never_counts_a_belief_from_before_the_trials_first_state():
    """Inference is instructed a tick before the simulator resets, so its first belief of the
    new trial can answer (and be stamped as) the last state of the old one."""
    from common.messages import Belief, RobotState
    from common.measures import TrialLog

    log = TrialLog("B", 0.5)
    early = Belief(
        grasp_ids=[],
        grasp_probabilities=[],
        goal_ids=["A", "B"],
        goal_probabilities=[0.1, 0.9],
        most_likely_goal="B",
        inferred_goal="B",
        stamp_ns=990_000_000,
    )
    log.on_belief(early)  # before any state of the trial: nothing to measure from
    log.on_state(RobotState(stamp_ns=1_000_000_000))
    log.on_belief(early)  # stamped before the trial's first state
    assert log.measures().time_to_correct_goal_s is None
    log.on_belief(
        Belief(
            grasp_ids=[],
            grasp_probabilities=[],
            goal_ids=["A", "B"],
            goal_probabilities=[0.1, 0.9],
            most_likely_goal="B",
            inferred_goal="B",
            stamp_ns=1_250_000_000,
        )
    )
    assert log.measures().time_to_correct_goal_s == 0.25


def test_time_to_correct_goal_counts_the_belief_on_the_first_state_even_when_it_comes_before_that_state():
    """The belief answering the trial's first state comes from inference, the state from
    robot_sim: a subscriber may get the belief first (the recorder did, under load, while the
    orchestrator had the state first). Both must measure 0: the stamps decide, not the order."""
    from common.messages import Belief, RobotState
    from common.measures import TrialLog

    def belief(stamp_ns: int) -> Belief:
        return Belief(
            grasp_ids=[],
            grasp_probabilities=[],
            goal_ids=["A", "B"],
            goal_probabilities=[0.1, 0.9],
            most_likely_goal="B",
            inferred_goal="B",
            stamp_ns=stamp_ns,
        )

    first = RobotState(stamp_ns=1_000_000_000)
    state_first, belief_first = TrialLog("B", 0.5), TrialLog("B", 0.5)
    state_first.on_state(first)
    for b in (belief(990_000_000), belief(1_000_000_000), belief(1_010_000_000)):
        state_first.on_belief(b)
    for b in (belief(990_000_000), belief(1_000_000_000)):  # both before the state; the first answers the old trial
        belief_first.on_belief(b)
    belief_first.on_state(first)
    belief_first.on_belief(belief(1_010_000_000))
    assert state_first.measures().time_to_correct_goal_s == belief_first.measures().time_to_correct_goal_s == 0.0
