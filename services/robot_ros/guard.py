"""The bridge's last line of defence: every twist checked against where the measured joints put
the arm, before it goes to the robot.

robot_sim checks each step it integrates; a real arm follows a twist for as long as it is sent
(and its controller keeps the last one for a while), so the bridge checks where the twist would
take the arm over ``lookahead_s`` (until the controller has stopped after a zero twist) from the
measured configuration: the motion is integrated in ``SUBSTEPS`` steps, each through the same
damped least-squares IK with joint velocity and position limits that robot_sim uses (the
Jacobian taken again at each step, so a turning or nearly stretched arm is followed along its
curve), and every step's body points are judged. (A Cartesian controller's own IK may move the
elbow a little differently; the table margin stands for that, as it does for the links'
thickness.)

1. speed: scaled as a whole into ``max_linear_speed`` / ``max_angular_speed``
   (robot_sim's limits.within_speed_limits); non-finite twists are refused (zero);
2. table and workspace (robot_sim's limits.BodyLimits on body.py's points, ``guard_clearance``
   stricter than robot_sim's so that the real motion's departure from the prediction stays
   within robot_sim's own): a twist that takes
   any point deeper than it is now loses, per such point, its linear component into the
   boundary (the direction out, ``escapes``), then is cut to the largest fraction of that that
   passes (bisection); none passes: zero;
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
from services.robot_sim.ik import clamp_configuration, limited_joint_velocity
from services.robot_sim.limits import BodyLimits, within_speed_limits
from services.robot_sim.model import bounded_mask, from_angles, lower_limits, to_angles, upper_limits
from services.robot_ros.arm import MeasuredArm

__all__ = ["TwistGuard", "Verdict", "ZERO"]

ZERO = (0.0,) * 6
_BISECTIONS = 6  # the fraction kept to 1/64 of the twist
#: Steps the horizon is integrated in (each judged).
SUBSTEPS = 4
_SLIDE_ROUNDS = 3
#: Depths may grow by this much (m) and still count as not deeper (rounding of the FK).
_EPS = 1e-9


class Verdict:
    """What the guard made of a twist: the twist to send, and whether it was scaled or cut."""

    __slots__ = ("twist", "speed_scaled", "cut", "rejected")

    def __init__(
        self, twist: tuple[float, ...], speed_scaled: bool = False, cut: bool = False, rejected: bool = False
    ) -> None:
        self.twist, self.speed_scaled, self.cut, self.rejected = twist, speed_scaled, cut, rejected


class TwistGuard:
    """Checks twists against the limits from an arm's measured configuration."""

    def __init__(
        self, scene: Scene, sim: SimConfig, lookahead_s: float, joint_margin: float, clearance: float = 0.0
    ) -> None:
        self.sim = sim
        # robot_sim's limits, ``clearance`` stricter: the prediction's error must not reach them
        self.limits = BodyLimits(
            scene.table,
            sim.table_margin + clearance,
            [v + clearance for v in sim.workspace_min],
            [v - clearance for v in sim.workspace_max],
        )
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
        best = self._largest_fraction(arm, J, slid, now_depths, now_excess)
        if best is not None:
            return Verdict(tuple(best.tolist()), speed_scaled=scaled is not None, cut=True)
        return Verdict(ZERO, speed_scaled=scaled is not None, cut=True)

    def path_ok(self, arm: MeasuredArm, path: list[np.ndarray]) -> bool:
        """Whether every configuration of ``path`` (joint angles, e.g. samples of a trajectory)
        keeps the body no deeper in the forbidden regions than it is now."""
        now = self.limits.depths(arm.points())
        ok = True
        for angles in path:
            points = arm.points_at(from_angles(arm.model, angles))
            if not self.limits.allowed(points) and np.any(self.limits.depths(points) > now + _EPS):
                ok = False
                break
        pin.framesForwardKinematics(arm.model, arm.data, arm.q)  # back at the measured configuration
        return ok

    def _joint_excess(self, angles: np.ndarray) -> np.ndarray:
        """How far each bounded joint is inside its margin (rad, 0 when clear)."""
        return np.maximum(np.maximum(self._lo - angles, angles - self._hi), 0.0)

    def _ok(
        self, arm: MeasuredArm, J: np.ndarray, v: np.ndarray, now_depths: np.ndarray, now_excess: np.ndarray
    ) -> tuple[bool, np.ndarray | None]:
        """Whether following ``v`` for the horizon takes no point deeper and no joint further
        into its margin at any step; the points that would go deeper (None when only joints fail)."""
        c = self.sim
        dt = self.horizon / SUBSTEPS
        q, angles, jac = arm.q, arm.angles, J
        ok: tuple[bool, np.ndarray | None] = (True, None)
        for k in range(SUBSTEPS):
            if k:
                jac = arm.jacobian(q)
            dq = limited_joint_velocity(jac, v, angles, dt, c.ik_damping, c.ik_singular_threshold)
            q = clamp_configuration(arm.model, pin.integrate(arm.model, q, dq * dt))
            angles = to_angles(arm.model, q)
            points = arm.points_at(q)
            if not self.limits.allowed(points):  # (the cheap test first: nothing near a boundary)
                deeper = self.limits.depths(points) > now_depths + _EPS
                if deeper.any():
                    ok = (False, points[deeper])
                    break
            if not np.all(self._joint_excess(angles) <= now_excess + _EPS):
                ok = (False, None)
                break
        pin.framesForwardKinematics(arm.model, arm.data, arm.q)  # back at the measured configuration
        return ok

    def _largest_fraction(
        self, arm: MeasuredArm, J: np.ndarray, v: np.ndarray, now_depths: np.ndarray, now_excess: np.ndarray
    ) -> np.ndarray | None:
        lo, hi, best = 0.0, 1.0, None
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if self._ok(arm, J, v * mid, now_depths, now_excess)[0]:
                lo, best = mid, v * mid
            else:
                hi = mid
        return best
