"""Scalar pose arithmetic on float tuples, for hot paths over a handful of poses.

The same conventions and formulas as common.geometry ((x, y, z, w) quaternions, Hamilton
product, dist = |dp| + w_rot * angle), written with ``math`` because at the sizes of one
assistant decision (a few grasps, ~16 candidate twists) numpy's per-call overhead costs more
than the arithmetic. tests/test_quat_math.py holds the two implementations together.
"""

from __future__ import annotations

import math

__all__ = ["Vec3", "Quat", "conj", "mul", "exp_rotvec", "log", "angle", "angle_between", "dist3", "straight_line",
           "expected_distance", "expected_distances"]

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def conj(q: Quat) -> Quat:
    return (-q[0], -q[1], -q[2], q[3])


def mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + bw * ax + ay * bz - az * by,
            aw * by + bw * ay + az * bx - ax * bz,
            aw * bz + bw * az + ax * by - ay * bx,
            aw * bw - ax * bx - ay * by - az * bz)


def exp_rotvec(w: tuple[float, ...], dt: float) -> Quat:
    """The unit quaternion of turning at angular velocity ``w`` (rad/s) for ``dt`` s."""
    x, y, z = w[0] * dt, w[1] * dt, w[2] * dt
    a = math.sqrt(x * x + y * y + z * z)
    k = math.sin(0.5 * a) / a if a > 1e-12 else 0.5  # sin(a/2)/a -> 1/2: tiny turns stay exact
    return (x * k, y * k, z * k, math.cos(0.5 * a))


def log(r: Quat) -> Vec3:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion, the short way."""
    x, y, z, w = r if r[3] >= 0.0 else (-r[0], -r[1], -r[2], -r[3])
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
    return (x * k, y * k, z * k)


def angle(r: Quat) -> float:
    """Rotation angle (rad, [0, pi]) of a unit quaternion; atan2 stays accurate near 0."""
    return 2.0 * math.atan2(math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]), abs(r[3]))


def angle_between(a: Quat, b: Quat) -> float:
    """geometry.quat_angle(a, b) (rad, [0, pi]) with its operations in its order: the vector
    form of conj(a) * b (numpy's cross product, its sum of three), then 2 atan2(|v|, |w|); so
    the two agree to the bit, and code moved off numpy decides the same at a tolerance."""
    ax, ay, az, aw = -a[0], -a[1], -a[2], a[3]
    bx, by, bz, bw = b
    vx = (aw * bx + bw * ax) + (ay * bz - az * by)
    vy = (aw * by + bw * ay) + (az * bx - ax * bz)
    vz = (aw * bz + bw * az) + (ax * by - ay * bx)
    w = aw * bw - (ax * bx + ay * by + az * bz)
    return 2.0 * math.atan2(math.sqrt(vx * vx + vy * vy + vz * vz), abs(w))


def dist3(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """|a - b|, as np.linalg.norm(a - b) computes it (to the bit)."""
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def _saturated(x: float, y: float, z: float, limit: float) -> Vec3:
    n = math.sqrt(x * x + y * y + z * z)
    if n > limit:
        k = limit / n
        return (x * k, y * k, z * k)
    return (x, y, z)


def straight_line(p: Vec3, kp: Vec3, r: Quat, dt: float, linear_speed: float,
                  angular_speed: float) -> tuple[float, float, float, float, float, float]:
    """The twist from position ``p`` straight to ``kp`` and through the rotation ``r`` still to
    go, each part landing in one ``dt`` when closer than a step at full speed, else saturated
    (assist.straight_line_twist's numbers)."""
    v = _saturated((kp[0] - p[0]) / dt, (kp[1] - p[1]) / dt, (kp[2] - p[2]) / dt, linear_speed)
    rx, ry, rz = log(r)
    return v + _saturated(rx / dt, ry / dt, rz / dt, angular_speed)


def expected_distance(p: Vec3, q: Quat, u: tuple[float, ...], turn: Quat, kps: list[Vec3], kq_conjs: list[Quat],
                      weights: list[float], dt: float, w_rot: float) -> float:
    """sum_x w_x dist(tau((p, q), u), k_x): the pose after holding twist ``u`` for ``dt``
    (``turn`` = exp(w dt), given because fixed candidates reuse it) against each keypoint k_x,
    whose orientations come conjugated (``kq_conjs``: fixed per keypoint, so conjugated once)."""
    return _weighted(weights, _travel(p, u, kps, dt), _turned(q, turn, kq_conjs, w_rot))


def expected_distances(p: Vec3, q: Quat, candidates: list[tuple[float, ...]], turns: list[Quat], kps: list[Vec3],
                       kq_conjs: list[Quat], weights: list[float], dt: float, w_rot: float) -> list[float]:
    """``expected_distance`` of every candidate twist (with its turn), the same numbers. The
    position part depends on a candidate's linear velocity only and the rotation part on its
    turn only, and most candidates share one of them (a unit action moves or turns, never
    both; standing still does neither), so each distinct part is computed once."""
    travels: dict[tuple[float, ...], list[float]] = {}
    turned: dict[Quat, list[float]] = {}
    out = []
    for u, turn in zip(candidates, turns):
        v = (u[0], u[1], u[2])
        position = travels.get(v)
        if position is None:
            position = travels[v] = _travel(p, v, kps, dt)
        rotation = turned.get(turn)
        if rotation is None:
            rotation = turned[turn] = _turned(q, turn, kq_conjs, w_rot)
        out.append(_weighted(weights, position, rotation))
    return out


def _travel(p: Vec3, u: tuple[float, ...], kps: list[Vec3], dt: float) -> list[float]:
    """|p + v dt - k_x| per keypoint, for the linear velocity v = u[:3]."""
    px, py, pz = p[0] + u[0] * dt, p[1] + u[1] * dt, p[2] + u[2] * dt
    out = []
    for kx, ky, kz in kps:
        dx, dy, dz = px - kx, py - ky, pz - kz
        out.append(math.sqrt(dx * dx + dy * dy + dz * dz))
    return out


def _turned(q: Quat, turn: Quat, kq_conjs: list[Quat], w_rot: float) -> list[float]:
    """w_rot * angle((turn * q) * conj(k_q)) per keypoint (mul and angle inlined: the inner loop)."""
    ax, ay, az, aw = mul(turn, q)
    out = []
    for bx, by, bz, bw in kq_conjs:
        rx = aw * bx + bw * ax + ay * bz - az * by
        ry = aw * by + bw * ay + az * bx - ax * bz
        rz = aw * bz + bw * az + ax * by - ay * bx
        rw = aw * bw - ax * bx - ay * by - az * bz
        out.append(w_rot * 2.0 * math.atan2(math.sqrt(rx * rx + ry * ry + rz * rz), abs(rw)))
    return out


def _weighted(weights: list[float], position: list[float], rotation: list[float]) -> float:
    total = 0.0
    for wk, a, b in zip(weights, position, rotation):
        total += wk * (a + b)
    return total
