"""Scalar pose arithmetic on float tuples, for hot paths over a handful of poses.

The same conventions and formulas as common.geometry ((x, y, z, w) quaternions, Hamilton
product, dist = |dp| + w_rot * angle), written with ``math`` because at the sizes of one
assistant decision (a few grasps, ~16 candidate twists) numpy's per-call overhead costs more
than the arithmetic. tests/test_quat_math.py holds the two implementations together.
"""

from __future__ import annotations

import math

__all__ = ["Vec3", "Quat", "conj", "mul", "exp_rotvec", "log", "angle", "dist3", "straight_line",
           "expected_distance"]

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


def dist3(a: tuple[float, ...], b: tuple[float, ...]) -> float:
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
    px, py, pz = p[0] + u[0] * dt, p[1] + u[1] * dt, p[2] + u[2] * dt
    ax, ay, az, aw = mul(turn, q)
    total = 0.0
    for wk, kp, (bx, by, bz, bw) in zip(weights, kps, kq_conjs):
        dx, dy, dz = px - kp[0], py - kp[1], pz - kp[2]
        # the angle of (turn * q) * conj(k_q), mul and angle inlined: this is the inner loop
        rx = aw * bx + bw * ax + ay * bz - az * by
        ry = aw * by + bw * ay + az * bx - ax * bz
        rz = aw * bz + bw * az + ax * by - ay * bx
        rw = aw * bw - ax * bx - ay * by - az * bz
        total += wk * (math.sqrt(dx * dx + dy * dy + dz * dz)
                       + w_rot * 2.0 * math.atan2(math.sqrt(rx * rx + ry * ry + rz * rz), abs(rw)))
    return total
