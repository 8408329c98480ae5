"""Pose geometry shared by inference and arbiter: the distance of the brief, the twist
integration tau(s, u), and the modal action set U.

A pose is a pair of arrays: position ``p`` (..., 3) in metres and unit quaternion ``q``
(..., 4) as (x, y, z, w), both in ``base_link``. Every function broadcasts over leading axes,
so the inference can score all grasps against all actions in one call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from common.messages import Pose

__all__ = [
    "DEFAULT_W_ROT",
    "quat_mul",
    "quat_conj",
    "quat_exp",
    "quat_log",
    "quat_angle",
    "pose_distance",
    "tau",
    "ActionSet",
    "pose_arrays",
    "to_pose",
]

#: Metres of distance that one radian of orientation error counts as. 0.1 m/rad makes a 90
#: degree twist of the wrist weigh like 16 cm of travel: rotation matters, but position
#: dominates while the gripper is far away.
DEFAULT_W_ROT = 0.1


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (x, y, z, w) quaternions."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    # (aw bv + bw av + av x bv, aw bw - av . bv): the vector form keeps this to a few calls.
    vec = aw * bv + bw * av + np.cross(av, bv)
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([vec, w], axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, float)
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector ``rotvec`` (axis * angle, rad)."""
    rotvec = np.asarray(rotvec, float)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its limit 1/2 at zero so tiny rotations stay exact.
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([rotvec * k, np.cos(half)], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion; inverse of quat_exp."""
    q = np.asarray(q, float)
    q = np.where(q[..., 3:] < 0, -q, q)  # the short way round
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    # angle/s -> 2 as s -> 0, so tiny rotations stay exact.
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[..., :3] * k


def quat_angle(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Geodesic angle (rad, in [0, pi]) between two orientations; q and -q are the same."""
    r = quat_mul(quat_conj(qa), qb)
    # atan2 of the half-angle is accurate near 0 and pi, unlike arccos of the dot product.
    return 2.0 * np.arctan2(np.linalg.norm(r[..., :3], axis=-1), np.abs(r[..., 3]))


def pose_distance(
    pa: np.ndarray, qa: np.ndarray, pb: np.ndarray, qb: np.ndarray, w_rot: float = DEFAULT_W_ROT
) -> np.ndarray:
    """dist(a, b) = |p_a - p_b| + w_rot * angle(q_a, q_b) (m). A metric on poses."""
    return np.linalg.norm(np.asarray(pa, float) - pb, axis=-1) + w_rot * quat_angle(qa, qb)


def tau(p: np.ndarray, q: np.ndarray, twist: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose after holding ``twist`` for ``dt`` seconds.

    The twist is (v, w) of gripper_link's origin expressed in base_link (the convention of
    the whole rig, pinocchio's LOCAL_WORLD_ALIGNED). Held constant, the origin moves on a
    straight line and the gripper turns about its own origin: p' = p + v dt and
    q' = exp(w dt) * q. This is the SE(3) exponential in that frame convention, and it is
    exactly invertible: tau(tau(s, u), -u) = s.
    """
    twist = np.asarray(twist, float)
    p_next = np.asarray(p, float) + twist[..., :3] * dt
    q_next = quat_mul(quat_exp(twist[..., 3:] * dt), q)
    return p_next, q_next


@dataclass(frozen=True)
class ActionSet:
    """The modal controller's unit actions U (the brief): position mode +/-x, +/-y, +/-z at
    ``linear_speed`` (m/s), then angular mode +/-roll, +/-pitch, +/-yaw at ``angular_speed``
    (rad/s), all in base_link. Index i < 6 is a position-mode action, i >= 6 angular."""

    linear_speed: float = 0.10
    angular_speed: float = 0.50

    def __post_init__(self) -> None:
        for name in ("linear_speed", "angular_speed"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 < v <= 10.0):
                raise ValueError(f"{name}: {v} is outside (0, 10]")

    NAMES = ("+x", "-x", "+y", "-y", "+z", "-z", "+roll", "-roll", "+pitch", "-pitch", "+yaw", "-yaw")

    @cached_property
    def _scale(self) -> tuple[float, ...]:
        return (float(self.linear_speed),) * 3 + (float(self.angular_speed),) * 3

    @property
    def twists(self) -> np.ndarray:
        """(12, 6) array of the unit actions' twists."""
        u = np.zeros((12, 6))
        for axis in range(6):
            speed = self.linear_speed if axis < 3 else self.angular_speed
            u[2 * axis, axis] = speed
            u[2 * axis + 1, axis] = -speed
        return u

    def __len__(self) -> int:
        return 12

    def nearest(self, twist: np.ndarray | Sequence[float], min_fraction: float = 0.05) -> int | None:
        """Index of the action in U nearest to an observed ``twist``, or None when the twist is
        below ``min_fraction`` of the speed limits on every axis (no input). Axes are compared
        in units of their speed limit, so linear and angular commands weigh alike."""
        # Plain floats (this runs on every command): the numbers numpy's twist / scale gives.
        values = twist.tolist() if isinstance(twist, np.ndarray) else twist
        scaled = [float(v) / s for v, s in zip(values, self._scale, strict=True)]
        if not all(map(math.isfinite, scaled)):
            return None
        size = [abs(v) for v in scaled]
        top = max(size)
        if top < min_fraction:
            return None
        axis = size.index(top)  # the first of equal maxima, as np.argmax
        return 2 * axis + (0 if scaled[axis] > 0 else 1)

    @staticmethod
    def mode_of(index: int) -> str:
        return "position" if index < 6 else "angular"


def pose_arrays(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(p, q) arrays of a message Pose."""
    return np.array(pose.position, float), np.array(pose.orientation, float)


def to_pose(p: np.ndarray, q: np.ndarray) -> Pose:
    """A message Pose from arrays, with q normalized and w >= 0 for a canonical sign.
    Plain floats rather than numpy per element: this runs for every pose of every message."""
    x, y, z = (float(v) for v in np.asarray(p, float).tolist())
    qx, qy, qz, qw = np.asarray(q, float).tolist()
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if qw < 0.0:
        n = -n
    return Pose((x, y, z), (qx / n, qy / n, qz / n, qw / n))
