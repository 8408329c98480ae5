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
from scipy.linalg.lapack import dgesdd as _dgesdd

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
# The same as Python floats and index lists, for the per-joint loops.
_BOUNDED_L, _LOWER_L, _UPPER_L, _VMAX_L = _BOUNDED.tolist(), _LOWER.tolist(), _UPPER.tolist(), _VMAX.tolist()
_MID_L, _HALF_RANGE_L = _MID.tolist(), _HALF_RANGE.tolist()
#: (index, lower, upper) of each bounded joint.
_BOUNDS = tuple((i, _LOWER_L[i], _UPPER_L[i]) for i in np.flatnonzero(_BOUNDED).tolist())
_BOUNDED_COUNT = len(_BOUNDS)
#: (index into q, lower, upper) of each bounded joint, for clamp_configuration.
_CLAMPS = tuple(zip(BOUNDED_Q_INDEX.tolist(), _LOWER[_BOUNDED].tolist(), _UPPER[_BOUNDED].tolist()))


def damped_solve(J: np.ndarray, v: np.ndarray, damping: float, threshold: float) -> np.ndarray:
    """Least-squares joint velocity for task velocity ``v`` through ``J`` (6 x n), damped by
    lambda^2 = damping^2 * (1 - (s_min / threshold)^2) when s_min < threshold, else undamped."""
    return _damped(*_svd(J, full=False), v, damping, threshold)


def _svd(J: np.ndarray, full: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """np.linalg.svd(J, full_matrices=full): LAPACK's dgesdd called directly, as numpy calls
    it (the same numbers) without its wrapper's checks and error-state set-up, which cost more
    than the decomposition of a 6 x 7 matrix; numpy itself if LAPACK did not converge. U and
    Vt in C order, as numpy returns them: the products with them then sum in the same order."""
    U, s, Vt, info = _dgesdd(J, full_matrices=int(full))
    if info != 0:
        return np.linalg.svd(J, full_matrices=full)
    return np.ascontiguousarray(U), s, np.ascontiguousarray(Vt)


def _damped(
    U: np.ndarray, s: np.ndarray, Vt: np.ndarray, v: np.ndarray, damping: float, threshold: float
) -> np.ndarray:
    s_min = s[-1] if s.size else 0.0
    lam2 = 0.0 if s_min >= threshold else damping * damping * (1.0 - (s_min / threshold) ** 2)
    return Vt[: s.size].T @ ((s / (s * s + lam2)) * (U.T @ v))


def limited_joint_velocity(
    J: np.ndarray,
    twist: np.ndarray,
    angles: np.ndarray,
    dt: float,
    damping: float,
    threshold: float,
    posture_gain: float = 0.0,
) -> np.ndarray:
    """Joint velocities (7,) producing ``twist`` as well as the limits allow.

    ``posture_gain`` (1/s) adds, in the arm's one-dimensional null space (motion that leaves
    the gripper where it is), a drift of the bounded joints toward the middle of their range,
    so a long reach does not end pressed against a limit the operator cannot see.

    A bounded joint whose step would cross its position limit is driven exactly onto the limit
    and removed from the solve; the remaining joints are re-solved for what it could not give.
    The result is then scaled as a whole into the velocity limits and, as the last guard
    against rounding, clipped so that ``angles + dq * dt`` stays within the position limits.

    The solves are numpy's; the per-joint bookkeeping around them is plain Python floats (seven
    numbers: numpy's per-call cost was most of this function's), the same operations joint by
    joint, so the result is the same to the bit.
    """
    n = J.shape[1]
    a = angles.tolist()
    free = [True] * n
    fixed = np.zeros(n)
    dq: list[float] = [0.0] * n
    for _ in range(_BOUNDED_COUNT + 1):
        if all(free):  # nothing fixed: the residual is the twist itself
            U, s, Vt = _svd(J)  # full: Vt's last row spans the null space
            dq = _damped(U, s, Vt, twist, damping, threshold).tolist()
            if posture_gain > 0.0:
                dq = _with_posture(dq, Vt[-1].tolist(), a, posture_gain)
        else:
            mask = np.array(free)
            residual = twist - J[:, ~mask] @ fixed[~mask]
            solved = fixed.copy()
            if mask.any():
                solved[mask] = damped_solve(J[:, mask], residual, damping, threshold)
            dq = solved.tolist()
        dq = _scale_into_velocity_limits(dq)
        over = []
        for i, lo, hi in _BOUNDS:
            landing = a[i] + dq[i] * dt
            if free[i] and (landing > hi or landing < lo):
                over.append(i)
        if not over:
            break
        for i in over:
            fixed[i] = (_clip(a[i] + dq[i] * dt, _LOWER_L[i], _UPPER_L[i]) - a[i]) / dt
            free[i] = False
    for i, lo, hi in _BOUNDS:
        dq[i] = (_clip(a[i] + dq[i] * dt, lo, hi) - a[i]) / dt
    return np.array([_clip(v, -vmax, vmax) for v, vmax in zip(dq, _VMAX_L)])


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of one float (NaN passes through, as there)."""
    return lo if x < lo else hi if x > hi else x


def _with_posture(dq: list[float], null: list[float], angles: list[float], gain: float) -> list[float]:
    """``dq`` plus the joint velocity along the null-space direction ``null`` (unit, J @ null
    = 0) that best pulls the bounded joints toward mid-range (numpy's dot of seven: in order)."""
    pull = [
        -gain * (a - mid) / half if bounded else 0.0
        for a, mid, half, bounded in zip(angles, _MID_L, _HALF_RANGE_L, _BOUNDED_L)
    ]
    k = 0.0
    for u, v in zip(null, pull):
        k += u * v
    return [d + u * k for d, u in zip(dq, null)]


def _scale_into_velocity_limits(dq: list[float]) -> list[float]:
    """Scale the whole vector so that no |dq_i| exceeds its limit; the direction is kept."""
    ratio = max([abs(v) / vmax for v, vmax in zip(dq, _VMAX_L)])
    return [v / ratio for v in dq] if ratio > 1.0 else dq


def clamp_configuration(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """``q`` with every bounded joint clipped into its position limits (in place, returned).
    Joint by joint: np.clip on four elements costs several times the loop."""
    for i, lo, hi in _CLAMPS:
        x = q[i]
        if x < lo:
            q[i] = lo
        elif x > hi:
            q[i] = hi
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


def solve_pose(
    model: pin.Model,
    data: pin.Data,
    frame_id: int,
    target: pin.SE3,
    q_seed: np.ndarray,
    *,
    damping: float = 0.05,
    max_iterations: int = 500,
    position_tol: float = 1e-4,
    angle_tol: float = 1e-3,
    max_step: float = 0.2,
) -> PoseSolution:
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
