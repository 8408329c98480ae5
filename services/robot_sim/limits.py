"""Where the arm may be: above the table and inside the workspace box, as depths of body points.

The forbidden regions, in ``base_link``:

- **the table's solid**: the table's footprint (``scene.table``: pose = centre of the top
  surface, size = extent) grown by ``margin`` on every side, from the top surface plus
  ``margin`` down to the floor (and, for simplicity, below it);
- **outside the workspace box** ``[workspace_min, workspace_max]``.

``depths(points)`` gives, per point (see body.py), how deep it is inside the forbidden regions:
0 for an allowed point (a point on a boundary is allowed), else the distance it must travel to
get out (the table solid's penetration depth, plus the distance to the workspace box).
``within_speed_limits`` scales a commanded twist into the speed limits (robot_sim and the ROS
bridge, services/robot_ros, both use it). ``escapes(points)`` gives the unit direction of that shortest way out, for
sliding along a
boundary instead of stopping at it; out of the table it is up whenever up is at most
``RIDE_UP`` longer than sideways, so a point grazing the table's (grown) edge rides up over it.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from common.messages import Table
from services.robot_sim.body import quat_to_matrix

__all__ = ["BodyLimits", "RIDE_UP", "within_speed_limits"]

#: Out of the table's solid, up is preferred over sideways when it is at most this much (m)
#: longer: a gripper slid along the top whose palm dips a few micrometres below the margin (a
#: slight tilt) rides over the table's front edge instead of being held back at it.
RIDE_UP = 0.002


def within_speed_limits(values: list[float], max_v: float, max_w: float) -> list[float] | None:
    """None if the twist ``values`` (six finite floats) is within both speed limits (m/s of the
    linear part, rad/s of the angular part), else the twist scaled down as a whole to fit. Works
    on ``twist / max|twist|`` (components in [-1, 1]), so finite values as large as 1e308
    neither overflow nor lose their direction."""
    big = max(map(abs, values))
    if big == 0.0:
        return None
    unit = [v / big for v in values]
    lin = math.sqrt(unit[0] * unit[0] + unit[1] * unit[1] + unit[2] * unit[2])
    ang = math.sqrt(unit[3] * unit[3] + unit[4] * unit[4] + unit[5] * unit[5])
    scale = big
    if lin > 0.0:
        scale = min(scale, max_v / lin)
    if ang > 0.0:
        scale = min(scale, max_w / ang)
    return None if scale >= big else [u * scale for u in unit]


class BodyLimits:
    """The table solid and the workspace box of one scene and config."""

    def __init__(
        self, table: Table, margin: float, workspace_min: Sequence[float], workspace_max: Sequence[float]
    ) -> None:
        self.margin = float(margin)
        self.table_center = np.array(table.pose.position, dtype=float)
        self.table_axes = quat_to_matrix(table.pose.orientation)  # columns: the table's x, y, z in base_link
        self.table_half = np.array([0.5 * table.size[0] + self.margin, 0.5 * table.size[1] + self.margin])
        self.table_top = self.table_center[2] + self.margin  # in the table's frame: z_local <= margin is solid
        self.lo = np.array(workspace_min, dtype=float)
        self.hi = np.array(workspace_max, dtype=float)
        self._lo, self._hi = self.lo.tolist(), self.hi.tolist()
        # Upright (turned about z at most): a point at or above the grown top is clear of it.
        self._upright = bool(np.allclose(self.table_axes[:, 2], (0.0, 0.0, 1.0), atol=1e-12))

    def allowed(self, points: np.ndarray) -> bool:
        """Whether every point is allowed (all depths 0); cheap when they are: two reductions,
        the table checked point by point only if some point is below its grown top."""
        x0, y0, z0 = np.minimum.reduce(points, axis=0).tolist()  # the ufuncs: ndarray.min's wrapper costs as much
        x1, y1, z1 = np.maximum.reduce(points, axis=0).tolist()
        lo, hi = self._lo, self._hi
        if x0 < lo[0] or y0 < lo[1] or z0 < lo[2] or x1 > hi[0] or y1 > hi[1] or z1 > hi[2]:
            return False
        if self._upright and z0 >= self.table_top:
            return True
        return not np.any(self._table_depth(self._table_local(points)) > 0.0)

    def _table_local(self, points: np.ndarray) -> np.ndarray:
        return (points - self.table_center) @ self.table_axes

    def _table_depth(self, local: np.ndarray) -> np.ndarray:
        side = self.table_half - np.abs(local[:, :2])
        depth = np.minimum(np.minimum(side[:, 0], side[:, 1]), self.margin - local[:, 2])
        return np.maximum(depth, 0.0)

    def depths(self, points: np.ndarray) -> np.ndarray:
        """(P,) how far each point is inside the forbidden regions (0 = allowed)."""
        outside = np.maximum(np.maximum(self.lo - points, points - self.hi), 0.0)
        workspace = np.sqrt(np.einsum("ij,ij->i", outside, outside))
        return workspace + self._table_depth(self._table_local(points))

    def escapes(self, points: np.ndarray) -> np.ndarray:
        """(P, 3) unit direction out of the forbidden region for each violating point (the
        workspace's first, else the table's nearest face, up if within RIDE_UP of it), zero
        for allowed points."""
        out = np.zeros_like(points)
        toward_box = np.clip(points, self.lo, self.hi) - points
        norm = np.linalg.norm(toward_box, axis=1)
        ws = norm > 0.0
        out[ws] = toward_box[ws] / norm[ws, None]
        local = self._table_local(points)
        depth = self._table_depth(local)
        table = (depth > 0.0) & ~ws
        if table.any():
            loc = local[table]
            side = self.table_half - np.abs(loc[:, :2])
            up = self.margin - loc[:, 2]
            face = np.where(up <= side.min(axis=1) + RIDE_UP, 2, np.argmin(side, axis=1))
            direction = np.zeros_like(loc)
            rows = np.arange(len(loc))
            direction[rows, face] = np.where(face < 2, np.sign(loc[rows, np.minimum(face, 1)]), 1.0)
            direction[(face < 2) & (direction[rows, np.minimum(face, 1)] == 0.0), 2] = 1.0  # dead centre: up
            out[table] = direction @ self.table_axes.T
        return out
