"""Inverse kinematics of the arm: damped least squares on the 6x7 frame Jacobian.

Two uses:

- ``limited_joint_velocity``: the simulator's differential IK. A commanded gripper twist
  (LOCAL_WORLD_ALIGNED at gripper_link, the rig's convention) becomes joint velocities that
  respect the joint velocity limits (the whole vector is scaled, so the direction of motion
  is kept) and never carry a bounded joint past its position limit.
- ``solve_pose``: iterative IK to a gripper pose, for the start pose and reachability checks.

Damping is adaptive (Nakamura & Hanafusa; Chiaverini): zero while the smallest singular value
of J is above ``threshold``, growing smoothly to ``damping`` at a singularity, so tracking is
exact in the open workspace and joint speeds stay bounded near singular configurations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from services.robot_sim.model import BOUNDED_Q_INDEX, bounded_mask, lower_limits, upper_limits, velocity_limits

__all__ = ["damped_solve", "limited_joint_velocity", "PoseSolution", "solve_pose", "clamp_configuration"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_BOUNDED = bounded_mask()
_LOWER = lower_limits()
_UPPER = upper_limits()
_VMAX = velocity_limits()
# Mid-range and half-range of the bounded joints (placeholders 0 and 1 for the continuous ones).
_MID = np.where(_BOUNDED, 0.5 * (np.where(_BOUNDED, _LOWER, -1.0) + np.where(_BOUNDED, _UPPER, 1.0)), 0.0)
_HALF_RANGE = np.where(_BOUNDED, 0.5 * (np.where(_BOUNDED, _UPPER, 1.0) - np.where(_BOUNDED, _LOWER, -1.0)), 1.0)


def damped_solve(J: np.ndarray, v: np.ndarray, damping: float, threshold: float) -> np.ndarray:
    """Least-squares joint velocity for task velocity ``v`` through ``J`` (6 x n), damped by
    lambda^2 = damping^2 * (1 - (s_min / threshold)^2) when s_min < threshold, else undamped."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    return _damped(U, s, Vt, v, damping, threshold)


def _damped(U: np.ndarray, s: np.ndarray, Vt: np.ndarray, v: np.ndarray, damping: float,
            threshold: float) -> np.ndarray:
    s_min = s[-1] if s.size else 0.0
    lam2 = 0.0 if s_min >= threshold else damping * damping * (1.0 - (s_min / threshold) ** 2)
    return Vt[: s.size].T @ ((s / (s * s + lam2)) * (U.T @ v))


def limited_joint_velocity(J: np.ndarray, twist: np.ndarray, angles: np.ndarray, dt: float,
                           damping: float, threshold: float, posture_gain: float = 0.0) -> np.ndarray:
    """Joint velocities (7,) producing ``twist`` as well as the limits allow.

    ``posture_gain`` (1/s) adds, in the arm's one-dimensional null space (motion that leaves
    the gripper where it is), a drift of the bounded joints toward the middle of their range,
    so a long reach does not end pressed against a limit the operator cannot see.

    A bounded joint whose step would cross its position limit is driven exactly onto the limit
    and removed from the solve; the remaining joints are re-solved for what it could not give.
    The result is then scaled as a whole into the velocity limits and, as the last guard
    against rounding, clipped so that ``angles + dq * dt`` stays within the position limits.
    """
    n = J.shape[1]
    free = np.ones(n, dtype=bool)
    fixed = np.zeros(n)
    dq = np.zeros(n)
    for _ in range(int(_BOUNDED.sum()) + 1):
        residual = twist - J[:, ~free] @ fixed[~free]
        dq = fixed.copy()
        if free.all():
            U, s, Vt = np.linalg.svd(J)  # full: Vt's last row spans the null space
            dq = _damped(U, s, Vt, residual, damping, threshold)
            if posture_gain > 0.0:
                dq += _posture(Vt[-1], angles, posture_gain)
        elif free.any():
            dq[free] = damped_solve(J[:, free], residual, damping, threshold)
        dq = _scale_into_velocity_limits(dq)
        landing = angles + dq * dt
        over = free & _BOUNDED & ((landing > _UPPER) | (landing < _LOWER))
        if not over.any():
            break
        fixed[over] = (np.clip(landing, _LOWER, _UPPER)[over] - angles[over]) / dt
        free &= ~over
    landing = np.where(_BOUNDED, np.clip(angles + dq * dt, _LOWER, _UPPER), angles + dq * dt)
    dq = np.where(_BOUNDED, (landing - angles) / dt, dq)
    return np.clip(dq, -_VMAX, _VMAX)


def _posture(null: np.ndarray, angles: np.ndarray, gain: float) -> np.ndarray:
    """Joint velocity along the null-space direction ``null`` (unit, J @ null = 0) that best
    pulls the bounded joints toward mid-range."""
    pull = np.where(_BOUNDED, -gain * (angles - _MID) / _HALF_RANGE, 0.0)
    return null * float(null @ pull)


def _scale_into_velocity_limits(dq: np.ndarray) -> np.ndarray:
    """Scale the whole vector so that no |dq_i| exceeds its limit; the direction is kept."""
    ratio = float(np.max(np.abs(dq) / _VMAX))
    return dq / ratio if ratio > 1.0 else dq


def clamp_configuration(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """``q`` with every bounded joint clipped into its position limits (in place, returned)."""
    q[BOUNDED_Q_INDEX] = np.clip(q[BOUNDED_Q_INDEX], _LOWER[_BOUNDED], _UPPER[_BOUNDED])
    return q


@dataclass(frozen=True)
class PoseSolution:
    """The outcome of ``solve_pose``: configuration (nq), whether both tolerances were met, the
    remaining position (m) and angle (rad) errors, and the iterations used."""

    q: np.ndarray
    converged: bool
    position_error: float
    angle_error: float
    iterations: int


def solve_pose(model: pin.Model, data: pin.Data, frame_id: int, target: pin.SE3, q_seed: np.ndarray, *,
               damping: float = 0.05, max_iterations: int = 500, position_tol: float = 1e-4,
               angle_tol: float = 1e-3, max_step: float = 0.2) -> PoseSolution:
    """Drive frame ``frame_id`` to ``target`` from ``q_seed`` by damped Gauss-Newton steps,
    each at most ``max_step`` rad (joint-space norm), keeping the bounded joints in limits.
    The error is taken in base_link (position difference and log3 of the rotation error), to
    match the LOCAL_WORLD_ALIGNED Jacobian."""
    q = clamp_configuration(model, np.array(q_seed, dtype=float))
    err_p = err_w = np.inf
    for it in range(max_iterations + 1):
        pin.framesForwardKinematics(model, data, q)
        current = data.oMf[frame_id]
        ep = target.translation - current.translation
        ew = pin.log3(target.rotation @ current.rotation.T)
        err_p, err_w = float(np.linalg.norm(ep)), float(np.linalg.norm(ew))
        if err_p <= position_tol and err_w <= angle_tol:
            return PoseSolution(q, True, err_p, err_w, it)
        if it == max_iterations:
            break
        J = pin.computeFrameJacobian(model, data, q, frame_id, _LWA)
        dq = damped_solve(J, np.concatenate([ep, ew]), damping, np.inf)
        norm = float(np.linalg.norm(dq))
        if norm > max_step:
            dq *= max_step / norm
        q = clamp_configuration(model, pin.integrate(model, q, dq))
    return PoseSolution(q, False, err_p, err_w, max_iterations)

