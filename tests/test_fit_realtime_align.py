"""rig/fit_realtime.py: each state's command in a real-time recording is the one in force over its
tick, and a gripper edge between two states is kept (an edge is in one command only)."""

from __future__ import annotations

from common.messages import UserCommand
from rig.fit_realtime import commands_in_force


def _cmd(x: float, gripper: str = "none") -> UserCommand:
    return UserCommand(twist=(x, 0.0, 0.0, 0.0, 0.0, 0.0), gripper=gripper, active=bool(x) or gripper != "none")  # type: ignore[arg-type]


def test_each_state_gets_the_newest_command_before_the_next_state_with_its_edges():
    states = [100, 200, 300, 400]
    times = [50, 150, 160, 170, 250, 390]
    cmds = [_cmd(0.01), _cmd(0.02), _cmd(0.0, "close"), _cmd(0.03), _cmd(0.04), _cmd(0.05)]
    got = commands_in_force(states, times, cmds)
    assert [c.twist[0] for c in got] == [0.03, 0.04, 0.05, 0.05]
    assert [c.gripper for c in got] == ["close", "none", "none", "none"]  # the close once, at its tick


def test_before_any_command_the_hands_are_at_rest():
    got = commands_in_force([100, 200], [500], [_cmd(0.02, "open")])
    assert [c.twist for c in got] == [UserCommand().twist] * 2 and [c.gripper for c in got] == ["none", "none"]
