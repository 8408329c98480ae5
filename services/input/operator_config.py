"""Parameters of the simulated operator, each with the reason for its default.

Times are message time (the RobotState stamps), so a lockstep run behaves the same however
fast it goes. Rewards are normalized by the best action's reward at each decision (see
``beta``), which keeps the operator equally decisive at 30 cm and at 1 cm from its target.

The defaults are one decisive operator (a skilled user); ``services/input/population.py``
draws a participant's skill parameters (decision period, reaction delay, beta) from a
population fitted to the paper's alpha = 0 completion effort.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.config import check_ranges
from common.geometry import DEFAULT_W_ROT
from common.keypoints import DEFAULT_BYPASS_RADIUS

__all__ = ["OperatorConfig"]


@dataclass(frozen=True)
class OperatorConfig:
    """How the simulated person behaves.

    Decisions:
      ``decision_period_s`` (0.15 s): a new action is chosen this often and held in between;
        people adjust a joystick a few times a second.
      ``reaction_delay_s`` (0.2 s): each decision sees the arm as it was this long ago
        (visuo-motor reaction time).
      ``beta`` (8.0): Boltzmann rationality, p(u) ~ exp(beta * R(u) / R_best). R(u) is the
        decrease of pose_distance to the next keypoint after holding u for a decision period;
        dividing by the best action's R makes beta scale-free: an action half as good as the
        best is exp(-4) = 1/55 times as likely as the best. This is the operator's noise: a
        lower beta presses more wrong or roundabout directions (there is no separate lapse rate).
      ``switch_cost`` (0.3): penalty, in the same normalized units, on actions of the other
        mode, so the operator does not dither between modes.
      ``mode_switch_s`` (0.1 s): time a mode switch takes (pressing the button); the press
        is one active tick with zero twist, then no input until this has passed.
    Speeds: ``linear_speed`` (0.10 m/s) and ``angular_speed`` (0.5 rad/s) of a full
      deflection: the action set U's speeds. ``w_rot`` (common.geometry.DEFAULT_W_ROT): the
      distance's metres per radian.
    Precision ("fine speed"): a person slows down near the target. An action along an axis
      with remaining error e moves at min(1, |e| / (speed * ``fine_horizon_s``)) of full
      speed, but at least ``fine_min_fraction``: ``fine_horizon_s`` (0.5 s) is how far ahead
      the person starts slowing, ``fine_min_fraction`` (0.15) the gentlest stick deflection
      (above the 5 % inference threshold, so it still counts as an action).
    Keypoints: an intermediate keypoint counts as reached within ``waypoint_tolerance_m``
      (0.025 m) and ``waypoint_tolerance_rad`` (0.2 rad, 11.5 deg), or as passed once the arm
      lies beyond it on the demonstrated line to the next keypoint, within ``bypass_radius_m``
      (common.keypoints, 0.03 m: the assistant's rule too); the operator closes the
      gripper within ``grasp_tolerance_m`` (0.01 m) and ``grasp_tolerance_rad`` (8 deg) of
      the grasp pose, tighter than robot_sim's success check (2 cm, 15 deg) as a careful
      person would aim. ``confirm_s`` (0.5 s): after closing, how long it waits to see the
      object held before reopening and trying again.

    Hand-over (``SimulatedOperator`` docstring has the rule): a leaky evidence accumulator,
    L, in units of "seconds of plain evidence", updated at each decision (dt =
    ``decision_period_s``) from what the operator perceives: the arm's own motion and the
    headset display, never the assistant's internal plan.
      Self-motion: the arm moves by itself when its applied twist differs from the operator's
        own command by more than ``assist_threshold`` (0.25) of the speed limits on some axis;
        that difference heads toward the reference (the next ghost gripper when ghosts lead
        to a grasp the operator accepts, else its own next keypoint) when it covers at least
        ``handover_min_progress`` (0.2) of a full-speed action's progress toward it (a fifth:
        at alpha = 0.25 a released stick leaves the arm at a quarter speed, still visibly
        going there).
      ``evidence_rate`` (1.0 per s): evidence per second of self-motion toward the reference
        with nothing displayed: a person with no visualization lets go after about
        1.2 s of consistent motion (threshold 1, leak 3 s: -3 ln(1 - 1/3)).
      ``goal_gain`` (1.0): the goal sphere around the operator's own object multiplies the
        rate by 1 + goal_gain (twice as fast: about 0.55 s).
      ``trajectory_gain`` (2.0): ghost grippers ending at a grasp of the operator's object
        (within ``ghost_tolerance_m`` 0.02 m and ``ghost_tolerance_rad`` 0.26 rad, robot_sim's
        own success tolerance) with the arm heading to the next ghost add trajectory_gain to
        the multiplier (1 + 1 + 2 = 4 times: about 0.25 s). The trajectory both shows the
        goal and lets the person check the motion against a visible path, hence the larger
        gain. The same multiplier sharpens contrary evidence: the display makes a deviation
        as legible as conformity.
      ``evidence_against`` (2.0 per s): rate of loss, times the multiplier, while the arm
        moves by itself but not toward the reference: trust is lost faster than it is gained.
      ``evidence_leak_s`` (3.0 s): time constant of forgetting; with no self-motion L only
        decays.
      ``evidence_noise`` (0.5 per sqrt s): diffusion noise of the accumulator (sigma sqrt(dt)
        N(0, 1) per decision while the arm moves by itself), so hand-over times vary.
      ``handover_threshold`` (1.0): let go when L reaches it while the arm heads to the
        reference; ``resume_threshold`` (0.5): take control back when L falls below it or
        the arm stops moving by itself (hysteresis: no flicking the stick every decision,
        which would also count as new user actions). ``evidence_max`` (2.0): L is capped
        there, so a long good stretch does not blind the person to a later bad one (from the
        cap, contrary evidence brings it to the resume threshold in 0.6 s with no display, 0.2 s
        with the trajectory shown).
      A sphere around another object, or ghosts ending at no grasp of the operator's
        object, vetoes: L drops to 0 and the operator keeps (or takes) control.
    """

    decision_period_s: float = 0.15
    reaction_delay_s: float = 0.2
    beta: float = 8.0
    switch_cost: float = 0.3
    mode_switch_s: float = 0.1
    linear_speed: float = 0.10
    angular_speed: float = 0.5
    w_rot: float = DEFAULT_W_ROT
    fine_horizon_s: float = 0.5
    fine_min_fraction: float = 0.15
    waypoint_tolerance_m: float = 0.025
    waypoint_tolerance_rad: float = 0.2
    bypass_radius_m: float = DEFAULT_BYPASS_RADIUS
    grasp_tolerance_m: float = 0.01
    grasp_tolerance_rad: float = math.radians(8.0)
    confirm_s: float = 0.5
    assist_threshold: float = 0.25
    handover_min_progress: float = 0.2
    evidence_rate: float = 1.0
    goal_gain: float = 1.0
    trajectory_gain: float = 2.0
    evidence_against: float = 2.0
    evidence_leak_s: float = 3.0
    evidence_noise: float = 0.5
    handover_threshold: float = 1.0
    resume_threshold: float = 0.5
    evidence_max: float = 2.0
    ghost_tolerance_m: float = 0.02
    ghost_tolerance_rad: float = math.radians(15.0)

    def __post_init__(self) -> None:
        ranges = {
            "decision_period_s": (0.01, 5.0),
            "reaction_delay_s": (0.0, 5.0),
            "beta": (0.0, 1000.0),
            "switch_cost": (0.0, 10.0),
            "mode_switch_s": (0.0, 5.0),
            "linear_speed": (1e-4, 10.0),
            "angular_speed": (1e-4, 10.0),
            "w_rot": (0.0, 10.0),
            "fine_horizon_s": (0.01, 10.0),
            "fine_min_fraction": (0.05, 1.0),
            "waypoint_tolerance_m": (1e-4, 1.0),
            "waypoint_tolerance_rad": (1e-4, math.pi),
            "bypass_radius_m": (0.0, 1.0),
            "grasp_tolerance_m": (1e-4, 1.0),
            "grasp_tolerance_rad": (1e-4, math.pi),
            "confirm_s": (0.0, 10.0),
            "assist_threshold": (0.0, 2.0),
            "handover_min_progress": (0.0, 1.0),
            "evidence_rate": (0.0, 100.0),
            "goal_gain": (0.0, 100.0),
            "trajectory_gain": (0.0, 100.0),
            "evidence_against": (0.0, 100.0),
            "evidence_leak_s": (0.01, 1000.0),
            "evidence_noise": (0.0, 100.0),
            "handover_threshold": (1e-6, 1000.0),
            "resume_threshold": (0.0, 1000.0),
            "evidence_max": (1e-6, 1000.0),
            "ghost_tolerance_m": (1e-4, 1.0),
            "ghost_tolerance_rad": (1e-4, math.pi),
        }
        check_ranges(self, ranges)
        if not self.resume_threshold <= self.handover_threshold <= self.evidence_max:
            raise ValueError(
                f"handover_threshold: {self.handover_threshold} must lie between resume_threshold "
                f"({self.resume_threshold}) and evidence_max ({self.evidence_max})"
            )

    def multiplier(self, sphere_on_mine: bool, ghosts_lead_to_mine: bool) -> float:
        """How much the display sharpens the motion evidence: 1 + goal_gain [sphere on my object]
        + trajectory_gain [ghosts to my grasp, the arm heading to the next ghost]."""
        return 1.0 + self.goal_gain * sphere_on_mine + self.trajectory_gain * ghosts_lead_to_mine
