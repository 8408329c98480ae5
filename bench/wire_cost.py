"""What strict wire decoding costs (common/codec.py), beside the plain msgspec decode of the same
type measured in the same run: CPU time of one decode, best of several batches; and what a
received sample costs a service beyond decoding and its handler (``Node._deliver``'s counting),
beside the bare decode and handler.

    .venv/bin/python bench/wire_cost.py [--n 2000] [--repeat 7]

A figure, not a test: CPU time per call moves with the machine's load and the garbage collector
(a CI run once measured the strict decode of a RobotState at 3.8x the plain one, where a quiet
run gives about 2x).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import msgspec  # noqa: E402

from common import codec  # noqa: E402
from common.keys import Topic  # noqa: E402
from common.scene import load_scene  # noqa: E402
from services.robot_sim.sim import ArmSim  # noqa: E402
from tests.samples import samples  # noqa: E402


def cpu_us(fn, payload: bytes, n: int, repeat: int) -> float:
    """Best CPU time of one call (us) over ``repeat`` batches of ``n``."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(n):
            fn(payload)
        best = min(best, (time.process_time() - t0) / n * 1e6)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="decodes per batch (default 2000)")
    ap.add_argument("--repeat", type=int, default=7, help="batches; the best is kept (default 7)")
    args = ap.parse_args()
    found = samples()
    for name, msg in (
        ("RobotState", ArmSim(load_scene()).state),
        ("UserCommand", found[Topic.USER_COMMAND]),
        ("Belief", found[Topic.BELIEF]),
    ):
        payload = codec.encode(msg)
        plain = cpu_us(msgspec.msgpack.Decoder(type(msg)).decode, payload, args.n, args.repeat)
        strict = cpu_us(lambda p, cls=type(msg): codec.decode(p, cls), payload, args.n, args.repeat)
        print(
            f"{name:12} {len(payload):5d} B  plain {plain:6.2f} us  strict {strict:6.2f} us  "
            f"(+{strict - plain:.2f} us, x{strict / plain:.2f})"
        )
    counting(found[Topic.USER_COMMAND], args.n, args.repeat)


def counting(msg, n: int, repeat: int) -> None:
    """A received sample's cost in a Node with its counting, beside decode and handler alone."""
    from common.service import Node
    from common.session import SessionOptions

    node = Node("bench", SessionOptions(rig="wirecost", listen=("tcp/127.0.0.1:0",)))
    try:
        key = node.key(Topic.USER_COMMAND)
        node.key_stats(key)
        payload, cls = codec.encode(msg), type(msg)
        bare = cpu_us(lambda p: (lambda m: None)(codec.decode(p, cls)), payload, n, repeat)
        counted = cpu_us(lambda p: node._deliver(key, p, cls, lambda m: None), payload, n, repeat)
        print(
            f"{'delivery':12} {len(payload):5d} B  decode+handler {bare:6.2f} us  with counting {counted:6.2f} us "
            f"(+{counted - bare:.2f} us)"
        )
    finally:
        node.close()


if __name__ == "__main__":
    main()
