"""What one participant did and saw, read from its recording (``rig fit``'s data).

An attempt is one trial id: the states the operator answered (from the simulator's reset into
it), the command answering each (by ``state_seq``), and the HologramScenes its headset got, each
placed where the lockstep rig applies it: the changes for the plan answering state k right after
state k (``HologramScene.state_seq``), a keyframe (``state_seq`` 0) after the newest state before
it in the recording. The trial's TrialEvent gives the object, the condition, alpha and the seed.

A recording none of whose UserCommands names a state (``state_seq`` 0 throughout: a live source,
``rig session``) is a real-time one: its states and holograms are taken in the order the
recorder logged them, and each state's command is the one in force over its tick
(``rig/fit_realtime.py``); the attempt says so (``realtime``). Which path a recording takes is
decided by that alone, per recording.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from common.keys import Topic
from common.messages import (
    HologramScene,
    ParticipantInfo,
    RobotState,
    TrialEvent,
    UserCommand,
)
from rig.fit_realtime import commands_in_force
from services.recorder.read import messages
from services.recorder.segments import expand_recordings

__all__ = ["Attempt", "FitDataError", "Participant", "read_participants"]


class FitDataError(ValueError):
    """A recording ``rig fit`` cannot use; the message names the file."""


@dataclass
class Attempt:
    """One trial id of a participant: ``steps`` in the order the operator lived them, each a
    RobotState (to answer, with ``commands[state.seq]`` what was answered) or a HologramScene."""

    trial_id: int
    object: str
    condition: str
    alpha: float
    seed: int | None
    steps: list[RobotState | HologramScene] = field(default_factory=list)
    commands: dict[int, UserCommand] = field(default_factory=dict)
    realtime: bool = False  # commands by time, not by state_seq (module docstring)

    @property
    def states(self) -> list[RobotState]:
        return [s for s in self.steps if isinstance(s, RobotState)]


@dataclass
class Participant:
    name: str
    condition: str
    attempts: list[Attempt]
    source: str
    seed: int | None = None  # ParticipantInfo.seed: a simulated participant's draw (Population.draw)

    @property
    def ticks(self) -> int:
        return sum(len(a.states) for a in self.attempts)


_TOPICS = [
    "/" + t.value
    for t in (Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.HOLOGRAMS, Topic.TRIAL_EVENT, Topic.PARTICIPANT)
]


def _read(paths: list[Path], name: str) -> Participant:
    starts: dict[int, TrialEvent] = {}
    states: dict[int, list[RobotState]] = {}
    commands: dict[
        tuple[int, int], UserCommand
    ] = {}  # by the (seq, stamp) of the state answered: seqs restart with a rig
    holograms: list[tuple[int, int, HologramScene]] = []  # (after state seq, file order, scene)
    live: list[tuple[int, UserCommand]] = []  # (log time, command) of the commands naming no state
    logged: dict[int, int] = {}  # id of a state or hologram message -> its log time (real time)
    newest_seq, participant, seed = 0, name, None
    for order, (rec, msg) in enumerate(messages(paths, _TOPICS), 1):
        if isinstance(msg, RobotState):
            states.setdefault(msg.trial_id, []).append(msg)
            newest_seq = max(newest_seq, msg.seq)
            logged[id(msg)] = rec.log_time
        elif isinstance(msg, UserCommand):
            if msg.state_seq:
                commands[(msg.state_seq, msg.stamp_ns)] = msg
            else:
                live.append((rec.log_time, msg))
        elif isinstance(msg, HologramScene):
            holograms.append((msg.state_seq or newest_seq, order, msg))
            logged[id(msg)] = rec.log_time
        elif isinstance(msg, TrialEvent) and msg.kind == "trial_start" and msg.object:
            starts[msg.trial_id] = msg
        elif isinstance(msg, ParticipantInfo):
            participant, seed = msg.participant or participant, msg.seed
    if not starts:
        raise FitDataError(f"{paths[0]}: no trial_start events (not a study recording?)")
    if not commands and live:
        return _realtime(paths, participant, seed, starts, states, holograms, live, logged)
    attempts = []
    by_trial: dict[int, list[tuple[int, int, HologramScene]]] = {}
    for h in holograms:
        by_trial.setdefault(h[2].trial_id, []).append(h)
    for trial_id, start in sorted(starts.items()):
        seen = sorted({s.seq: s for s in states.get(trial_id, [])}.values(), key=lambda s: s.seq)
        seen = [s for s in seen if (s.seq, s.stamp_ns) in commands]  # a state nobody answered (the end) is no decision
        if not seen:
            continue
        first = seen[0].seq
        keyed: list[tuple[int, int, RobotState | HologramScene]] = [(s.seq, 0, s) for s in seen]
        keyed += [(max(after, first), 1 + o, h) for after, o, h in by_trial.get(trial_id, [])]
        keyed.sort(key=lambda k: (k[0], k[1]))
        attempt = Attempt(
            trial_id,
            start.object or "",
            start.condition,
            float(start.alpha or 0.0),
            start.seed,
            [k[2] for k in keyed],
            {s.seq: commands[(s.seq, s.stamp_ns)] for s in seen},
        )
        attempts.append(attempt)
    if not attempts:
        raise FitDataError(
            f"{paths[0]}: no attempt has commands answering its states (UserCommand.state_seq), "
            "and no command of a live source to time them by either"
        )
    return _participant(paths, participant, seed, attempts)


def _participant(paths: list[Path], name: str, seed: int | None, attempts: list[Attempt]) -> Participant:
    conditions = {a.condition for a in attempts}
    if len(conditions) != 1:
        raise FitDataError(
            f"{paths[0]}: attempts of several conditions ({', '.join(sorted(conditions))}): "
            "one participant per recording"
        )
    return Participant(name, conditions.pop(), attempts, str(paths[0]), seed)


def _realtime(
    paths: list[Path],
    name: str,
    seed: int | None,
    starts: dict[int, TrialEvent],
    states: dict[int, list[RobotState]],
    holograms: list[tuple[int, int, HologramScene]],
    live: list[tuple[int, UserCommand]],
    logged: dict[int, int],
) -> Participant:
    """The attempts of a real-time recording (module docstring)."""
    live.sort(key=lambda c: c[0])
    command_times, cmds = [t for t, _ in live], [c for _, c in live]
    attempts = []
    for trial_id, start in sorted(starts.items()):
        seen = sorted({s.seq: s for s in states.get(trial_id, [])}.values(), key=lambda s: logged[id(s)])
        if len(seen) < 2:
            continue
        in_force = commands_in_force([logged[id(s)] for s in seen], command_times, cmds)
        steps: list[tuple[int, int, RobotState | HologramScene]] = [(logged[id(s)], 0, s) for s in seen]
        steps += [(max(logged[id(h)], steps[0][0]), 1, h) for _, _, h in holograms if h.trial_id == trial_id]
        steps.sort(key=lambda k: (k[0], k[1]))
        attempts.append(
            Attempt(
                trial_id,
                start.object or "",
                start.condition,
                float(start.alpha or 0.0),
                start.seed,
                [k[2] for k in steps],
                {s.seq: c for s, c in zip(seen, in_force)},
                realtime=True,
            )
        )
    if not attempts:
        raise FitDataError(
            f"{paths[0]}: a real-time recording (no UserCommand names a state) with no attempt of two or more states"
        )
    return _participant(paths, name, seed, attempts)


def read_participants(paths: Sequence[str | Path]) -> list[Participant]:
    """One Participant per recording (its segments together) of ``paths`` (files or folders)."""
    for p in paths:
        if not Path(p).exists():
            raise FitDataError(f"{p}: no such recording")
    groups = expand_recordings([Path(p) for p in paths])
    if not groups:
        raise FitDataError(f"{', '.join(map(str, paths))}: no MCAP recordings")
    return [_read(list(segs), Path(name).stem.removeprefix("participant-")) for name, segs in sorted(groups.items())]
