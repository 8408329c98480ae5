"""Settings of the goal inference, with the study defaults of the brief."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from common.config import check_range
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

#: Rationality of the Boltzmann user model, 1/m (beta multiplies rewards in metres).
#:
#: The paper's literal formula is beta = 1. With rewards in metres, one 0.02 s control
#: period moves the gripper 2 mm, so exp(R) differs between the best and the worst action by
#: 0.4 % and the belief barely moves (the goal is never inferred; table below).
#:
#: 400 was calibrated on the default scene with ``bench/calibrate_beta.py``: simulated modal
#: operators approach every grasp from the start pose (rotating first or last; careful,
#: typical and sloppy ones, with a noisy stick direction re-aimed every 0.02 s and 2-10 %
#: wrong presses), sampled at the rig's two command rates, 50 Hz (gamepad, keyboard) and
#: 100 Hz (the simulated operator), each command weighed by the time it covers as the
#: estimator does; for each beta the HMM (study T_grasp, T_goal) runs over the same 576
#: approaches (201,000 observations). 400 maximizes the mean log-probability of the true
#: goal over all steps (the mean of the two rates), a proper scoring rule that punishes
#: slow inference and confident wrong inference alike; it is also the best at each rate
#: alone and for careful and for sloppy operators alone (typical: 500). The two rates agree
#: to 0.001 at every beta, and the optimum is flat from 300 to 600:
#:
#:     beta   log score   50 Hz    100 Hz   goal > 0.5 by halfway   a wrong goal > 0.5 (steps)
#:        1      -1.221  -1.221    -1.220                    0.00                        0.000
#:      100      -0.165  -0.165    -0.164                    0.96                        0.036
#:      300      -0.114  -0.115    -0.114                    0.97                        0.042
#:      400      -0.112  -0.112    -0.111                    0.97                        0.043
#:      700      -0.119  -0.119    -0.119                    0.98                        0.043
#:     2000      -0.402  -0.402    -0.403                    1.00                        0.042
#:
#: The wrong-goal share hardly depends on beta: at 400 it is 18 % of the steps in the first
#: fifth of the way and under 2.5 % after, mostly while an operator turns the wrist before
#: moving (A/top and D/top have the same orientation: turning toward one is turning toward
#: both, and the prior favours A's two grasps over D's three).
#:
#: beta is per nominal period dt (rewards over dt); the evidence per second does not depend
#: on the command rate (see ``dt``). An operator who re-aims every command
#: (``--aim-period 0``) is a different operator at each rate: there the optimum is 300 at
#: 25 Hz, 400 at 50 Hz and 700 at 100 Hz (independent errors twice as often average out
#: faster), 300-400 over all three (tied to 0.001).
DEFAULT_BETA = 400.0


@dataclass(frozen=True)
class InferenceConfig:
    """How the HMM goal inference runs. Every default is the study's or calibrated."""

    #: P(switch to another grasp of the same goal) per nominal step dt (brief: study default
    #: 0.01 per step). A step of another length gets the same per-second hazard (hmm.py).
    t_grasp: float = 0.01
    #: P(switch to another goal) per nominal step dt (brief: study default 0; users rarely
    #: change goal), converted for other step lengths like t_grasp.
    t_goal: float = 0.0
    #: Boltzmann rationality (1/m), see DEFAULT_BETA for how it was chosen.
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
    #: Smallest probability a state keeps after an observation (hmm.DEFAULT_FLOOR): a
    #: numerical guard that lets a goal ruled out by a long run of evidence come back.
    belief_floor: float = 1e-9
    #: A command below this fraction of the speed limits on every axis is no input
    #: (ActionSet.nearest); such a tick applies the transition only.
    min_fraction: float = 0.05
    #: The observation model, one of OBSERVATIONS (above). "grasp" is the paper's.
    observation: str = "mixture"
    #: Weight w of the keypoint model in the "mixture" (ignored by the other two), in [0, 1].
    keypoint_weight: float = 0.8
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
    hold_weight: float = 1.0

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

    @property
    def actions(self) -> ActionSet:
        return ActionSet(self.linear_speed, self.angular_speed)


#: Named settings (``--preset`` of the service; individual flags override them):
#:   "default": InferenceConfig() (calibrated, see DEFAULT_BETA);
#:   "paper": the paper's literal model: beta = 1, the grasp-pose reward, the study's
#:     T_grasp 0.01 and T_goal 0 (the belief barely moves: DEFAULT_BETA's table);
#:   "v1": the project's defaults before issue 14 (beta 400, grasp-pose reward, T_goal 0,
#:     floor 1e-9), calibrated on straight-line approaches to the grasp pose.
PRESETS: dict[str, dict[str, object]] = {
    "default": {},
    "paper": {"beta": 1.0, "observation": "grasp", "t_grasp": 0.01, "t_goal": 0.0, "belief_floor": 1e-9,
              "hold_weight": 1.0},
    "v1": {"beta": 400.0, "observation": "grasp", "t_grasp": 0.01, "t_goal": 0.0, "belief_floor": 1e-9,
           "hold_weight": 1.0},
}


def preset(name: str, **overrides: object) -> InferenceConfig:
    """The InferenceConfig of preset ``name`` (PRESETS), with ``overrides`` on top."""
    if name not in PRESETS:
        raise ValueError(f"preset: {name!r} is not one of {', '.join(PRESETS)}")
    return dataclasses.replace(InferenceConfig(), **{**PRESETS[name], **overrides})
