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

import numpy as np

from common.geometry import quat_angle

__all__ = ["DEFAULT_BYPASS_RADIUS", "bypassed", "advance"]

#: 3 cm: on the demonstrated approach line, not merely somewhere near the object.
DEFAULT_BYPASS_RADIUS = 0.03


def bypassed(p: np.ndarray, kp: np.ndarray, i: int, bypass_radius: float) -> bool:
    """Whether position ``p`` lies past keypoint ``i`` on the line to keypoint ``i + 1``.
    ``kp``: (K, 3) keypoint positions."""
    seg = kp[i + 1] - kp[i]
    length = math.sqrt(float(seg @ seg))
    if length < 1e-9:
        return True  # coincident keypoints: reaching one reaches both
    d = p - kp[i]
    along = float(d @ seg) / length
    lateral = math.sqrt(max(0.0, float(d @ d) - along * along))
    return along > 0.0 and lateral <= bypass_radius


def advance(p: np.ndarray, q: np.ndarray, kp: np.ndarray, kq: np.ndarray, index: int, tol_m: float,
            tol_rad: float, bypass_radius: float = DEFAULT_BYPASS_RADIUS) -> int:
    """The index of the next unpassed keypoint, starting from ``index`` (never going back).
    ``kp`` (K, 3) and ``kq`` (K, 4): the trajectory's keypoints."""
    last = len(kp) - 1
    while index < last:
        within = float(np.linalg.norm(kp[index] - p)) <= tol_m and float(quat_angle(q, kq[index])) <= tol_rad
        if not (within or bypassed(p, kp, index, bypass_radius)):
            break
        index += 1
    return index
