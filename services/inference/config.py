"""Settings of the goal inference, with the study defaults of the brief."""

from __future__ import annotations

import dataclasses
import math
from typing import Any
from dataclasses import dataclass

from common.config import check_bool, check_range
from common.geometry import DEFAULT_W_ROT, ActionSet
from common.keypoints import DEFAULT_BYPASS_RADIUS

__all__ = ["DEFAULT_BETA", "OBSERVATIONS", "PRESETS", "InferenceConfig", "preset"]

#: The observation models (``InferenceConfig.observation``):
#:   "grasp": the paper's reward, progress toward each grasp's pose (its final keypoint);
#:   "keypoint": progress toward each grasp's next unreached keypoint (approach, pre-grasp,
#:     grasp), the expert trajectory the assistant follows (services/inference/progress.py);
#:   "mixture": p(u | x) = w p_keypoint(u | x) + (1 - w) p_grasp(u | x), w = keypoint_weight:
#:     an operator who follows the demonstrated path and one who heads straight for the grasp
#:     are both explained, command by command;
#:   "either": the operator is one or the other for the whole approach: the HMM has two states
#:     per grasp, (x, keypoint follower) scored by the keypoint model and (x, straight to the
#:     grasp) by the grasp model, splitting the grasp's prior evenly; the Belief's grasp
#:     probabilities are the sums of the two. T_grasp moves mass among a goal's other states
#:     (its other grasps and the grasp's other style), as it does among its grasps.
OBSERVATIONS = ("grasp", "keypoint", "mixture", "either")

#: Rationality of the Boltzmann user model. With ``relative_rewards`` (the default) it is
#: dimensionless: it multiplies each reward divided by the best action's; without, it is 1/m
#: and multiplies rewards in metres (the paper's model, whose literal formula is beta = 1:
#: one 0.02 s period moves the gripper 2 mm, so exp(R) differs between actions by 0.4 % and
#: the belief barely moves).
#:
#: The defaults (this beta, the observation model, hold_weight, keypoint_lag_s, T_grasp,
#: T_goal, the floor) were chosen together by held-out log-likelihood with
#: ``bench/calibrate_beta.py``: on calibration approaches disjoint from the evaluation of
#: ``bench/inference_quality.py`` (the simulated operator at alpha 0 through the in-process
#: rig, seeds 1000-1009 per object; noisy straight-line approaches to a random grasp of each
#: object, seeds 100-103), the setting that maximizes the time-weighted mean log p(true goal)
#: averaged over the two families, a proper scoring rule that punishes slow inference and
#: confident wrong inference alike. Calibration (mean log p; operator / straight):
#:
#:     model                      beta  hold  lapse  T_goal  floor   log p   wrong > 0.5 (operator / straight)
#:     grasp, absolute             200     1      0  0.001   1e-4   -0.616   0.044 / 0.030  (stable 4.9 s / 0.9 s)
#:     grasp, absolute             800  0.01      0  0       1e-4   -0.367   0.177 / 0.043
#:     either, absolute           1600  0.03      0  0.001   1e-4   -0.244   0.114 / 0.070
#:     either, relative              3  0.03      0  0       1e-4   -0.222   0.111 / 0.070
#:     either, relative              3  0.03   0.03  0       1e-4   -0.219   0.109 / 0.068  (stable 1.0 s / 0.6 s)
#:     either, relative (default)    3  0.03   0.03  0       1e-9   -0.221   0.109 / 0.068
#:
#: (keypoint lag 0.2 s and T_grasp 0.01 throughout; 432 settings, 40 operator and 96
#: straight calibration approaches.)
#:
#: No setting that infers faster than the nearest-object and max-ent baselines keeps a wrong
#: goal above 0.5 under 5 % of the operator's time, and no calibrated estimator can: the exact
#: posterior (the operator's own decision model, bench/operator_oracle.py) has 7.9 %, because
#: the operator's first moves toward B's left approach (+y) are what A's grasps would do too,
#: and its first moves toward D (-y) fit C's one grasp as well as D's three (docs/performance.md,
#: "Inference quality").
DEFAULT_BETA = 3.0


@dataclass(frozen=True)
class InferenceConfig:
    """How the HMM goal inference runs. Every default is the study's or calibrated."""

    #: P(switch to another grasp of the same goal) per nominal step dt (brief: study default
    #: 0.01 per step). A step of another length gets the same per-second hazard (hmm.py).
    t_grasp: float = 0.01
    #: P(switch to another goal) per nominal step dt (brief: study default 0; users rarely
    #: change goal; also the calibrated value), converted for other step lengths like t_grasp.
    t_goal: float = 0.0
    #: Boltzmann rationality (dimensionless with relative_rewards, else 1/m), see DEFAULT_BETA.
    beta: float = DEFAULT_BETA
    #: Metres one radian of orientation error counts in dist (shared with the arbiter).
    w_rot: float = DEFAULT_W_ROT
    #: Speeds of the unit actions of U (m/s, rad/s): the modal controller's (common.geometry).
    linear_speed: float = ActionSet.linear_speed
    angular_speed: float = ActionSet.angular_speed
    #: The nominal control period (s): tau(s, u) integrates over it for the rewards, the
    #: Boltzmann model is the operator's choice for one such period, and t_grasp, t_goal are
    #: per such step. 0.02 s, one tick of the 50 Hz live input, the calibration's reference.
    #: It is NOT the rate commands arrive at: each observation counts for the time it
    #: covers, from the UserCommand stamps (GoalEstimator: its likelihood is raised to
    #: covered / dt and the transition runs over covered / dt steps), so the evidence per
    #: second of the same motion is the same at 25, 50 or 100 Hz.
    dt: float = 0.02
    #: The most time one observation covers (s): a longer gap between two command stamps
    #: counts as this. 0.1 s is robot_sim's command timeout: the arm stops moving 0.1 s after
    #: the last command, so no command drove it for longer. At least dt.
    max_gap: float = 0.1
    #: Smallest probability a state keeps after an observation (hmm.DEFAULT_FLOOR): lets a
    #: goal ruled out by a long run of evidence come back (after ~21 nats). The calibration
    #: prefers 1e-4 by 0.002 of log p, but a floor must stay below 1 / N (10,000 states in
    #: bench/inference.py), and with lapse > 0 one wrong press costs at most ln(|U| / lapse).
    belief_floor: float = 1e-9
    #: A command below this fraction of the speed limits on every axis is no input
    #: (ActionSet.nearest); such a tick applies the transition only.
    min_fraction: float = 0.05
    #: The observation model, one of OBSERVATIONS (above). "grasp" is the paper's.
    observation: str = "either"
    #: Weight w of the keypoint model in the "mixture" (ignored by the others), in [0, 1].
    keypoint_weight: float = 0.5
    #: A keypoint counts as reached within this position (m) and angle (rad) of gripper_link,
    #: or as passed once the gripper lies beyond it on the segment to the next keypoint within
    #: ``keypoint_bypass_radius`` (m) of its line: the arbiter's defaults (ArbiterConfig), so
    #: the model expects the keypoint the assistant would head for.
    keypoint_position_tol: float = 0.02
    keypoint_angle_tol: float = math.radians(10.0)
    keypoint_bypass_radius: float = DEFAULT_BYPASS_RADIUS
    #: The keypoint models advance each grasp's keypoint at the gripper pose this long ago
    #: (s, message time): a person reacts to what they saw a reaction time earlier, so just
    #: after reaching a keypoint they are still finishing the move toward it. 0: the pose
    #: the command is answered at. Unstamped commands use that pose whatever this is.
    keypoint_lag_s: float = 0.2
    #: Evidence weight of a command repeating the previous command's action, relative to a new
    #: choice (1: the paper's independent choices). A person holds a stick for a few tenths of
    #: a second per decision (the simulated operator for 0.15 s, 15 commands at 100 Hz):
    #: counting every repeat as a new choice makes the belief overconfident.
    hold_weight: float = 0.03
    #: How long (s, message time) a new action takes to count in full: each command of its
    #: first ``evidence_ramp_s`` carries its share of one new choice's weight, the rest of it
    #: hold_weight (observation.evidence_weight). A one-tick slip then weighs dt / ramp of a
    #: choice held that long, and a choice weighs the same at every command rate. 0: a new
    #: action's first command alone carries the full weight (what the study used). Measured,
    #: not yet the default (docs/performance.md, "Inference quality").
    evidence_ramp_s: float = 0.0
    #: Divide each state's rewards by its best action's reward before the Boltzmann
    #: (RewardModel.relative_likelihood): a person picks the direction that makes the most
    #: progress as readily 1 cm from the target as 30 cm from it, while absolute rewards make
    #: every action look alike near the target. beta is then dimensionless (the simulated
    #: operator's own rule, OperatorConfig.beta, is 8). False: the paper's absolute rewards (m).
    relative_rewards: bool = True
    #: The least scale (m) relative rewards are divided by: 1 mm, half the progress of one
    #: full-speed 0.02 s step (the rotation step's, at w_rot 0.1). Closer to the target than a
    #: step, the best action's progress goes to 0 and dividing by it alone would make any
    #: other action look impossibly bad.
    relative_least_m: float = 0.001
    #: Chance that a command is a slip, any action of U alike: p(u | x) = (1 - lapse) *
    #: Boltzmann + lapse / |U|. Bounds what one wrong press can cost the true goal (relative
    #: rewards make the worst action exp(-3 beta) as likely as the best one without it).
    lapse: float = 0.03

    def __post_init__(self) -> None:
        def check(name: str, low: float, high: float, low_open: bool = False) -> None:
            check_range(name, getattr(self, name), low, high, low_open=low_open)

        check("t_grasp", 0.0, 1.0)
        check("t_goal", 0.0, 1.0)
        if self.t_grasp + self.t_goal > 1.0:
            raise ValueError(f"t_grasp + t_goal: {self.t_grasp} + {self.t_goal} exceeds 1")
        check("beta", 0.0, 1e6)
        check("w_rot", 0.0, 10.0)
        check("linear_speed", 0.0, 10.0, low_open=True)
        check("angular_speed", 0.0, 10.0, low_open=True)
        check("dt", 0.0, 1.0, low_open=True)
        check("max_gap", self.dt, 1.0)
        check("belief_floor", 0.0, 1e-3)
        check("min_fraction", 0.0, 1.0)
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation: {self.observation!r} is not one of {', '.join(OBSERVATIONS)}")
        check("keypoint_weight", 0.0, 1.0)
        check("keypoint_position_tol", 0.0, 1.0)
        check("keypoint_angle_tol", 0.0, math.pi)
        check("keypoint_bypass_radius", 0.0, 1.0)
        check("keypoint_lag_s", 0.0, 2.0)
        check("hold_weight", 0.0, 1.0)
        check("evidence_ramp_s", 0.0, 2.0)
        check_bool("relative_rewards", self.relative_rewards)
        check("relative_least_m", 0.0, 1.0)
        check("lapse", 0.0, 1.0)

    @property
    def actions(self) -> ActionSet:
        return ActionSet(self.linear_speed, self.angular_speed)


#: Named settings (``--preset`` of the service; individual flags override them):
#:   "default": InferenceConfig() (calibrated, see DEFAULT_BETA): "either" observation model,
#:     relative rewards, beta 3, hold weight 0.03, keypoint lag 0.2 s, lapse 0.03,
#:     T_grasp 0.01, T_goal 0, floor 1e-9;
#:   "paper": the paper's literal model: beta = 1, the grasp-pose reward, the study's
#:     T_grasp 0.01 and T_goal 0 (the belief barely moves: DEFAULT_BETA's table);
#:   "v1": the project's defaults before issue 14 (beta 400, grasp-pose reward, T_goal 0,
#:     floor 1e-9), calibrated on straight-line approaches to the grasp pose.
PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {
        "beta": 1.0,
        "observation": "grasp",
        "t_grasp": 0.01,
        "t_goal": 0.0,
        "belief_floor": 1e-9,
        "hold_weight": 1.0,
        "relative_rewards": False,
    },
    "v1": {
        "beta": 400.0,
        "observation": "grasp",
        "t_grasp": 0.01,
        "t_goal": 0.0,
        "belief_floor": 1e-9,
        "hold_weight": 1.0,
        "relative_rewards": False,
    },
}


def preset(name: str, **overrides: Any) -> InferenceConfig:
    """The InferenceConfig of preset ``name`` (PRESETS), with ``overrides`` on top."""
    if name not in PRESETS:
        raise ValueError(f"preset: {name!r} is not one of {', '.join(PRESETS)}")
    return dataclasses.replace(InferenceConfig(), **{**PRESETS[name], **overrides})
