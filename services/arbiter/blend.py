"""The linear blend of the paper: u* = alpha u_r + (1 - alpha) u_h.

Kept alone and strict (it raises on anything it cannot blend) so the formula the study
depends on is one line that tests can hold against the paper; the arbiter sanitizes what
arrives before calling it.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["blend"]


def blend(u_r: np.ndarray, u_h: np.ndarray, alpha: float) -> np.ndarray:
    """u* = alpha * u_r + (1 - alpha) * u_h for two (6,) twists (vx, vy, vz, wx, wy, wz).

    Raises ValueError when ``alpha`` is outside [0, 1] or a twist is not 6 finite numbers.
    """
    if not (isinstance(alpha, (int, float)) and math.isfinite(alpha) and 0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha: {alpha!r} is outside [0, 1]")
    u_r = _twist("u_r", u_r)
    u_h = _twist("u_h", u_h)
    return alpha * u_r + (1.0 - alpha) * u_h


def _twist(name: str, u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    if u.shape != (6,):
        raise ValueError(f"{name}: shape {u.shape}, expected (6,) (vx, vy, vz, wx, wy, wz)")
    if not np.all(np.isfinite(u)):
        raise ValueError(f"{name}: {u.tolist()} is not finite")
    return u
