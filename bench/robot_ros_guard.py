"""Cost of the ROS bridge's twist check (services/robot_ros/guard.py) against the 10 ms of the
arm controller's 100 Hz: a free twist (the horizon integrated and judged, nothing cut) and a twist
pressed into the table (slid, then bisected: the slow path). Prints figures; it does not pass or fail.

    .venv/bin/python bench/robot_ros_guard.py [--checks N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: this checkout first

from common.scene import load_scene  # noqa: E402
from services.robot_ros.arm import MeasuredArm  # noqa: E402
from services.robot_ros.config import RosConfig  # noqa: E402
from services.robot_ros.guard import TwistGuard  # noqa: E402
from services.robot_sim.config import SimConfig  # noqa: E402
from services.robot_sim.model import to_angles  # noqa: E402
from services.robot_sim.start import start_configuration  # noqa: E402


def _times(arm: MeasuredArm, guard: TwistGuard, twist: tuple[float, ...], n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        guard.check(arm, twist)
        out.append((time.perf_counter_ns() - t0) / 1e3)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checks", type=int, default=500)
    args = parser.parse_args(argv)
    scene, sim, ros = load_scene(), SimConfig(), RosConfig()
    guard = TwistGuard(scene, sim, ros.lookahead_s, ros.joint_limit_margin, ros.guard_clearance)
    arm = MeasuredArm(sim.torso_height)
    arm.update(to_angles(arm.model, np.array(start_configuration(sim.torso_height, scene.start_pose))))
    free = _times(arm, guard, (0.05, 0.02, 0.0, 0.0, 0.0, 0.1), args.checks)
    # the gripper lowered onto the table's margin, then pressed further down
    for _ in range(600):
        v = guard.check(arm, (0.0, 0.0, -0.18, 0.0, 0.0, 0.0)).twist
        dq = np.linalg.pinv(arm.jacobian()) @ np.array(v)
        arm.update(arm.angles + dq * 0.01)
    pressed = _times(arm, guard, (0.0, 0.0, -0.18, 0.0, 0.0, 0.0), args.checks)
    for name, values in (("free twist", free), ("pressed into the table", pressed)):
        q = statistics.quantiles(values, n=100)
        print(
            f"robot_ros guard, {name}: median {statistics.median(values):.0f} us, p99 {q[98]:.0f} us "
            f"({args.checks} checks; the controller's period is 10000 us)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
