"""The HMM over grasps (paper, "HMMs for Goal Inference" to "Belief State Updating").

One hidden state per (goal, grasp), ordered goal by goal. The belief is p(x_t | xi_0..t); a
goal's probability is the sum over its grasps (Eq. 1). Transitions follow the paper's three
cases with T_grasp (switch grasp on the same goal) and T_goal (switch goal); where a case
cannot apply (a goal with one grasp, a scene with one goal) its mass stays on the
self-transition, so every row sums to one (the brief).

The forward step (Eq. 5) never builds the N x N matrix. With b the belief, B_g the mass of
goal g, |C_g| its grasp count and S = sum(b) = 1, the predicted mass of state x' in goal g is

    b[x'] * stay_g  +  (B_g - b[x']) * T_grasp / (|C_g| - 1)  +  (S - B_g) * T_goal / (|G| - 1) / |C_g|

(self, same goal, other goals), which is O(N). ``transition_matrix()`` builds the dense matrix
only for inspection and tests. With at most ``FEW_STATES`` states an observation runs the same
formula in plain Python floats: a dozen numpy calls of ~1 us each cost more than the loop.

Numerical safety: the belief is renormalized every step; a likelihood vector whose maximum is
tiny (or huge) is rescaled by it first (normalization cancels any common scale, so the
product cannot underflow or overflow; ``update_log`` takes log-likelihoods for the same
reason); and after each observation every state keeps at least ``floor`` (floor / (1 + N
floor), to be exact). Without the floor a goal ruled out by a long run of evidence
underflows to exactly 0 and, with the study's T_goal = 0, the forward algorithm could never
bring it back; with the default 1e-9 it recovers after about 21 nats of evidence (ln 1e9).

An observation that every state finds impossible (all likelihoods 0, or 0 wherever the
belief has mass) carries no information about which grasp is meant: that step keeps the
predicted (transition-only) belief and is counted in ``rejected``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DEFAULT_FLOOR", "FEW_STATES", "GraspHMM"]

#: Smallest probability a state keeps after an observation (see the module docstring). It
#: changes any probability by at most N * 1e-9, far below what a display or the 0.5 threshold
#: can notice, and bounds how long a ruled-out goal takes to come back.
DEFAULT_FLOOR = 1e-9

#: Up to this many states an observation is applied in plain Python floats (``_observe_few``):
#: each numpy call costs about a microsecond whatever its size, more than a short loop.
FEW_STATES = 16


def _check_probability(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name}: {value} is outside [0, 1]")
    return value


class GraspHMM:
    """Goal inference over grasps: ``grasps_per_goal[g]`` states for goal g, goal by goal."""

    def __init__(self, grasps_per_goal: list[int], t_grasp: float, t_goal: float, *,
                 floor: float = DEFAULT_FLOOR) -> None:
        self.t_grasp = _check_probability("t_grasp", t_grasp)
        self.t_goal = _check_probability("t_goal", t_goal)
        if self.t_grasp + self.t_goal > 1.0:
            raise ValueError(f"t_grasp + t_goal: {self.t_grasp} + {self.t_goal} exceeds 1")
        counts = [int(c) for c in grasps_per_goal]
        if not counts:
            raise ValueError("grasps_per_goal: needs at least one goal")
        for g, c in enumerate(counts):
            if c < 1:
                raise ValueError(f"grasps_per_goal[{g}]: {c} grasps, a goal needs at least 1")
        self.grasps_per_goal = counts
        self.n_goals = len(counts)
        self.n_states = sum(counts)
        floor = float(floor)
        if not (np.isfinite(floor) and 0.0 <= floor * self.n_states < 1.0):
            raise ValueError(f"floor: {floor} is outside [0, 1/N) with N = {self.n_states}")
        self.floor = floor

        size = np.array(counts, dtype=float)
        #: goal index of each state (goal sums are np.bincount over it: the fastest here).
        self.goal_of = np.repeat(np.arange(self.n_goals), counts)
        # Per-goal rates of the three cases; a case that cannot apply gets rate 0 and its
        # mass stays on the self-transition.
        grasp_rate = np.where(size > 1, self.t_grasp / np.maximum(size - 1, 1), 0.0)
        t_goal_eff = self.t_goal if self.n_goals > 1 else 0.0
        into_goal = t_goal_eff / max(self.n_goals - 1, 1) / size
        stay = 1.0 - np.where(size > 1, self.t_grasp, 0.0) - t_goal_eff
        # Expanded per state, once, so the forward step is a few vector operations.
        self._stay_minus_grasp = (stay - grasp_rate)[self.goal_of]
        self._grasp_rate = grasp_rate[self.goal_of]
        self._into_goal = into_goal[self.goal_of]
        self._grasp_minus_into = self._grasp_rate - self._into_goal
        # For _observe_few: goal index, then (goal, stay - rate, rate - into, into), per state.
        self._few_goals = self.goal_of.tolist()
        self._few_rates = list(zip(self._few_goals, self._stay_minus_grasp.tolist(),
                                   self._grasp_minus_into.tolist(), self._into_goal.tolist()))
        self._prior = (1.0 / self.n_goals / size)[self.goal_of]
        self._belief = self._prior.copy()
        self.rejected = 0  # observations that would have zeroed the belief (kept as predict)

    # --- the model ---
    @property
    def prior(self) -> np.ndarray:
        """Uniform over goals, split evenly over each goal's grasps (the brief)."""
        return self._prior.copy()

    @property
    def belief(self) -> np.ndarray:
        """p(x_t | xi_0..t), shape (N,). Each step makes a new array, so a caller may keep it
        (and must not write to it)."""
        return self._belief

    def transition_matrix(self) -> np.ndarray:
        """Dense p(x' | x): row = from-state x, column = to-state x'. For inspection only."""
        same = self.goal_of[:, None] == self.goal_of[None, :]
        t = np.where(same, self._grasp_rate[:, None], self._into_goal[None, :])
        np.fill_diagonal(t, self._stay_minus_grasp + self._grasp_rate)
        return t

    # --- filtering ---
    def _forward(self, belief: np.ndarray, total: float | None = None) -> np.ndarray:
        """sum_x p(x_{t-1}) p(x_t | x_{t-1}) in O(N) (module docstring). ``total``: sum of
        ``belief`` when known (1 for the stored belief, which is kept normalized)."""
        goal_mass = np.bincount(self.goal_of, weights=belief, minlength=self.n_goals)[self.goal_of]
        total = belief.sum() if total is None else total
        # b*stay + (B - b)*rate + (S - B)*into = b*(stay - rate) + B*(rate - into) + S*into
        out = belief * self._stay_minus_grasp
        goal_mass *= self._grasp_minus_into
        out += goal_mass
        out += self._into_goal if total == 1.0 else total * self._into_goal
        return out

    def predict(self) -> np.ndarray:
        """A step without observation: the transition only. Returns the new belief."""
        predicted = self._forward(self._belief, 1.0)
        predicted /= predicted.sum()
        self._belief = predicted
        return predicted

    def update(self, likelihood: np.ndarray, *, validate: bool = True) -> np.ndarray:
        """The forward algorithm (Eq. 5), normalized: belief ~ p(u | x) * predicted belief.

        ``likelihood``: p(u_t | x) for every state, shape (N,), finite and >= 0 (any common
        scale). Returns the new belief. ``validate=False`` skips the checks, for a caller whose
        likelihoods are valid by construction (the estimator's come from RewardModel, in
        (1e-262, 1]) and which counts microseconds."""
        if not validate:
            return self._observe(likelihood)
        lik = np.asarray(likelihood, dtype=float)
        if lik.shape != (self.n_states,):
            raise ValueError(f"likelihood: shape {lik.shape}, expected ({self.n_states},)")
        top = float(lik.max())
        if not (top < np.inf and lik.min() >= 0.0):  # NaN fails both tests
            raise ValueError("likelihood: must be finite and >= 0 (got NaN, inf or a negative value)")
        if top <= 0.0:
            return self._reject()
        # Normalization cancels any common scale; rescale only when the product could underflow
        # (or overflow).
        return self._observe(lik if 1e-150 < top < 1e150 else lik / top)

    def update_log(self, log_likelihood: np.ndarray) -> np.ndarray:
        """``update`` with log p(u_t | x) (any common offset; -inf means impossible). Rescaling
        by the maximum in log space keeps likelihoods far below 1e-308 usable."""
        ll = np.asarray(log_likelihood, dtype=float)
        if ll.shape != (self.n_states,):
            raise ValueError(f"log_likelihood: shape {ll.shape}, expected ({self.n_states},)")
        top = ll.max()
        if np.isnan(top) or top == np.inf:
            raise ValueError("log_likelihood: must not contain NaN or +inf")
        if top == -np.inf:
            return self._reject()
        return self._observe(np.exp(ll - top))

    def _observe(self, scaled: np.ndarray) -> np.ndarray:
        """Predict, weigh by ``scaled`` (the likelihood), floor and normalize (module docstring)."""
        return self._observe_few(scaled) if self.n_states <= FEW_STATES else self._observe_many(scaled)

    def _observe_many(self, scaled: np.ndarray) -> np.ndarray:
        """``_observe`` with numpy, O(N) through ``_forward``."""
        posterior = self._forward(self._belief, 1.0)
        posterior *= scaled
        mass = posterior.sum()
        if not mass > 0.0:  # the observation is impossible wherever the belief has mass
            return self._reject()
        if self.floor > 0.0:
            # Unconditionally: with T_goal = 0 some state sits at the floor most of the time.
            np.maximum(posterior, self.floor * mass, out=posterior)
            mass = posterior.sum()
        posterior /= mass
        self._belief = posterior
        return posterior

    def _observe_few(self, scaled: np.ndarray) -> np.ndarray:
        """``_observe_many`` in Python floats, the same operations state by state."""
        belief = self._belief.tolist()
        goal_mass = [0.0] * self.n_goals
        for goal, b in zip(self._few_goals, belief):
            goal_mass[goal] += b
        # b*(stay - rate) + B*(rate - into) + S*into with S = 1, as in _forward
        posterior = [(b * stay + goal_mass[goal] * rate + into) * lik
                     for (goal, stay, rate, into), b, lik in zip(self._few_rates, belief, scaled.tolist())]
        mass = sum(posterior)
        if not mass > 0.0:
            return self._reject()
        if self.floor > 0.0:
            least = self.floor * mass
            posterior = [x if x > least else least for x in posterior]
            mass = sum(posterior)
        self._belief = np.array([x / mass for x in posterior])
        return self._belief

    def _reject(self) -> np.ndarray:
        self.rejected += 1
        return self.predict()

    # --- summaries ---
    def goal_probabilities(self) -> np.ndarray:
        """p(goal | xi) for each goal: the sum over its grasps (Eq. 1), shape (G,)."""
        return np.bincount(self.goal_of, weights=self._belief, minlength=self.n_goals)

    def reset(self) -> None:
        """Back to the prior (a new trial, or after a grasp)."""
        self._belief = self._prior.copy()
        self.rejected = 0
