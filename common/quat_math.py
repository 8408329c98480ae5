"""Scalar pose arithmetic on float tuples, for hot paths over a handful of poses.

The same conventions and formulas as common.geometry ((x, y, z, w) quaternions, Hamilton
product, dist = |dp| + w_rot * angle), written with ``math`` because at the sizes of one
assistant decision (a few grasps, ~16 candidate twists) numpy's per-call overhead costs more
than the arithmetic. tests/test_quat_math.py holds the two implementations together.

Two families. ``mul``, ``straight_line`` and ``expected_distance`` are the assistant's own
arithmetic (equal to geometry's to rounding). ``mul_vec``, ``angle_between``, ``dist3``,
``pose_distance``, ``tau``, ``exp_rotvec``, ``log`` and ``pairwise_sum`` do geometry's (and
numpy's) operations in its order, so code moved off numpy onto them computes the very same
floats (on a machine whose numpy takes sin, cos, atan2 from the C library, as x86-64 without
AVX-512 does; tests/test_quat_math.py checks it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = [
    "Vec3",
    "Quat",
    "conj",
    "mul",
    "mul_vec",
    "exp_rotvec",
    "log",
    "angle",
    "angle_between",
    "dist3",
    "pose_distance",
    "tau",
    "pairwise_sum",
    "straight_line",
    "expected_distance",
    "best_candidate",
    "reach",
]

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def conj(q: Sequence[float]) -> Quat:
    return (-q[0], -q[1], -q[2], q[3])


def mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + bw * ax + ay * bz - az * by,
        aw * by + bw * ay + az * bx - ax * bz,
        aw * bz + bw * az + ax * by - ay * bx,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def mul_vec(a: Sequence[float], b: Sequence[float]) -> Quat:
    """a * b as geometry.quat_mul computes it: the vector form (aw bv + bw av) + av x bv with
    numpy's cross product, and aw bw - (av . bv) summed in order."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        (aw * bx + bw * ax) + (ay * bz - az * by),
        (aw * by + bw * ay) + (az * bx - ax * bz),
        (aw * bz + bw * az) + (ax * by - ay * bx),
        aw * bw - (ax * bx + ay * by + az * bz),
    )


def exp_rotvec(w: Sequence[float], dt: float) -> Quat:
    """The unit quaternion of turning at angular velocity ``w`` (rad/s) for ``dt`` s
    (geometry.quat_exp of w * dt, to the bit)."""
    x, y, z = w[0] * dt, w[1] * dt, w[2] * dt
    a = math.sqrt(x * x + y * y + z * z)
    k = math.sin(0.5 * a) / a if a > 1e-12 else 0.5  # sin(a/2)/a -> 1/2: tiny turns stay exact
    return (x * k, y * k, z * k, math.cos(0.5 * a))


def log(r: Quat) -> Vec3:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion, the short way
    (geometry.quat_log, to the bit)."""
    x, y, z, w = r if r[3] >= 0.0 else (-r[0], -r[1], -r[2], -r[3])
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
    return (x * k, y * k, z * k)


def angle(r: Quat) -> float:
    """Rotation angle (rad, [0, pi]) of a unit quaternion; atan2 stays accurate near 0."""
    return 2.0 * math.atan2(math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]), abs(r[3]))


def angle_between(a: Sequence[float], b: Sequence[float]) -> float:
    """geometry.quat_angle(a, b) (rad, [0, pi]): 2 atan2(|v|, |w|) of conj(a) * b, to the bit."""
    vx, vy, vz, w = mul_vec(conj(a), b)
    return 2.0 * math.atan2(math.sqrt(vx * vx + vy * vy + vz * vz), abs(w))


def dist3(a: Sequence[float], b: Sequence[float]) -> float:
    """|a - b|, as np.linalg.norm(a - b) computes it (to the bit)."""
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def pose_distance(pa: Vec3, qa: Quat, pb: Vec3, qb: Quat, w_rot: float) -> float:
    """geometry.pose_distance of two poses: |pa - pb| + w_rot * angle(qa, qb)."""
    return dist3(pa, pb) + w_rot * angle_between(qa, qb)


def tau(p: Vec3, q: Quat, twist: Sequence[float], dt: float) -> tuple[Vec3, Quat]:
    """geometry.tau of one twist: (p + v dt, exp(w dt) * q)."""
    moved = (p[0] + twist[0] * dt, p[1] + twist[1] * dt, p[2] + twist[2] * dt)
    return moved, mul_vec(exp_rotvec(twist[3:], dt), q)


def pairwise_sum(values: list[float]) -> float:
    """The sum of ``values`` in the order numpy's 1-D ``sum`` adds them (pairwise summation:
    in order below 8 terms; else eight running sums, combined pairwise, then the remainder;
    halves above 128 terms)."""
    n = len(values)
    if n < 8:
        total = 0.0
        for v in values:
            total += v
        return total
    if n > 128:
        half = n // 2
        half -= half % 8
        return pairwise_sum(values[:half]) + pairwise_sum(values[half:])
    r = values[:8]
    end = n - n % 8
    for i in range(8, end, 8):
        for j in range(8):
            r[j] += values[i + j]
    total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for v in values[end:]:
        total += v
    return total


def _saturated(x: float, y: float, z: float, limit: float) -> Vec3:
    n = math.sqrt(x * x + y * y + z * z)
    if n > limit:
        k = limit / n
        return (x * k, y * k, z * k)
    return (x, y, z)


def straight_line(
    p: Vec3, kp: Vec3, r: Quat, dt: float, linear_speed: float, angular_speed: float
) -> tuple[float, float, float, float, float, float]:
    """The twist from position ``p`` straight to ``kp`` and through the rotation ``r`` still to
    go, each part landing in one ``dt`` when closer than a step at full speed, else saturated
    (assist.straight_line_twist's numbers)."""
    v = _saturated((kp[0] - p[0]) / dt, (kp[1] - p[1]) / dt, (kp[2] - p[2]) / dt, linear_speed)
    rx, ry, rz = log(r)
    return v + _saturated(rx / dt, ry / dt, rz / dt, angular_speed)


def expected_distance(
    p: Vec3,
    q: Quat,
    u: tuple[float, ...],
    turn: Quat,
    kps: list[Vec3],
    kq_conjs: list[Quat],
    weights: list[float],
    dt: float,
    w_rot: float,
) -> float:
    """sum_x w_x dist(tau((p, q), u), k_x): the pose after holding twist ``u`` for ``dt``
    (``turn`` = exp(w dt), given because fixed candidates reuse it) against each keypoint k_x,
    whose orientations come conjugated (``kq_conjs``: fixed per keypoint, so conjugated once)."""
    return _weighted(weights, _travel(p, u, kps, dt), _turned(q, turn, kq_conjs, w_rot))


def best_candidate(
    p: Vec3,
    q: Quat,
    candidates: list[tuple[float, ...]],
    turns: list[Quat],
    reaches: list[float],
    kps: list[Vec3],
    kq_conjs: list[Quat],
    weights: list[float],
    dt: float,
    w_rot: float,
    now: float,
) -> tuple[int, float]:
    """(index, expected distance) of the candidate twist (with its turn) of least
    ``expected_distance``, the first of equal ones, with the same numbers; ``reaches`` are the
    candidates' ``reach``es and ``now`` the expected distance standing still (E before the move,
    to within rounding).

    Two savings, neither changing the answer. The position part of E depends on a candidate's
    linear velocity only and the rotation part on its turn only, and most candidates share one
    of them (a unit action moves or turns, never both), so each distinct part is computed once.
    And a candidate that cannot win is skipped: E(u) >= now - reach(u) (see ``reach``), so one
    whose bound lies above the best E so far could not have been strictly smaller, and only a
    strictly smaller one wins."""
    travels: dict[tuple[float, ...], list[float]] = {}
    turned: dict[Quat, list[float]] = {}
    best, least = -1, math.inf
    for i, (u, turn) in enumerate(zip(candidates, turns)):
        if now - reaches[i] > least:
            continue
        v = u[:3]
        position = travels.get(v)
        if position is None:
            position = travels[v] = _travel(p, v, kps, dt)
        rotation = turned.get(turn)
        if rotation is None:
            rotation = turned[turn] = _turned(q, turn, kq_conjs, w_rot)
        e = _weighted(weights, position, rotation)
        if e < least:
            best, least = i, e
    return best, least


def reach(u: tuple[float, ...], dt: float, w_rot: float) -> float:
    """How much holding twist ``u`` for ``dt`` can lower any weighted pose distance, with room
    for rounding: it brings the gripper at most |v| dt closer to a keypoint and turns it at most
    |w| dt toward it (the triangle inequality, in position and in angle), so with weights that
    sum to 1, E(u) >= E(still) - (|v| + w_rot |w|) dt. Rounding moves E by ~1e-16 m; the slack
    is 1e-9 (relative and in metres)."""
    exact = (
        math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) + w_rot * math.sqrt(u[3] * u[3] + u[4] * u[4] + u[5] * u[5])
    ) * dt
    return exact * (1.0 + _BOUND_SLACK) + _BOUND_SLACK


#: Relative and absolute slack (m) of ``reach``.
_BOUND_SLACK = 1e-9


def _travel(p: Vec3, u: tuple[float, ...], kps: list[Vec3], dt: float) -> list[float]:
    """|p + v dt - k_x| per keypoint, for the linear velocity v = u[:3]."""
    px, py, pz = p[0] + u[0] * dt, p[1] + u[1] * dt, p[2] + u[2] * dt
    sqrt = math.sqrt
    return [sqrt((dx := px - kx) * dx + (dy := py - ky) * dy + (dz := pz - kz) * dz) for kx, ky, kz in kps]


def _turned(q: Quat, turn: Quat, kq_conjs: list[Quat], w_rot: float) -> list[float]:
    """w_rot * angle((turn * q) * conj(k_q)) per keypoint (mul and angle inlined: the inner loop)."""
    ax, ay, az, aw = mul(turn, q)
    k = w_rot * 2.0
    sqrt, atan2 = math.sqrt, math.atan2
    out = []
    for bx, by, bz, bw in kq_conjs:
        rx = aw * bx + bw * ax + ay * bz - az * by
        ry = aw * by + bw * ay + az * bx - ax * bz
        rz = aw * bz + bw * az + ax * by - ay * bx
        rw = aw * bw - ax * bx - ay * by - az * bz
        out.append(k * atan2(sqrt(rx * rx + ry * ry + rz * rz), abs(rw)))
    return out


def _weighted(weights: list[float], position: list[float], rotation: list[float]) -> float:
    total = 0.0
    for wk, a, b in zip(weights, position, rotation):
        total += wk * (a + b)
    return total
