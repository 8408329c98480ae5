"""A stand-in arbiter for the bridge's tests: ``python -m tests.ros_pusher --rig R --connect EP``.

Registers as the rig's arbiter and answers every RobotState with a RobotCommand stamped with
that state's stamp (as the arbiter does), asking for ``--twist`` (six numbers), or, by default,
a slow circle in the horizontal plane (3 cm/s, one turn every 6 s) that keeps the arm near its
start pose for as long as it runs. Killing it (SIGKILL) is how a test takes the arbiter away.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading

from common.keys import Topic
from common.messages import RobotCommand, RobotState
from common.service import Node
from common.session import SessionOptions


class Pusher:
    """Answers states on ``node`` with ``twist_of(state)``."""

    def __init__(self, node: Node, twist_of=None, gripper_of=None) -> None:  # type: ignore[no-untyped-def]
        self.node = node
        self.twist_of = twist_of or circle
        self.gripper_of = gripper_of or (lambda state: "none")
        self.commands = node.publisher(Topic.ROBOT_COMMAND)
        self.answered = 0
        node.subscribe(Topic.ROBOT_STATE, self._on_state)

    def _on_state(self, state: RobotState) -> None:
        self.commands.put(
            RobotCommand(
                twist=self.twist_of(state), gripper=self.gripper_of(state), state_seq=state.seq, stamp_ns=state.stamp_ns
            )
        )
        self.answered += 1


def circle(state: RobotState) -> tuple[float, ...]:
    t = state.stamp_ns * 1e-9 * (2 * math.pi / 6.0)
    return (0.03 * math.cos(t), 0.03 * math.sin(t), 0.0, 0.0, 0.0, 0.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.ros_pusher")
    parser.add_argument("--rig", required=True)
    parser.add_argument("--connect", required=True)
    parser.add_argument(
        "--mode",
        choices=("peer", "client"),
        default="peer",
        help="client: its one link is the one to the router (for cutting it)",
    )
    parser.add_argument("--twist", help="six comma-separated numbers (default: a slow circle)")
    args = parser.parse_args(argv)
    twist = tuple(float(v) for v in args.twist.split(",")) if args.twist else None
    listen = ("tcp/127.0.0.1:0",) if args.mode == "peer" else ()
    opts = SessionOptions(rig=args.rig, mode=args.mode, connect=(args.connect,), listen=listen)
    stop = threading.Event()
    with Node("arbiter", opts) as node:
        Pusher(node, (lambda state: twist) if twist else None)
        node.announce()
        print("pusher ready", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
