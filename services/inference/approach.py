"""Simulated approaches of a modal operator toward one grasp, for calibrating beta and for
tests. No I/O; the twists are what a gamepad would send (UserCommand.twist).

The operator drives the modal controller of the brief: in position mode the stick gives a
translation, in angular mode a rotation, never both. An approach has two phases:

- translate along the straight line from the start to the grasp pose (its final keypoint);
- rotate in place to the grasp orientation, when it differs from the gripper's.

``orient_first`` puts the rotation first, as the expert trajectories do (every keypoint of a
grasp already has the grasp's orientation, so the gripper is aligned before it approaches);
otherwise it comes last (line up the position, then turn the wrist). Both are realistic and
both are simulated; beta is calibrated on their mix.

``straight_line`` is exact and noise-free: positions interpolated on the line at the linear
speed, rotation at the angular speed about the fixed axis to the grasp orientation, and the
stick pointing exactly where the gripper goes. ``noisy_approach`` closes the loop like a
person: each step the operator re-aims at the grasp with a noisy stick direction (and now and
then presses a wrong direction), and the gripper moves by tau with what the stick said.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.geometry import ActionSet, quat_angle, quat_conj, quat_exp, quat_log, quat_mul, tau
from common.messages import Scene

__all__ = ["ModalOperator", "ApproachStep", "grasp_poses", "straight_line", "noisy_approach"]


@dataclass(frozen=True)
class ModalOperator:
    """How the simulated operator approaches a grasp."""

    #: Rotate to the grasp orientation before translating (True) or after (False).
    orient_first: bool = True
    #: Std of Gaussian noise added to the unit stick direction, per axis (0: exact aim).
    direction_noise: float = 0.0
    #: Chance per step of pressing a uniformly random unit action instead (a slip).
    lapse: float = 0.0
    #: Orientation error (rad) the operator accepts without turning the wrist.
    aligned_below: float = 0.02

    def __post_init__(self) -> None:
        if not (0.0 <= self.direction_noise <= 10.0):
            raise ValueError(f"direction_noise: {self.direction_noise} is outside [0, 10]")
        if not (0.0 <= self.lapse <= 1.0):
            raise ValueError(f"lapse: {self.lapse} is outside [0, 1]")
        if not (0.0 < self.aligned_below <= np.pi):
            raise ValueError(f"aligned_below: {self.aligned_below} is outside (0, pi]")


@dataclass(frozen=True)
class ApproachStep:
    """The gripper pose when the operator sends ``twist``; ``progress`` is the fraction of the
    start-to-grasp distance covered (0 at the start, 1 at the grasp)."""

    p: np.ndarray
    q: np.ndarray
    twist: np.ndarray
    progress: float


def grasp_poses(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) positions and (N, 4) orientations of every grasp's final keypoint, goal by goal."""
    kps = [g.keypoints[-1].pose for obj in scene.objects for g in obj.grasps]
    return np.array([k.position for k in kps], float), np.array([k.orientation for k in kps], float)


def _rotation_steps(
    p: np.ndarray, q: np.ndarray, q_goal: np.ndarray, step: float, speed: float
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rotvec = quat_log(quat_mul(q_goal, quat_conj(q)))  # base_link, tau turns by exp(w dt) q
    angle = float(np.linalg.norm(rotvec))
    axis = rotvec / angle
    twist = np.concatenate([np.zeros(3), axis * speed])
    return [(p, quat_mul(quat_exp(axis * step * k), q), twist) for k in range(int(np.floor(angle / step)))]


def straight_line(
    scene: Scene, grasp: int, operator: ModalOperator, actions: ActionSet, dt: float
) -> list[ApproachStep]:
    """The exact approach from ``scene.start_pose`` to grasp number ``grasp`` (goal by goal)."""
    gp, gq = grasp_poses(scene)
    p0 = np.array(scene.start_pose.position, float)
    q0 = np.array(scene.start_pose.orientation, float)
    line = gp[grasp] - p0
    length = float(np.linalg.norm(line))
    v = line / length * actions.linear_speed
    n = int(np.floor(length / (actions.linear_speed * dt)))
    turn = quat_angle(q0, gq[grasp]) > operator.aligned_below
    steps: list[ApproachStep] = []
    q = q0
    if turn and operator.orient_first:
        steps += [
            ApproachStep(p, qq, w, 0.0)
            for p, qq, w in _rotation_steps(p0, q0, gq[grasp], actions.angular_speed * dt, actions.angular_speed)
        ]
        q = gq[grasp]
    zero = np.zeros(3)
    for k in range(n):
        steps.append(ApproachStep(p0 + v * dt * k, q, np.concatenate([v, zero]), k / n))
    if turn and not operator.orient_first:
        steps += [
            ApproachStep(p, qq, w, 1.0)
            for p, qq, w in _rotation_steps(gp[grasp], q0, gq[grasp], actions.angular_speed * dt, actions.angular_speed)
        ]
    return steps


def noisy_approach(
    scene: Scene,
    grasp: int,
    operator: ModalOperator,
    actions: ActionSet,
    dt: float,
    rng: np.random.Generator,
    max_steps: int = 2000,
    aim_period: float | None = None,
) -> list[ApproachStep]:
    """A closed-loop approach with a noisy stick (see the module docstring), one command per
    ``dt``. The operator re-aims (and may slip) every ``aim_period`` seconds (every
    round(aim_period / dt) commands), holding the stick in between; None (the default) or
    anything up to dt: every command. A fixed
    aim_period makes the same operator at every command rate: a faster source samples the
    same stick more often, it does not make the hand re-aim more often."""
    gp, gq = grasp_poses(scene)
    p = np.array(scene.start_pose.position, float)
    q = np.array(scene.start_pose.orientation, float)
    start = float(np.linalg.norm(gp[grasp] - p))
    units = actions.twists
    phases = ["rotate", "translate"] if operator.orient_first else ["translate", "rotate"]
    steps: list[ApproachStep] = []
    hold = 0 if aim_period is None else max(int(round(aim_period / dt)), 1) - 1
    for phase in phases:
        held = hold  # a new phase: aim at once
        while len(steps) < max_steps:
            if phase == "translate":
                error = gp[grasp] - p
                if np.linalg.norm(error) < actions.linear_speed * dt:
                    break
                speed, offset = actions.linear_speed, 0
            else:
                error = quat_log(quat_mul(gq[grasp], quat_conj(q)))
                if np.linalg.norm(error) < max(operator.aligned_below, actions.angular_speed * dt):
                    break
                speed, offset = actions.angular_speed, 3
            if held < hold:  # still holding the last aim
                held += 1
            else:
                held = 0
                aim = error / np.linalg.norm(error) + operator.direction_noise * rng.standard_normal(3)
                twist = np.zeros(6)
                twist[offset : offset + 3] = aim / np.linalg.norm(aim) * speed
                if rng.random() < operator.lapse:
                    twist = units[rng.integers(len(units))]
            progress = 1.0 - float(np.linalg.norm(gp[grasp] - p)) / start
            steps.append(ApproachStep(p, q, twist, progress))
            p, q = tau(p, q, twist, dt)
            q = q / np.linalg.norm(q)
    return steps
