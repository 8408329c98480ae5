"""The bridge's last line of defence: every twist checked against where the measured joints put
the arm, before it goes to the robot.

robot_sim checks each step it integrates; a real arm follows a twist for as long as it is sent
(and its controller keeps the last one for a while), so the bridge checks where the twist would
take the arm over ``lookahead_s`` (the command timeout plus a joint-state period) from the
measured configuration, integrating the joint velocities of the same damped least-squares IK
robot_sim uses (a Cartesian controller's own IK differs a little; the horizon and the table
margin cover that):

1. speed: scaled as a whole into ``max_linear_speed`` / ``max_angular_speed``
   (robot_sim's limits.within_speed_limits); non-finite twists are refused (zero);
2. table and workspace (robot_sim's limits.BodyLimits on body.py's points): a twist that takes
   any point deeper than it is now loses, per such point, its linear component into the
   boundary (the direction out, ``escapes``), then is cut to the largest fraction that passes
   (bisection); none passes: zero;
3. joints: no bounded joint may end within ``joint_limit_margin`` of its limit unless it moves
   away from it; checked the same way.

Every published twist is therefore one whose predicted motion keeps every limit.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from common.messages import Scene
from services.robot_sim.config import SimConfig
from services.robot_sim.ik import damped_solve
from services.robot_sim.limits import BodyLimits, within_speed_limits
from services.robot_sim.model import bounded_mask, lower_limits, upper_limits
from services.robot_ros.arm import MeasuredArm

__all__ = ["TwistGuard", "Verdict", "ZERO"]

ZERO = (0.0,) * 6
_BISECTIONS = 8
_SLIDE_ROUNDS = 3
#: Depths may grow by this much (m) and still count as not deeper (rounding of the FK).
_EPS = 1e-9


class Verdict:
    """What the guard made of a twist: the twist to send, and whether it was scaled or cut."""

    __slots__ = ("twist", "speed_scaled", "cut", "rejected")

    def __init__(self, twist: tuple[float, ...], speed_scaled: bool = False, cut: bool = False,
                 rejected: bool = False) -> None:
        self.twist, self.speed_scaled, self.cut, self.rejected = twist, speed_scaled, cut, rejected


class TwistGuard:
    """Checks twists against the limits from an arm's measured configuration."""

    def __init__(self, scene: Scene, sim: SimConfig, lookahead_s: float, joint_margin: float) -> None:
        self.sim = sim
        self.limits = BodyLimits(scene.table, sim.table_margin, sim.workspace_min, sim.workspace_max)
        self.horizon = float(lookahead_s)
        bounded = bounded_mask()
        self._bounded = bounded
        self._lo = np.where(bounded, lower_limits() + joint_margin, -np.inf)
        self._hi = np.where(bounded, upper_limits() - joint_margin, np.inf)

    def check(self, arm: MeasuredArm, twist: tuple[float, ...] | list[float]) -> Verdict:
        """The twist to send from ``arm``'s measured configuration (arm.update done)."""
        try:
            values = [float(v) for v in twist]
        except (TypeError, ValueError):
            return Verdict(ZERO, rejected=True)
        if len(values) != 6 or not all(map(math.isfinite, values)):
            return Verdict(ZERO, rejected=True)
        if not any(values):
            return Verdict(ZERO)
        scaled = within_speed_limits(values, self.sim.max_linear_speed, self.sim.max_angular_speed)
        v = np.array(values if scaled is None else scaled)
        J = arm.jacobian()
        now_points = arm.points()
        now_depths = self.limits.depths(now_points)
        now_excess = self._joint_excess(arm.angles)
        ok, bad_points = self._ok(arm, J, v, now_depths, now_excess)
        if ok:
            return Verdict(tuple(v.tolist()), speed_scaled=scaled is not None)
        slid = v.copy()
        for _ in range(_SLIDE_ROUNDS):
            if bad_points is None or len(bad_points) == 0:
                break
            for e in self.limits.escapes(bad_points):
                into = float(slid[:3] @ e)
                if into < 0.0:
                    slid[:3] -= into * e
            ok, bad_points = self._ok(arm, J, slid, now_depths, now_excess)
            if ok:
                return Verdict(tuple(slid.tolist()), speed_scaled=scaled is not None, cut=True)
        for base in (slid, v):
            best = self._largest_fraction(arm, J, base, now_depths, now_excess)
            if best is not None:
                return Verdict(tuple(best.tolist()), speed_scaled=scaled is not None, cut=True)
        return Verdict(ZERO, speed_scaled=scaled is not None, cut=True)

    def _joint_excess(self, angles: np.ndarray) -> np.ndarray:
        """How far each bounded joint is inside its margin (rad, 0 when clear)."""
        return np.maximum(np.maximum(self._lo - angles, angles - self._hi), 0.0)

    def _ok(self, arm: MeasuredArm, J: np.ndarray, v: np.ndarray, now_depths: np.ndarray,
            now_excess: np.ndarray) -> tuple[bool, np.ndarray | None]:
        """Whether following ``v`` for the horizon takes no point deeper and no joint further
        into its margin; the points that would go deeper (None when only joints fail)."""
        c = self.sim
        dq = damped_solve(J, v, c.ik_damping, c.ik_singular_threshold)
        q = pin.integrate(arm.model, arm.q, dq * self.horizon)
        angles = arm.angles + dq * self.horizon  # the continuous joints have no limit to check
        points = arm.points_at(q)
        pin.framesForwardKinematics(arm.model, arm.data, arm.q)  # back at the measured configuration
        deeper = self.limits.depths(points) > now_depths + _EPS
        joints_ok = bool(np.all(self._joint_excess(angles) <= now_excess + _EPS))
        if not deeper.any():
            return joints_ok, None
        return False, points[deeper]

    def _largest_fraction(self, arm: MeasuredArm, J: np.ndarray, v: np.ndarray, now_depths: np.ndarray,
                          now_excess: np.ndarray) -> np.ndarray | None:
        lo, hi, best = 0.0, 1.0, None
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if self._ok(arm, J, v * mid, now_depths, now_excess)[0]:
                lo, best = mid, v * mid
            else:
                hi = mid
        return best
