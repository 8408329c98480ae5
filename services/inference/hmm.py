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

Steps of any length: T_grasp and T_goal are the study's probabilities per *nominal* step
(one control period, ``InferenceConfig.dt``). ``predict``, ``update`` and ``update_log`` take
``steps``, the length of this step in nominal steps (covered time / dt, any value >= 0), and
apply the transition over that time: leaving the current grasp is a Poisson process of rate
-ln(1 - T_grasp - T_goal) / dt, a departure going to another grasp of the same goal or to
another goal in the proportion T_grasp : T_goal, so over ``steps`` the chance of leaving is
1 - (1 - T_grasp - T_goal) ** steps, split in that proportion (``switch_probabilities``).
steps = 1 is exactly the study's T_grasp, T_goal; steps = 0 is the identity; two half steps
equal one whole step to O(T^2) (a switch and a switch back within one step count as no switch:
2.5e-5 at the study's T_grasp = 0.01). The per-state rates are cached by step length (rounded to
1 / STEP_QUANTUM of a nominal step), so neither a constant step length (a simulator's) nor
a jittering one (wall-clock stamps) rebuilds them for every command.
"""

from __future__ import annotations

import math

import numpy as np

from common.quat_math import pairwise_sum

__all__ = ["DEFAULT_FLOOR", "FEW_STATES", "STEP_QUANTUM", "GraspHMM"]

#: Smallest probability a state keeps after an observation (see the module docstring). It
#: changes any probability by at most N * 1e-9, far below what a display or the 0.5 threshold
#: can notice, and bounds how long a ruled-out goal takes to come back.
DEFAULT_FLOOR = 1e-9

#: Up to this many states an observation is applied in plain Python floats (``_observe_few``):
#: each numpy call costs about a microsecond whatever its size, more than a short loop.
FEW_STATES = 16


#: A step's transition uses its length rounded to 1 / STEP_QUANTUM of a nominal step (20 us
#: at dt = 0.02 s), so wall-clock stamps, never exactly dt apart, find their rates in a small
#: cache instead of rebuilding them for every command. A switch probability moves by at most
#: 0.05 % of itself for a step of about one nominal step. The likelihood's weight is exact.
STEP_QUANTUM = 1024

#: Rate sets the cache keeps before it starts over (jitter of +-5 % around one step: ~100).
STEP_CACHE = 256


def _check_steps(steps: float) -> None:
    if not (steps >= 0.0 and steps < np.inf):
        raise ValueError(f"steps: {steps} must be finite and >= 0")


def _check_probability(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name}: {value} is outside [0, 1]")
    return value


class GraspHMM:
    """Goal inference over grasps: ``grasps_per_goal[g]`` states for goal g, goal by goal."""

    def __init__(
        self, grasps_per_goal: list[int], t_grasp: float, t_goal: float, *, floor: float = DEFAULT_FLOOR
    ) -> None:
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
        self._few_goals = self.goal_of.tolist()
        self._leave = self.t_grasp + self.t_goal  # P(leave the grasp) per nominal step
        self._steps = math.nan  # the step length the rates are for (none yet)
        self._rate_cache: dict[float, list] = {}
        self._use_steps(1.0)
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

    def switch_probabilities(self, steps: float = 1.0) -> tuple[float, float]:
        """(T_grasp, T_goal) over ``steps`` nominal steps (module docstring): exactly the
        study's at steps = 1, both 0 at steps = 0."""
        if steps == 1.0:
            return self.t_grasp, self.t_goal
        _check_steps(steps)
        if self._leave == 0.0:
            return 0.0, 0.0
        leave = 1.0 - (1.0 - self._leave) ** steps if self._leave < 1.0 else float(steps > 0.0)
        return self.t_grasp * (leave / self._leave), self.t_goal * (leave / self._leave)

    def _use_steps(self, steps: float) -> None:
        """Make the rates those of the transition over ``steps`` nominal steps (rounded to
        1 / STEP_QUANTUM), from the cache when it has them."""
        if steps == self._steps:
            return
        if steps != 1.0:
            _check_steps(steps)
        key = steps if steps == 1.0 else round(steps * STEP_QUANTUM) / STEP_QUANTUM
        entry = self._rate_cache.get(key)
        if entry is None:
            if len(self._rate_cache) >= STEP_CACHE:
                self._rate_cache.clear()
            entry = self._rate_cache[key] = self._rates(key)
        self._rates_now, self._few_rates, self._steps = entry, entry[1], steps

    def _rates(self, steps: float) -> list:
        """[per-goal rates, per-state tuples for _observe_few, numpy arrays (None until
        _arrays needs them)] of the transition over ``steps`` nominal steps."""
        t_grasp, t_goal = self.switch_probabilities(steps)
        # Per-goal rates of the three cases; a case that cannot apply gets rate 0 and its
        # mass stays on the self-transition. Python floats: G is small, numpy calls are not free.
        t_goal_eff = t_goal if self.n_goals > 1 else 0.0
        others = max(self.n_goals - 1, 1)
        per_goal = []
        for c in self.grasps_per_goal:
            rate = t_grasp / (c - 1) if c > 1 else 0.0
            into = t_goal_eff / others / c
            stay = 1.0 - (t_grasp if c > 1 else 0.0) - t_goal_eff
            per_goal.append((stay - rate, rate - into, into, rate))
        # For _observe_few: (goal, stay - rate, rate - into, into) per state.
        few = [(g, *per_goal[g][:3]) for g in self._few_goals] if self.n_states <= FEW_STATES else None
        return [per_goal, few, None]

    def _arrays(self) -> np.ndarray:
        """(stay - rate, rate - into, into, rate) per state, (4, N), for the numpy forward step."""
        entry = self._rates_now
        if entry[2] is None:
            entry[2] = np.array(entry[0]).T[:, self.goal_of]  # rows contiguous
        return entry[2]

    def transition_matrix(self, steps: float = 1.0) -> np.ndarray:
        """Dense p(x' | x) over ``steps`` nominal steps: row = from-state x, column = to-state
        x'. For inspection only."""
        self._use_steps(steps)
        stay_minus_grasp, _, into_goal, grasp_rate = self._arrays()
        same = self.goal_of[:, None] == self.goal_of[None, :]
        t = np.where(same, grasp_rate[:, None], into_goal[None, :])
        np.fill_diagonal(t, stay_minus_grasp + grasp_rate)
        return t

    # --- filtering ---
    def _forward(self, belief: np.ndarray, total: float | None = None) -> np.ndarray:
        """sum_x p(x_{t-1}) p(x_t | x_{t-1}) in O(N) (module docstring). ``total``: sum of
        ``belief`` when known (1 for the stored belief, which is kept normalized)."""
        goal_mass = np.bincount(self.goal_of, weights=belief, minlength=self.n_goals)[self.goal_of]
        total = belief.sum() if total is None else total
        stay_minus_grasp, grasp_minus_into, into_goal, _ = self._arrays()
        # b*stay + (B - b)*rate + (S - B)*into = b*(stay - rate) + B*(rate - into) + S*into
        out = belief * stay_minus_grasp
        goal_mass *= grasp_minus_into
        out += goal_mass
        out += into_goal if total == 1.0 else total * into_goal
        return out

    def predict(self, steps: float = 1.0) -> np.ndarray:
        """A step without observation: the transition (over ``steps`` nominal steps) only.
        Returns the new belief. With few states in Python floats: ``_forward``'s operations
        state by state, normalized by numpy's (pairwise) sum."""
        self._use_steps(steps)
        if self._few_rates is None:
            predicted = self._forward(self._belief, 1.0)
            predicted /= predicted.sum()
        else:
            forward = self._forward_few(self._belief.tolist(), [1.0] * self.n_states)
            mass = pairwise_sum(forward)
            predicted = np.array([x / mass for x in forward])
        self._belief = predicted
        return predicted

    def update(self, likelihood: np.ndarray | list[float], *, validate: bool = True, steps: float = 1.0) -> np.ndarray:
        """The forward algorithm (Eq. 5), normalized: belief ~ p(u | x) * predicted belief.

        ``likelihood``: p(u_t | x) for every state, shape (N,), finite and >= 0 (any common
        scale). ``steps``: the transition before it covers that many nominal steps (module
        docstring). Returns the new belief. ``validate=False`` skips the checks, for a caller
        whose likelihoods are valid by construction (the estimator's come from RewardModel, in
        (1e-300, 1]) and which counts microseconds."""
        self._use_steps(steps)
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

    def update_log(self, log_likelihood: np.ndarray, *, steps: float = 1.0) -> np.ndarray:
        """``update`` with log p(u_t | x) (any common offset; -inf means impossible). Rescaling
        by the maximum in log space keeps likelihoods far below 1e-308 usable."""
        self._use_steps(steps)
        ll = np.asarray(log_likelihood, dtype=float)
        if ll.shape != (self.n_states,):
            raise ValueError(f"log_likelihood: shape {ll.shape}, expected ({self.n_states},)")
        top = ll.max()
        if np.isnan(top) or top == np.inf:
            raise ValueError("log_likelihood: must not contain NaN or +inf")
        if top == -np.inf:
            return self._reject()
        return self._observe(np.exp(ll - top))

    def _observe(self, scaled: np.ndarray | list[float]) -> np.ndarray:
        """Predict, weigh by ``scaled`` (the likelihood, an array or a list of floats), floor and
        normalize (module docstring)."""
        if self.n_states <= FEW_STATES:
            return self._observe_few(scaled)
        return self._observe_many(np.asarray(scaled, dtype=float))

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

    def _observe_few(self, scaled: np.ndarray | list[float]) -> np.ndarray:
        """``_observe_many`` in Python floats, the same operations state by state."""
        if isinstance(scaled, np.ndarray):
            scaled = scaled.tolist()
        posterior = self._forward_few(self._belief.tolist(), scaled)
        mass = sum(posterior)
        if not mass > 0.0:
            return self._reject()
        if self.floor > 0.0:
            least = self.floor * mass
            posterior = [x if x > least else least for x in posterior]
            mass = sum(posterior)
        self._belief = np.array([x / mass for x in posterior])
        return self._belief

    def _forward_few(self, belief: list[float], scaled: list[float]) -> list[float]:
        """``_forward`` of the stored (normalized) belief in Python floats, each state's
        prediction times its ``scaled`` likelihood."""
        goal_mass = self.goal_sums(belief)
        # b*(stay - rate) + B*(rate - into) + S*into with S = 1, as in _forward
        return [
            (b * stay + goal_mass[goal] * rate + into) * lik
            for (goal, stay, rate, into), b, lik in zip(self._few_rates, belief, scaled)
        ]

    def _reject(self) -> np.ndarray:
        self.rejected += 1
        return self.predict(self._steps)

    # --- summaries ---
    def goal_probabilities(self) -> np.ndarray:
        """p(goal | xi) for each goal: the sum over its grasps (Eq. 1), shape (G,)."""
        return np.array(self.goal_sums(self._belief.tolist()))

    def goal_sums(self, probabilities: list[float]) -> list[float]:
        """Per goal, the sum of its states' ``probabilities`` (one per state), in state order as
        np.bincount sums them (the same floats); plain Python for a few states."""
        sums = [0.0] * self.n_goals
        for goal, p in zip(self._few_goals, probabilities):
            sums[goal] += p
        return sums

    def reset(self) -> None:
        """Back to the prior (a new trial, or after a grasp)."""
        self._belief = self._prior.copy()
        self.rejected = 0
