"""The running study's context, for a service that restarts mid-study, and the record of a rig fault.

A service the launcher restarts (rig/launcher.py) comes back with nothing of the study in it:
the arbiter at its ``--alpha``, inference stamping beliefs with trial 0, robot_sim's clock and
numbering from zero. So before it acts it asks the study orchestrator, which answers on the
queryable ``sc/<rig>/study/context`` (``CONTEXT``) with a ``StudyContext``: the trial_start in
force (as announced: trial id, object, alpha, condition, its stamp), the round's alpha, the
condition, and robot_sim's clock and numbering as of the newest RobotState.
``recover(node)`` asks for up to ``SC_RECOVER_S`` seconds (an environment variable the launcher
sets to ``RESTART_RECOVER_S`` for a service it restarts; otherwise one short try, so a rig
started fresh, with no study yet, is not held up). None when no orchestrator answers.

``RigFault`` (published on ``sc/<rig>/study/rig_fault``, ``FAULT``, and recorded): the
orchestrator interrupted a trial because a service it needs went away; the trial is run again
from its start, so the interrupted run is the rig's fault and never a participant's failed grasp.

These live here rather than in common/messages.py and common/keys.py (no ``Topic``): a restart
is not part of the rig's data flow, and the recorder and the replay name them from here.
"""

from __future__ import annotations

import os
import time
from typing import Annotated, Callable

import msgspec
import zenoh

from common import codec
from common.keys import ROOT, check_rig
from common.messages import Condition, Message, ParticipantInfo, Probability, TrialEvent

__all__ = [
    "StudyContext",
    "RigFault",
    "CONTEXT",
    "FAULT",
    "context_key",
    "fault_key",
    "serve_context",
    "recover",
    "RECOVER_ENV",
    "RESTART_RECOVER_S",
    "RESTART_GAP",
    "continue_numbering",
]

#: Paths below ``sc/<rig>/``: the orchestrator's context queryable and the rig-fault records.
CONTEXT, FAULT = "study/context", "study/rig_fault"
#: Environment variable: how long (s) a starting service asks for the study's context.
RECOVER_ENV = "SC_RECOVER_S"
#: What the launcher sets it to for a service it restarts: long enough for the restarted
#: process's peers to reconnect to it (common/session.py: within about 0.5 s) on a loaded machine.
RESTART_RECOVER_S = 10.0
#: Without ``SC_RECOVER_S``: one try (a service started with the rig finds no study yet).
FIRST_START_S = 0.0
#: A restarted robot_sim continues this many ticks (1 s of message time at 100 Hz) and seqs
#: past the newest state the orchestrator saw: states the dead process published that the
#: orchestrator never got are not numbered twice, and the gap marks the restart.
RESTART_GAP = 100

Reason = Annotated[str, msgspec.Meta(max_length=500)]


class StudyContext(Message, frozen=True, kw_only=True):
    """What a restarted service needs of the running study (served, never published).

    ``trial``: the trial_start in force (None between trials). ``alpha``: the round's
    arbitration factor (None: no round set it). ``condition``: the participant's;
    ``participant``: the study's record of them (the simulated operator is drawn from it). ``state_seq``,
    ``tick``, ``state_stamp_ns``: the newest RobotState's seq, tick and stamp (robot_sim continues
    from them: the rig's clock and numbering never go back); 0 before any."""

    trial: TrialEvent | None = None
    alpha: Probability | None = None
    condition: Condition = "none"
    participant: ParticipantInfo | None = None
    state_seq: int = 0
    tick: int = 0
    state_stamp_ns: int = 0


class RigFault(Message, frozen=True, kw_only=True):
    """A trial interrupted by the rig: ``service`` went away (or did not answer: ``reason``)
    during the trial of ``object`` in ``round`` at ``alpha``, whose attempts so far had
    ``trial_ids`` (the last one interrupted) and ``attempt`` failed grasps. Published once the
    rig is whole again, right before the trial is run again from its start; the failures of the
    interrupted run are not the participant's and are discarded with it."""

    trial_ids: list[int]
    round: int = 0
    object: str | None = None
    alpha: Probability | None = None
    condition: Condition = "none"  # the participant's
    attempt: int = 0
    service: str = ""
    reason: Reason = ""
    fault_ns: int = 0  # wall clock when the orchestrator saw it


def context_key(rig: str) -> str:
    return f"{ROOT}/{check_rig(rig)}/{CONTEXT}"


def fault_key(rig: str) -> str:
    return f"{ROOT}/{check_rig(rig)}/{FAULT}"


def serve_context(session: zenoh.Session, rig: str, current: Callable[[], StudyContext]) -> zenoh.Queryable:
    """Answer ``study/context`` with ``current()``; the caller keeps (and may undeclare) the queryable."""
    key = context_key(rig)

    def on_query(query: zenoh.Query) -> None:
        query.reply(key, codec.encode(current()))

    return session.declare_queryable(key, on_query)


def recover(node, wait_s: float | None = None) -> StudyContext | None:
    """The running study's context, asked of its orchestrator for up to ``wait_s`` s (default:
    ``SC_RECOVER_S``, else one short try); None when none answers. Call it before the service
    acts (before its first publication and its liveliness token)."""
    if wait_s is None:
        try:
            wait_s = float(os.environ.get(RECOVER_ENV, FIRST_START_S))
        except ValueError:
            wait_s = FIRST_START_S
    from common.runtime import SHUTDOWN  # late: runtime is the entry point's, not a dependency

    start = time.monotonic()
    end = start + max(0.0, wait_s)
    key = context_key(node.rig)
    while not SHUTDOWN.is_set():  # a stop signal during the wait: give up, the service exits
        left = end - time.monotonic()
        for reply in node.session.get(key, timeout=max(0.1, min(1.0, left))):
            if reply.ok is not None:
                try:
                    ctx = codec.decode(reply.ok.payload.to_bytes(), StudyContext)
                except codec.DecodeFailure as exc:
                    node.counters["rejected_context"] += 1
                    node.log.warning("study context undecodable: %s", str(exc)[:200])
                    continue
                trial = ctx.trial
                node.log.info(
                    "study context after %.2f s: %s, alpha %s, condition %s, clock at tick %d",
                    time.monotonic() - start,
                    f"trial {trial.trial_id} ({trial.object})" if trial else "no trial running",
                    ctx.alpha,
                    ctx.condition,
                    ctx.tick,
                )
                return ctx
        if time.monotonic() >= end:
            return None
        SHUTDOWN.wait(0.05)  # nobody answered yet: the peers are still reconnecting
    return None


def continue_numbering(publisher, seq: int) -> None:
    """Make ``publisher``'s next seq follow ``seq`` (robot_sim restarted: its states keep their
    numbering, which every consumer orders by)."""
    with publisher._lock:
        publisher._seq = max(publisher._seq, int(seq))
