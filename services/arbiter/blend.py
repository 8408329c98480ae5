"""The linear blend of the paper: u* = alpha u_r + (1 - alpha) u_h.

Kept alone and strict (it raises on anything it cannot blend) so the formula the study
depends on is one line that tests can hold against the paper; the arbiter sanitizes what
arrives before calling it.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["blend", "Twist6"]

Twist6 = tuple[float, float, float, float, float, float]


def blend(u_r: Sequence[float], u_h: Sequence[float], alpha: float) -> Twist6:
    """u* = alpha * u_r + (1 - alpha) * u_h for two (6,) twists (vx, vy, vz, wx, wy, wz), as a
    tuple of six floats (the numbers numpy's ``alpha * u_r + (1 - alpha) * u_h`` gives).

    Raises ValueError when ``alpha`` is outside [0, 1] or a twist is not 6 finite numbers.
    """
    if not (isinstance(alpha, (int, float)) and math.isfinite(alpha) and 0.0 <= alpha <= 1.0):
        raise ValueError(f"alpha: {alpha!r} is outside [0, 1]")
    u_r = _twist("u_r", u_r)
    u_h = _twist("u_h", u_h)
    rest = 1.0 - alpha
    return tuple(alpha * r + rest * h for r, h in zip(u_r, u_h))  # type: ignore[return-value]


def _twist(name: str, u: Sequence[float]) -> Twist6:
    """``u`` as six finite floats, or ValueError. A tuple of six floats (what the arbiter passes)
    is checked as it is; anything else goes through numpy, which judges its shape."""
    if not (type(u) is tuple and len(u) == 6 and all(type(x) is float for x in u)):
        array = np.asarray(u, dtype=float)
        if array.shape != (6,):
            raise ValueError(f"{name}: shape {array.shape}, expected (6,) (vx, vy, vz, wx, wy, wz)")
        u = tuple(array.tolist())
    if not all(map(math.isfinite, u)):
        raise ValueError(f"{name}: {list(u)} is not finite")
    return u  # type: ignore[return-value]
