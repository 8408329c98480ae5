"""A real-time recording's commands put where the fit can read them (``rig fit``).

In a real-time recording (a person's: ``rig session``'s gamepad, keyboard or browser source) a
UserCommand names no state (``state_seq`` 0): the input publishes at its own rate and robot_sim
ticks at its own. The recorder's log time is the one clock both share, so each state k gets the
command in force when the arm took its next tick: the newest command logged before state k + 1
(the last state: before itself), carrying any gripper edge logged in between (an edge is in one
command only, and several commands can fall between two states). The operator's reaction to what
it saw is then the model's reaction delay, and when it decides the model's clock
(``rig/fit_replay.py``, ``RealtimeReplay``'s windows).
"""

from __future__ import annotations

import bisect

import msgspec

from common.messages import UserCommand

__all__ = ["commands_in_force"]

#: Before any command is logged in an attempt the hands are at rest.
_REST = UserCommand()


def commands_in_force(
    state_times: list[int], command_times: list[int], commands: list[UserCommand]
) -> list[UserCommand]:
    """For each state (its log time, ascending) the command in force over its tick (module
    docstring); ``command_times`` ascending, one per command."""
    out = []
    for k, t in enumerate(state_times):
        end = state_times[k + 1] if k + 1 < len(state_times) else t
        j = bisect.bisect_left(command_times, end)  # commands logged before ``end``
        cmd = commands[j - 1] if j else _REST
        i = bisect.bisect_left(command_times, t)
        edge = next((commands[m].gripper for m in range(i, j) if commands[m].gripper != "none"), "none")
        out.append(msgspec.structs.replace(cmd, gripper=edge) if edge != cmd.gripper else cmd)
    return out
