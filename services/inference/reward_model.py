"""Fast rewards and likelihoods for one scene: what runs on every user command.

``RewardModel`` computes R_x(s, u) = dist(s, x) - dist(tau(s, u), x) (Eq. 3) for every grasp
x and action u, the same numbers as ``observation.rewards`` to rounding (the tests compare
them), and the Boltzmann likelihood of Eq. 4. What does not depend on the gripper pose is
precomputed; arrays are laid out action by action, (U, N), so every numpy loop runs over the
N states; scratch arrays are reused (fresh ones of this size cost page faults). Per call:

- Position: with d = p - p_x, |d + v dt|^2 = |d|^2 + 2 dt v.d + dt^2 |v|^2 for every linear
  action and the current pose (v = 0), a product over [d, d * d].
- Orientation: angle() is twice the half-angle atan2(|v|, |w|) of the relative rotation
  r = q' * conj(q_x), as in the reference, for q' = q and for q' = exp(w dt) q per angular
  action. Two paths:
  - direct (at most ``FEW_STATES`` states, or turns too large for the series): r for every
    turn is a product with q and the half-angles come from np.arctan2. Everything is fused
    into a handful of numpy calls (``_Direct``), because at small N each call costs about a
    microsecond whatever its size, more than its arithmetic.
  - series (many states), where one transcendental per element is what costs: the rotated r
    are derived from r = q * conj(q_x) = (v, w0): exp(w dt) = (s n, c) gives
    w' = c w0 - s n.v and |v'|^2 = |v|^2 + s^2 w0^2 - (s n.v)^2 + 2 c w0 (s n.v); and the
    difference of two half-angles, at most |w dt| / 2 by the triangle inequality, is the
    asin of their cross product (all four are unit quaternions), a short series exact to
    ~1e-14.

Actions without a linear (angular) part get exactly zero position (orientation) reward, as in
the reference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.geometry import DEFAULT_W_ROT, quat_conj, quat_exp

__all__ = ["FEW_STATES", "RewardModel", "SERIES_ABOVE_STATES"]

#: A position or quaternion: an array or plain floats (the estimator passes float tuples).
Vector = np.ndarray | Sequence[float]

#: At or below this many states the direct path runs (see the docstring); above, the series
#: path, when the turns are small enough for it. Measured on the bench machine (1.2 us per
#: numpy call), ``likelihood`` on the direct path takes 22 us at N = 12 where the former
#: elementwise arctan2 path took 44, and both ~140 us at N = 256; above, the series is faster.
FEW_STATES = 256

#: The series path runs above this many states (when the turns allow it): FEW_STATES.
SERIES_ABOVE_STATES = FEW_STATES

#: L(a) @ b = a * b for (x, y, z, w) quaternions: L(a) = a[_L_INDEX] * _L_SIGN.
_L_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_L_SIGN = np.array([[1.0, -1.0, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0], [-1.0, 1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, 1.0]])


def _left_matrix(quats: np.ndarray) -> np.ndarray:
    """L(a) (..., 4, 4) with L(a) @ b = a * b, for (..., 4) quaternions a."""
    return np.asarray(quats, dtype=float)[..., _L_INDEX] * _L_SIGN


def _asin_coefficients(x_max: float) -> tuple[float, ...] | None:
    """c_j of asin(x) = x (c_0 + c_1 x^2 + c_2 x^4 + ...), as many as keep the relative error
    below 1e-14 (1e-17 m on a reward of a millimetre) for |x| <= x_max; None past 8 terms."""
    coef = [math.comb(2 * j, j) / 4**j / (2 * j + 1) for j in range(9)]
    for k in range(1, 9):  # the terms shrink geometrically (ratio < x^2): bound the tail
        if coef[k] * x_max ** (2 * k) / (1.0 - x_max**2) < 1e-14:
            return tuple(coef[:k])
    return None


def _index(indices: np.ndarray) -> slice | np.ndarray:
    """A slice when ``indices`` are consecutive (a view, cheaper than fancy indexing)."""
    if len(indices) and np.all(np.diff(indices) == 1):
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices


class _Direct:
    """All rewards in six numpy calls, and the likelihood in four more, by fused products.

    1. y = [p, q, 1] times one matrix gives every turned relative rotation r = exp(w dt) q
       conj(q_x) (the identity turn first) and d = p - p_x, for every grasp;
    2. squaring them and one more product gives |d + v dt|^2 for the current pose and every
       linear action, and |r_xyz|^2, r_w^2 for the current pose and every turn;
    3. one sqrt and one arctan2 turn those into distances and half-angles, the "values";
    4. the rewards are one linear map of the values: R_u = dist_0 - dist_u (a linear action),
       2 w_rot (half_0 - half_u) (a turn), the sum of both for an action doing both.
    The likelihood needs only beta (R_u - R_chosen) per action, one more linear map, so no
    maximum is taken: 1 / p(chosen | x) = sum_u exp(beta (R_u - R_chosen)). The arithmetic is
    that of the reference (d subtracted first, no expanded squares): as exact near a grasp."""

    def __init__(
        self,
        gp: np.ndarray,
        gq_conj: np.ndarray,
        v: np.ndarray,
        w: np.ndarray,
        lin: np.ndarray,
        ang: np.ndarray,
        w_rot: float,
    ) -> None:
        n, n_actions = gp.shape[1], len(v)
        n_lin, n_ang = len(lin), len(ang)
        n_t = 4 * (n_ang + 1)  # rows of every r, turn by turn
        turns = np.concatenate([[[0.0, 0.0, 0.0, 1.0]], quat_exp(w[ang])])  # identity first
        # L(turn) L(q) conj(q_x) is linear in q: first[k] is its coefficient of q_k.
        left = np.einsum("aij,kjl->kail", _left_matrix(turns), _left_matrix(np.eye(4)))
        # 1: y @ first = [r, d] row by row (flattened, as matmul writes a vector)
        first = np.zeros((8, n_t + 3, n))
        first[3:7, :n_t] = np.einsum("kail,lm->kaim", left, gq_conj).reshape(4, n_t, n)
        first[[0, 1, 2], [n_t, n_t + 1, n_t + 2]] = 1.0
        first[7, n_t:] = -gp
        self._first = first.reshape(8, -1)
        self._y = np.zeros(8)
        self._y[7] = 1.0
        # 2: x = [r, d, r^2, d^2, 1]; second @ x[n_t:] (r itself is not needed: fewer columns)
        self._x = np.zeros((2 * n_t + 7, n))
        self._x[-1] = 1.0
        self._rd, self._rd_flat = self._x[: n_t + 3], self._x[: n_t + 3].reshape(-1)
        self._squares, self._used = self._x[n_t + 3 : -1], self._x[n_t:]
        moves = np.vstack([np.zeros((1, 3)), v[lin]])  # the current pose first
        second = np.zeros((n_lin + 1 + 2 * (n_ang + 1), n_t + 7))  # columns: d, r^2, d^2, 1
        second[: n_lin + 1, :3] = 2.0 * moves  # |d + v|^2 = 2 v.d + |d|^2 + |v|^2
        second[: n_lin + 1, n_t + 3 : n_t + 6] = 1.0
        second[: n_lin + 1, -1] = (moves**2).sum(axis=1)
        for t in range(n_ang + 1):
            second[n_lin + 1 + t, 3 + 4 * t : 6 + 4 * t] = 1.0  # |r_xyz|^2
            second[n_lin + n_ang + 2 + t, 6 + 4 * t] = 1.0  # r_w^2
        self._second = second
        # 3: values = [dist_0, dist per linear action, half_0, half per turn]
        self._products = np.empty((len(second), n))
        self._values = self._products[: n_lin + n_ang + 2]
        self._sin, self._cos = self._products[n_lin + 1 : n_lin + n_ang + 2], self._products[n_lin + n_ang + 2 :]
        # 4: R = combine @ values
        combine = np.zeros((n_actions, n_lin + n_ang + 2))
        combine[lin, 0], combine[lin, 1 + np.arange(n_lin)] = 1.0, -1.0
        combine[ang, n_lin + 1], combine[ang, n_lin + 2 + np.arange(n_ang)] = 2.0 * w_rot, -2.0 * w_rot
        self._combine = combine
        self._beta: float | None = None  # the scale of _scaled and _gaps
        self._scaled: np.ndarray = combine
        self._gaps: list[np.ndarray] = []
        self._z = np.empty((n_actions, n))
        self._ones = np.ones(n_actions)

    def values(self, p: Vector, q: Vector) -> np.ndarray:
        """Distances and half-angles for the gripper pose (p, q), see the class docstring.
        q need not be unit: r scales with |q|, which atan2 does not see."""
        self._y[:3], self._y[3:7] = p, q
        np.matmul(self._y, self._first, out=self._rd_flat)
        np.multiply(self._rd, self._rd, out=self._squares)
        products = np.matmul(self._second, self._used, out=self._products)
        np.sqrt(products, out=products)
        np.arctan2(self._sin, self._cos, out=self._sin)  # atan2(|r_xyz|, |r_w|): the half-angle
        return self._values

    def _use_beta(self, beta: float) -> None:
        """The linear maps for ``beta``: beta R, and beta (R - R_chosen) for every chosen."""
        if beta != self._beta:
            self._beta, self._scaled = beta, beta * self._combine
            self._gaps = list(self._scaled[None, :, :] - self._scaled[:, None, :])

    def rewards(self, p: Vector, q: Vector, scale: float, out: np.ndarray) -> np.ndarray:
        """``scale`` * R at (p, q), (U, N), into ``out``."""
        self._use_beta(scale)
        return np.matmul(self._scaled, self.values(p, q), out=out)

    def likelihood(self, p: Vector, q: Vector, chosen: int, beta: float, weight: float = 1.0) -> np.ndarray:
        """p(chosen | x) ** weight for every grasp, a new array. |beta (R_u - R_chosen)| <= 2
        beta max |R|, so while beta max |R| < 300 no exp overflows."""
        self._use_beta(beta)
        z = np.matmul(self._gaps[chosen], self.values(p, q), out=self._z)
        np.exp(z, out=z)
        total = self._ones @ z  # 1 / p(chosen | x)
        if weight == 1.0:
            return np.reciprocal(total, out=total)
        return np.power(total, -weight, out=total)  # the same one call


class RewardModel:
    """R_x(s, u) and p(u | x) for fixed grasps (``grasp_p`` (N, 3), ``grasp_q`` (N, 4)) and
    actions (``twists`` (U, 6)), with tau over ``dt`` and dist weighing rotation by ``w_rot``."""

    def __init__(
        self, grasp_p: np.ndarray, grasp_q: np.ndarray, twists: np.ndarray, dt: float, w_rot: float = DEFAULT_W_ROT
    ) -> None:
        gp, gq, u = (np.asarray(a, dtype=float) for a in (grasp_p, grasp_q, twists))
        if gp.ndim != 2 or gp.shape[1] != 3 or gq.shape != (len(gp), 4) or len(gp) == 0:
            raise ValueError(f"grasp_p, grasp_q: shapes {gp.shape}, {gq.shape}, expected (N, 3), (N, 4)")
        if u.ndim != 2 or u.shape[1] != 6 or len(u) == 0 or not np.all(np.isfinite(u)):
            raise ValueError(f"twists: shape {u.shape}, expected (U, 6), finite")
        self.n_states, self.n_actions = n, _ = len(gp), len(u)
        self.w_rot, self.dt = float(w_rot), float(dt)
        v, w = u[:, :3] * dt, u[:, 3:] * dt
        lin, ang = np.flatnonzero(np.any(v != 0.0, axis=1)), np.flatnonzero(np.any(w != 0.0, axis=1))
        self._gp = np.ascontiguousarray(gp.T)  # (3, N)
        # orientation, unit grasp quaternions (angle() is scale-free, so nothing changes)
        gq = gq / np.linalg.norm(gq, axis=1, keepdims=True)
        self._gq_conj = np.ascontiguousarray(quat_conj(gq).T)  # (4, N)
        angle = np.linalg.norm(w[ang], axis=1)
        half_step = 0.5 * float(np.max(angle, initial=0.0))
        self._asin = _asin_coefficients(math.sin(half_step)) if half_step < 0.5 else None
        self._direct: _Direct | None = None
        if n <= FEW_STATES or self._asin is None:
            self._direct = _Direct(self._gp, self._gq_conj, v, w, lin, ang, self.w_rot)
        else:
            self._init_series(v, w, lin, ang, angle)
        self._buf = np.zeros((self.n_actions, n))
        #: max |R| over every pose and action: dist is a metric, so |R| <= dist(s, tau(s, u)).
        self.reward_bound = float(np.max(np.linalg.norm(v, axis=1) + self.w_rot * np.linalg.norm(w, axis=1)))
        self._half_log_actions = 0.5 * math.log(self.n_actions)
        self._ones_u = np.ones(self.n_actions)

    def _init_series(self, v: np.ndarray, w: np.ndarray, lin: np.ndarray, ang: np.ndarray, angle: np.ndarray) -> None:
        """What the series path precomputes (see the module docstring)."""
        n = self.n_states
        self._n_lin, self._n_ang = nl, na = len(lin), len(ang)
        self._lin, self._ang = _index(lin), _index(ang)
        # Every action of U either moves or turns; other action sets take a general assembly.
        self._simple = (
            isinstance(self._lin, slice)
            and isinstance(self._ang, slice)
            and nl + na == self.n_actions
            and not len(np.intersect1d(lin, ang))
        )
        # position: |d + v dt|^2 = [2 v dt, 1, 1, 1] . [d, d * d] + |v dt|^2, row 0 the current pose
        self._v2 = np.hstack([np.vstack([np.zeros((1, 3)), 2.0 * v[lin]]), np.ones((nl + 1, 3))])
        self._vsq = np.concatenate([[0.0], (v[lin] ** 2).sum(axis=1)])[:, None]
        self._scale, self._v2s, self._vsqs = 1.0, self._v2, self._vsq  # for the last scale used
        half_sin = np.sin(0.5 * angle)[:, None]
        self._sn = w[ang] / np.where(angle > 0.0, angle, 1.0)[:, None] * half_sin  # s n, (A, 3)
        self._c = np.cos(0.5 * angle)[:, None]
        self._c2, self._s2 = 2.0 * self._c, half_sin**2
        self._ones = np.ones(self.n_actions)
        self._work = {
            name: np.empty(shape)
            for name, shape in {
                "d": (6, n),
                "dist": (nl + 1, n),
                "r0": (4, n),
                "vsq": (n,),
                "sp": (na, n),
                "cos1": (na, n),
                "sin1": (na, n),
                "tmp": (na, n),
            }.items()
        }

    # --- rewards ---
    def rewards(self, p: Vector, q: Vector) -> np.ndarray:
        """R_x(s, u) at the gripper pose (p, q): shape (N, U), metres (a new array)."""
        return self._fill(p, q, 1.0).T.copy()

    def _fill(self, p: Vector, q: Vector, scale: float) -> np.ndarray:
        """``scale`` * the rewards, written into the (U, N) buffer."""
        out = self._buf
        if self._direct is not None:
            return self._direct.rewards(p, q, scale, out)
        p = np.asarray(p, dtype=float)
        q = np.asarray(q, dtype=float)
        if self._simple:
            self._position_gain(p, out[self._lin], scale)
            self._angle_gain_series(q, out[self._ang], scale)
            return out
        out.fill(0.0)
        if self._n_lin:
            out[self._lin] += self._position_gain(p, np.empty((self._n_lin, self.n_states)), scale)
        if self._n_ang:
            out[self._ang] += self._angle_gain_series(q, np.empty((self._n_ang, self.n_states)), scale)
        return out

    def _position_gain(self, p: np.ndarray, rows: np.ndarray, scale: float) -> np.ndarray:
        """|p - p_x| - |p + v dt - p_x| for every linear action (rows) and grasp (columns)."""
        w = self._work
        d = w["d"]  # [d, d * d], (6, N)
        np.subtract(p[:, None], self._gp, out=d[:3])
        np.multiply(d[:3], d[:3], out=d[3:])
        if scale != self._scale:  # scale^2 into the products: sqrt then gives scale |d + v dt|
            self._scale, self._v2s, self._vsqs = scale, self._v2 * scale**2, self._vsq * scale**2
        dist = np.matmul(self._v2s, d, out=w["dist"])
        dist += self._vsqs
        np.sqrt(dist, out=dist)  # |d + v dt|, row 0: |d|
        return np.subtract(dist[0], dist[1:], out=rows)

    def _angle_gain_series(self, q: np.ndarray, rows: np.ndarray, scale: float) -> np.ndarray:
        """w_rot (angle(q, q_x) - angle(exp(w dt) q, q_x)) for every angular action (rows) and
        grasp (columns), into ``rows``: few passes over the states and no transcendental."""
        w = self._work
        q = q / math.sqrt(q @ q)  # x below needs unit r
        r = np.matmul(_left_matrix(q), self._gq_conj, out=w["r0"])  # q * conj(q_x)
        vec, w0 = r[:3], r[3]
        vsq = np.einsum("ij,ij->j", vec, vec, out=w["vsq"])
        sp = np.matmul(self._sn, vec, out=w["sp"])  # s n.v, (A, N)
        cos1 = np.multiply(w0, self._c, out=w["cos1"])  # |c w0 - s n.v|
        cos1 -= sp
        np.abs(cos1, out=cos1)
        sin1 = np.multiply(w0, self._c2, out=w["sin1"])  # |v'|^2, then |v'|
        sin1 -= sp
        sin1 *= sp
        sin1 += np.multiply(w0 * w0, self._s2, out=w["tmp"])
        sin1 += vsq
        np.maximum(sin1, 0.0, out=sin1)  # rounding near 0
        np.sqrt(sin1, out=sin1)
        # x = sin(half0 - half1) = sin0 cos1 - cos0 sin1 and the reward is k asin(x) with
        # k = 2 w_rot scale; with X = k x it is X (1 + c_1 X^2 / k^2 + c_2 X^4 / k^4 + ...).
        k = 2.0 * self.w_rot * scale
        big_x = np.multiply(cos1, k * np.sqrt(vsq), out=cos1)
        big_x -= np.multiply(sin1, k * np.abs(w0), out=sin1)
        x2 = np.multiply(big_x, big_x, out=w["tmp"])
        assert self._asin is not None  # the series is for it
        coef = [c / k ** (2 * j) for j, c in enumerate(self._asin)]
        np.multiply(x2, coef[-1], out=rows)
        for c in coef[-2:0:-1]:  # Horner in X^2
            rows += c
            rows *= x2
        rows += 1.0
        rows *= big_x
        return rows

    # --- observation probabilities ---
    def likelihood(self, p: Vector, q: Vector, chosen: int, beta: float, weight: float = 1.0) -> np.ndarray:
        """p(u = chosen | x) ** weight at the gripper pose (p, q) for every grasp: shape (N,).

        ``weight`` tempers the likelihood: an observation that covers ``weight`` control
        periods counts as that many observations of the same action (the estimator's rule,
        see GoalEstimator). |beta R| <= beta * reward_bound, so p(chosen | x) >= exp(-2 beta
        reward_bound) / U; while max(weight, 1) * (beta * reward_bound + ln(U) / 2) is below
        300, every exp(beta R) lies in [1e-130, 1e130], every exp(beta (R_u - R_chosen)) of
        the direct path in [1e-261, 1e261], the tempered likelihood above 1e-261, and the
        ratio is taken directly; above, the log-space path is used."""
        if not beta >= 0.0:
            raise ValueError(f"beta: {beta} must be >= 0")
        if not (weight >= 0.0 and weight < math.inf):
            raise ValueError(f"weight: {weight} must be finite and >= 0")
        if max(weight, 1.0) * (beta * self.reward_bound + self._half_log_actions) >= 300.0:
            return np.exp(self.log_likelihood(p, q, chosen, beta, weight))
        if self._direct is not None:
            return self._direct.likelihood(p, q, chosen, beta, weight)
        z = self._fill(p, q, beta)
        np.exp(z, out=z)
        lik = z[chosen] / (self._ones @ z)  # a product sums faster than .sum(axis=0)
        return lik if weight == 1.0 else np.power(lik, weight, out=lik)

    def relative_likelihood(self, p: Vector, q: Vector, chosen: int, beta: float, least: float = 0.0) -> np.ndarray:
        """p(u = chosen | x) for every grasp with each state's rewards divided by its best
        action's (``InferenceConfig.relative_rewards``): exp(beta R / s) / sum_u exp(...) with
        s = max(R_best, least), scale-free while the best action makes at least ``least`` (m)
        of progress. ``least`` > 0 keeps a target closer than one step (where R_best -> 0)
        from blowing every other action's share up. Shape (N,), a new array."""
        if not beta >= 0.0:
            raise ValueError(f"beta: {beta} must be >= 0")
        r = self._fill(p, q, 1.0)  # (U, N)
        # the ufuncs' reduce rather than ndarray.max: the same maxima, without its wrapper
        scale = np.maximum(np.maximum.reduce(r, axis=0), max(least, 1e-12))
        z = r * (beta / scale)
        z -= np.maximum.reduce(z, axis=0)
        np.exp(z, out=z)
        return z[chosen] / (self._ones_u @ z)

    def log_likelihood(self, p: Vector, q: Vector, chosen: int, beta: float, weight: float = 1.0) -> np.ndarray:
        """weight * log p(u = chosen | x) at the gripper pose (p, q) for every grasp: shape
        (N,), with the row maximum taken out so no beta overflows."""
        if not beta >= 0.0:
            raise ValueError(f"beta: {beta} must be >= 0")
        z = self._fill(p, q, beta)
        chosen_z = z[chosen].copy()
        top = z.max(axis=0)
        z -= top
        ll = chosen_z - top - np.log(np.exp(z, out=z).sum(axis=0))
        return ll if weight == 1.0 else ll * weight
