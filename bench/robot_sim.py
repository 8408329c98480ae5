"""Cost of one robot_sim tick: differential IK + integration + grasp bookkeeping + encoding
the RobotState message, against the 10 ms budget of the default 100 Hz clock.

    .venv/bin/python bench/robot_sim.py [--ticks N]

The arm is driven by a twist that changes every tick (a slow circle in position and a wobble
in orientation), so the IK is solved for real on every tick; the encode is what the node does
before handing the bytes to zenoh. Prints figures; it does not pass or fail.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from common.codec import encode
from common.messages import RobotCommand
from common.scene import load_scene
from services.robot_sim.sim import ArmSim


def twist_at(k: int) -> tuple[float, ...]:
    a = 2.0 * math.pi * k / 400.0  # one circle every 4 s of sim time
    return (0.05 * math.cos(a), 0.05 * math.sin(a), 0.02 * math.sin(2 * a), 0.1 * math.sin(a), 0.1 * math.cos(a), 0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=3000, help="ticks to time (default 3000)")
    args = parser.parse_args()
    sim = ArmSim(load_scene())
    budget_us = sim.dt * 1e6
    for k in range(200):  # warm up caches and allocators
        sim.step(RobotCommand(twist=twist_at(k), stamp_ns=sim.time_ns, seq=k + 1))
    step_us, encode_us, total_us = [], [], []
    size = 0
    for k in range(args.ticks):
        command = RobotCommand(twist=twist_at(k), stamp_ns=sim.time_ns, seq=k + 201)
        t0 = time.perf_counter()
        result = sim.step(command)
        t1 = time.perf_counter()
        payload = encode(result.state)
        t2 = time.perf_counter()
        size = len(payload)
        step_us.append((t1 - t0) * 1e6)
        encode_us.append((t2 - t1) * 1e6)
        total_us.append((t2 - t0) * 1e6)
    print(f"robot_sim tick cost over {args.ticks} ticks (budget {budget_us:.0f} us at {sim.config.rate_hz:.0f} Hz)")
    for name, values in (("step (IK + integrate + state)", step_us), ("encode RobotState", encode_us),
                         ("tick total", total_us)):
        med, p99 = np.percentile(values, [50, 99])
        print(f"  {name:30s} median {med:7.1f} us  p99 {p99:7.1f} us  "
              f"({100 * med / budget_us:.1f} % / {100 * p99 / budget_us:.1f} % of budget)")
    print(f"  RobotState payload {size} bytes; rejected {sim.rejected_commands}; "
          f"gripper moved to {np.round(result.state.gripper_pose.position, 3).tolist()}")


if __name__ == "__main__":
    main()
