"""Each grasp's next unreached keypoint, for the keypoint observation model (config.py).

The assistant follows each grasp's expert-demonstrated keypoints (approach, pre-grasp, grasp)
and so does the simulated operator; a person following a demonstrated path heads for the next
keypoint, not for the grasp itself. ``KeypointProgress`` keeps, per grasp, the index of its
next unreached keypoint by the rule the assistant and the operator share (common.keypoints:
within tolerance, or past it on the demonstrated segment to the next one; never going back;
the grasp itself is never passed), for all grasps at once, judging only each grasp's next
keypoint (and those after it that it passes).

Indices are flat: keypoint j of grasp x is ``first[x] + j`` in the scene's order, grasp by
grasp (the order of ``keypoint_poses``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.messages import Scene

__all__ = ["KeypointProgress", "keypoint_poses"]

#: A position or quaternion: an array or plain floats (the estimator passes float tuples).
Vector = np.ndarray | Sequence[float]


def keypoint_poses(scene: Scene) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(M, 3) positions and (M, 4) orientations of every keypoint of every grasp, grasp by
    grasp in the scene's order, and each grasp's keypoint count."""
    grasps = [g for obj in scene.objects for g in obj.grasps]
    kps = [kp.pose for g in grasps for kp in g.keypoints]
    return (
        np.array([k.position for k in kps], float),
        np.array([k.orientation for k in kps], float),
        [len(g.keypoints) for g in grasps],
    )


class KeypointProgress:
    """The next unreached keypoint of every grasp (module docstring)."""

    def __init__(
        self, kp: np.ndarray, kq: np.ndarray, counts: list[int], tol_m: float, tol_rad: float, bypass_radius: float
    ) -> None:
        self.kp = np.asarray(kp, float)
        kq = np.asarray(kq, float)
        self._kq = kq / np.linalg.norm(kq, axis=1, keepdims=True)
        self.first = np.cumsum([0] + list(counts[:-1])).astype(int)
        self.last = self.first + np.asarray(counts) - 1  # each grasp's grasp pose
        self.tol_m, self.tol_rad, self.bypass_radius = float(tol_m), float(tol_rad), float(bypass_radius)
        m = len(self.kp)
        # The segment from each keypoint to the next of its grasp (zero after a grasp pose).
        seg = np.zeros((m, 3))
        inner = np.ones(m, bool)
        inner[self.last] = False
        seg[inner] = self.kp[np.flatnonzero(inner) + 1] - self.kp[inner]
        length = np.linalg.norm(seg, axis=1)
        self._unit = seg / np.where(length > 1e-9, length, 1.0)[:, None]
        self._coincident = inner & (length < 1e-9)  # reaching one reaches both
        self._inner = inner
        self._cos_half_tol = float(np.cos(0.5 * self.tol_rad))
        self._first_list, self._last_list = self.first.tolist(), self.last.tolist()
        # Per keypoint, as Python floats for advance: position, unit segment, orientation.
        self._rows = list(zip(self.kp.tolist(), self._unit.tolist(), self._kq.tolist(), self._coincident.tolist()))
        self._tol2, self._radius2 = self.tol_m**2, self.bypass_radius**2
        self.index = self.first.copy()
        self._index_list = self._first_list

    def reset(self) -> None:
        """Every grasp back to its first keypoint (a new trial, or after a grasp)."""
        self.index = self.first.copy()
        self._index_list = self._first_list

    def advance(self, p: Vector, q: Vector) -> np.ndarray:
        """Advance past every keypoint the gripper pose (p, q) has reached or bypassed; returns
        the flat index of each grasp's next unreached keypoint, shape (N,).

        Only each grasp's current keypoint (and, when passed, the next) is judged, in Python
        floats: a few keypoints instead of all of them through a dozen numpy calls."""
        px, py, pz = p.tolist() if isinstance(p, np.ndarray) else p
        x, y, z, w = q.tolist() if isinstance(q, np.ndarray) else q
        n = math.sqrt(x * x + y * y + z * z + w * w)
        qx, qy, qz, qw = x / n, y / n, z / n, w / n
        rows, tol2, radius2, cos_half_tol = self._rows, self._tol2, self._radius2, self._cos_half_tol
        index = list(self._index_list)
        moved = False
        for g, (i, last) in enumerate(zip(index, self._last_list)):
            while i < last:
                # keypoint i (not a grasp pose) is passed when within both tolerances
                # (angle(q, kq) <= tol  <=>  |<q, kq>| >= cos(tol / 2) for unit quaternions), or
                # past it along its segment within the bypass radius, or coincident with the next
                (kx, ky, kz), (ux, uy, uz), (ax, ay, az, aw), coincident = rows[i]
                dx, dy, dz = px - kx, py - ky, pz - kz
                dist2 = dx * dx + dy * dy + dz * dz
                if not (dist2 <= tol2 and abs(ax * qx + ay * qy + az * qz + aw * qw) >= cos_half_tol):
                    along = dx * ux + dy * uy + dz * uz
                    if not ((along > 0.0 and dist2 - along * along <= radius2) or coincident):
                        break
                i += 1
            if i != index[g]:
                index[g], moved = i, True
        if moved:
            self._index_list = index
            self.index = np.array(index)
        return self.index
