"""The experimenter's console for tests that need no browser: a zenoh session registered as the
viz bridge (the runner takes ExperimenterActions from it alone), which also acknowledges each
trial_start as the real bridge does (the orchestrator waits for the viz bridge while it is alive)."""

from __future__ import annotations

import uuid

from common.keys import Topic
from common.messages import ExperimenterAction, TrialAck
from common.service import Node

__all__ = ["StandInConsole"]


class StandInConsole:
    """``press(action, reason)`` on ``node`` (a Node named viz_bridge, announced here)."""

    def __init__(self, node: Node) -> None:
        acks = node.publisher(Topic.TRIAL_ACK)
        node.subscribe(
            Topic.TRIAL_EVENT,
            lambda e: (
                e.kind == "trial_start"
                and acks.put(TrialAck(service="viz_bridge", trial_id=e.trial_id, trial_stamp_ns=e.stamp_ns))
            ),
        )
        node.announce()
        self._pub = node.publisher(Topic.EXPERIMENTER)

    def press(self, action: str, reason: str = "") -> None:
        self._pub.put(ExperimenterAction(action=action, action_id=uuid.uuid4().hex, reason=reason))  # type: ignore[arg-type]
