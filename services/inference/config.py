"""Settings of the goal inference, with the study defaults of the brief."""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.config import check_range
from common.geometry import DEFAULT_W_ROT, ActionSet

__all__ = ["DEFAULT_BETA", "InferenceConfig"]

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

    @property
    def actions(self) -> ActionSet:
        return ActionSet(self.linear_speed, self.angular_speed)
