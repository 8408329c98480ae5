"""Progress along an expert-demonstrated grasp trajectory (approach, pre-grasp, grasp).

One rule shared by the assistant and the simulated operator, so that the two agree on which
keypoint comes next: keypoint i is passed when the gripper is within tolerance of it, or when
the gripper lies beyond it on the demonstrated segment toward keypoint i+1 (positive progress
along the segment, within ``bypass_radius`` of its line). The bypass case is the operator
leading: someone who came straight down the approach line past the approach keypoint does not
back up to touch it, and an assistant that insisted would fight them short of the grasp. The
final keypoint (the grasp) is never passed.
"""

from __future__ import annotations

import math
from typing import Sequence

from common.quat_math import angle_between, dist3

__all__ = ["DEFAULT_BYPASS_RADIUS", "bypassed", "advance"]

#: 3 cm: on the demonstrated approach line, not merely somewhere near the object.
DEFAULT_BYPASS_RADIUS = 0.03


def bypassed(p: Sequence[float], kp: Sequence[Sequence[float]], i: int, bypass_radius: float) -> bool:
    """Whether position ``p`` lies past keypoint ``i`` on the line to keypoint ``i + 1``.
    ``kp``: (K, 3) keypoint positions (an array or a list of triples)."""
    x0, y0, z0 = kp[i]
    x1, y1, z1 = kp[i + 1]
    sx, sy, sz = x1 - x0, y1 - y0, z1 - z0
    length = math.sqrt(sx * sx + sy * sy + sz * sz)
    if length < 1e-9:
        return True  # coincident keypoints: reaching one reaches both
    dx, dy, dz = p[0] - x0, p[1] - y0, p[2] - z0
    along = (dx * sx + dy * sy + dz * sz) / length
    lateral = math.sqrt(max(0.0, (dx * dx + dy * dy + dz * dz) - along * along))
    return along > 0.0 and lateral <= bypass_radius


def advance(
    p: Sequence[float],
    q: Sequence[float],
    kp: Sequence[Sequence[float]],
    kq: Sequence[Sequence[float]],
    index: int,
    tol_m: float,
    tol_rad: float,
    bypass_radius: float = DEFAULT_BYPASS_RADIUS,
) -> int:
    """The index of the next unpassed keypoint, starting from ``index`` (never going back).
    ``kp`` (K, 3) and ``kq`` (K, 4): the trajectory's keypoints (arrays or lists of tuples).
    Plain floats (it runs for every grasp on every state): the same operations as the numpy
    geometry, to the bit (quat_math.dist3, angle_between)."""
    last = len(kp) - 1
    while index < last:
        within = dist3(kp[index], p) <= tol_m and angle_between(q, kq[index]) <= tol_rad
        if not (within or bypassed(p, kp, index, bypass_radius)):
            break
        index += 1
    return index
