"""Each grasp's next unreached keypoint, for the keypoint observation model (config.py).

The assistant follows each grasp's expert-demonstrated keypoints (approach, pre-grasp, grasp)
and so does the simulated operator; a person following a demonstrated path heads for the next
keypoint, not for the grasp itself. ``KeypointProgress`` keeps, per grasp, the index of its
next unreached keypoint by the rule the assistant and the operator share (common.keypoints:
within tolerance, or past it on the demonstrated segment to the next one; never going back;
the grasp itself is never passed), for all grasps at once: one numpy pass over the scene's
keypoints, then a short Python loop over the grasps.

Indices are flat: keypoint j of grasp x is ``first[x] + j`` in the scene's order, grasp by
grasp (the order of ``keypoint_poses``).
"""

from __future__ import annotations

import numpy as np

from common.messages import Scene

__all__ = ["KeypointProgress", "keypoint_poses"]


def keypoint_poses(scene: Scene) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(M, 3) positions and (M, 4) orientations of every keypoint of every grasp, grasp by
    grasp in the scene's order, and each grasp's keypoint count."""
    grasps = [g for obj in scene.objects for g in obj.grasps]
    kps = [kp.pose for g in grasps for kp in g.keypoints]
    return (np.array([k.position for k in kps], float), np.array([k.orientation for k in kps], float),
            [len(g.keypoints) for g in grasps])


class KeypointProgress:
    """The next unreached keypoint of every grasp (module docstring)."""

    def __init__(self, kp: np.ndarray, kq: np.ndarray, counts: list[int], tol_m: float, tol_rad: float,
                 bypass_radius: float) -> None:
        self.kp = np.asarray(kp, float)
        kq = np.asarray(kq, float)
        self._kq = kq / np.linalg.norm(kq, axis=1, keepdims=True)
        self.first = np.cumsum([0] + list(counts[:-1])).astype(int)
        self.last = self.first + np.asarray(counts) - 1           # each grasp's grasp pose
        self.tol_m, self.tol_rad, self.bypass_radius = float(tol_m), float(tol_rad), float(bypass_radius)
        m = len(self.kp)
        # The segment from each keypoint to the next of its grasp (zero after a grasp pose).
        seg = np.zeros((m, 3))
        inner = np.ones(m, bool)
        inner[self.last] = False
        seg[inner] = self.kp[np.flatnonzero(inner) + 1] - self.kp[inner]
        length = np.linalg.norm(seg, axis=1)
        self._unit = seg / np.where(length > 1e-9, length, 1.0)[:, None]
        self._coincident = inner & (length < 1e-9)             # reaching one reaches both
        self._inner = inner
        self._cos_half_tol = float(np.cos(0.5 * self.tol_rad))
        self._first_list, self._last_list = self.first.tolist(), self.last.tolist()
        self.index = self.first.copy()

    def reset(self) -> None:
        """Every grasp back to its first keypoint (a new trial, or after a grasp)."""
        self.index = self.first.copy()

    def advance(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Advance past every keypoint the gripper pose (p, q) has reached or bypassed; returns
        the flat index of each grasp's next unreached keypoint, shape (N,)."""
        d = p - self.kp                                           # (M, 3)
        dist2 = np.einsum("ij,ij->i", d, d)
        along = np.einsum("ij,ij->i", d, self._unit)
        # angle(q, kq) <= tol  <=>  |<q, kq>| >= cos(tol / 2) for unit quaternions
        cos_half = np.abs(self._kq @ (q / np.sqrt(q @ q)))
        within = (dist2 <= self.tol_m ** 2) & (cos_half >= self._cos_half_tol)
        bypassed = (along > 0.0) & (dist2 - along * along <= self.bypass_radius ** 2)
        passed = ((within | bypassed) & self._inner) | self._coincident
        if passed.any():
            flags = passed.tolist()
            index = self.index.tolist()
            for x, (i, last) in enumerate(zip(index, self._last_list)):
                while i < last and flags[i]:
                    i += 1
                index[x] = i
            self.index = np.array(index)
        return self.index
