"""The simulator's pure core: the kinematic Fetch arm stepped one tick at a time.

``ArmSim.step(command)`` turns the commanded gripper twist into joint velocities (damped least
squares, velocity and position limits, see ik.py), integrates them with pinocchio over one
tick, applies the gripper request, and returns the new RobotState with any GraspEvents. No
I/O and no wall clock: the same commands give the same states, which is what lockstep runs and
tests rely on.

Message time: the simulator is the rig's clock. Tick k has stamp ``k * dt_ns``. The clock never
goes back, not even on reset: a reset takes one tick, so a command answering a state from
before the reset is recognisably older than it and is ignored. Tick 0 (stamp 0) is never
published, because a Publisher fills a zero stamp with wall time: construction performs the
first reset, so the first state is tick 1.

Which commands move the arm (checked in this order):
- None, or a command stamped before the last reset: no command, the arm holds still.
- stale: stamped earlier than ``command_timeout_s`` of message time before the current state
  (a command stamped with the state it answers is fresh; counted in ``stale_ticks``), or
  stamped after the current state (not a sim time at all, e.g. a wall-clock stamp a Publisher
  filled in; counted in ``clock_mismatch_ticks``): the arm holds still.
- rejected: any non-finite component, a linear speed above ``max_linear_speed`` or an angular
  speed above ``max_angular_speed``, or an unknown gripper request: counted once per command
  object in ``rejected_commands``, the arm holds still.
- otherwise the twist is followed as far as the limits allow, and the gripper request (an
  edge) is applied once per command (seq, stamp, request), however often it is stepped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from common.messages import GraspEvent, LinkPose, RobotCommand, RobotState, Scene
from services.robot_sim.config import SimConfig
from services.robot_sim.grasping import Gripper, pose_of
from services.robot_sim.ik import clamp_configuration, limited_joint_velocity
from services.robot_sim.model import ARM_LINKS, fetch_model, from_angles, to_angles
from services.robot_sim.start import start_configuration

__all__ = ["ArmSim", "StepResult"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_GRIPPER_REQUESTS = ("open", "close", "none")


@dataclass(frozen=True)
class StepResult:
    """One tick's outcome: the new state and the grasp events it produced."""

    state: RobotState
    events: list[GraspEvent]


class ArmSim:
    """The simulated arm, gripper and objects of one scene."""

    def __init__(self, scene: Scene, config: SimConfig | None = None) -> None:
        self.scene = scene
        self.config = config or SimConfig()
        self.model = fetch_model(self.config.torso_height)
        self.data = self.model.createData()
        self.gripper_frame = self.model.getFrameId("gripper_link")
        self._link_frames = [(name, self.model.getFrameId(name)) for name in ARM_LINKS]
        self.dt_ns = self.config.dt_ns
        self.dt = self.dt_ns / 1e9
        self.q_start = start_configuration(self.config.torso_height, scene.start_pose)
        self.gripper = Gripper(scene, self.config.grasp_position_tol, self.config.grasp_angle_tol)
        self.tick = 0
        self.trial_id = 0
        self.rejected_commands = 0  # distinct commands refused (non-finite or out of range)
        self.stale_ticks = 0  # ticks that had a command but it was stale
        self.clock_mismatch_ticks = 0  # ticks whose command was stamped ahead of sim time
        self._last_rejected: object | None = None
        self._last_gripper_key: tuple[int, int, str] | None = None
        self._reset_ns = 0
        self._q = np.array(self.q_start)
        self._dq = np.zeros(self.model.nv)
        self._applied = np.zeros(6)
        self._command_seq = 0
        self._state: RobotState | None = None
        self.reset(0)

    # --- clock ---
    @property
    def time_ns(self) -> int:
        """Message time of the current state (ns)."""
        return self.tick * self.dt_ns

    @property
    def state(self) -> RobotState:
        """The latest state."""
        assert self._state is not None
        return self._state

    @property
    def q(self) -> np.ndarray:
        """The current pinocchio configuration (nq = 10), a copy."""
        return self._q.copy()

    # --- lifecycle ---
    def reset(self, trial_id: int = 0) -> RobotState:
        """Arm at its start pose, objects back, gripper open; takes one tick of message time."""
        self.tick += 1
        self.trial_id = int(trial_id)
        self._reset_ns = self.time_ns
        self._q = np.array(self.q_start)
        self._dq = np.zeros(self.model.nv)
        self._applied = np.zeros(6)
        self._command_seq = 0
        self.gripper.reset()
        self._forward()
        self._state = self._make_state()
        return self._state

    def set_joint_positions(self, angles: np.ndarray) -> RobotState:
        """Place the arm at 7 joint angles (clipped into the position limits), without a tick.
        For tests and tools that need the arm somewhere other than the start pose."""
        self._q = clamp_configuration(self.model, from_angles(self.model, np.asarray(angles, float)))
        self._dq = np.zeros(self.model.nv)
        self._applied = np.zeros(6)
        self.gripper.follow(self._forward())  # a held object comes along
        self._state = self._make_state()
        return self._state

    # --- one tick ---
    def step(self, command: RobotCommand | None) -> StepResult:
        """Advance one tick with ``command`` (see the module docstring for which commands move
        the arm) and return the new state and the grasp events of this tick."""
        twist, request, seq = self._accept(command)
        if np.any(twist):
            J = pin.computeFrameJacobian(self.model, self.data, self._q, self.gripper_frame, _LWA)
            dq = limited_joint_velocity(J, twist, to_angles(self.model, self._q), self.dt,
                                        self.config.ik_damping, self.config.ik_singular_threshold,
                                        self.config.ik_posture_gain)
            self._applied = J @ dq
            self._q = clamp_configuration(self.model, pin.integrate(self.model, self._q, dq * self.dt))
            self._dq = dq
        else:
            self._dq = np.zeros(self.model.nv)
            self._applied = np.zeros(6)
        self._command_seq = seq
        self.tick += 1
        gripper_pose = self._forward()
        events: list[GraspEvent] = []
        if request in ("open", "close"):
            events = self.gripper.request(request, gripper_pose, self.time_ns, self.trial_id)
        self.gripper.follow(gripper_pose)
        self._state = self._make_state()
        return StepResult(self._state, events)

    def _accept(self, command: RobotCommand | None) -> tuple[np.ndarray, str, int]:
        """(twist to follow, gripper request to apply, command seq) for ``command``."""
        hold = (np.zeros(6), "none", 0)
        if command is None or command.stamp_ns < self._reset_ns:
            return hold
        now = self.time_ns
        if command.stamp_ns > now:
            self.clock_mismatch_ticks += 1
            return hold
        if command.stamp_ns < now - self.config.command_timeout_ns:
            self.stale_ticks += 1
            return hold
        twist = self._valid_twist(command)
        if twist is None:
            if command is not self._last_rejected:
                self._last_rejected = command
                self.rejected_commands += 1
            return hold
        key = (command.seq, command.stamp_ns, command.gripper)
        request = "none"
        if key != self._last_gripper_key:
            self._last_gripper_key = key
            request = command.gripper
        return twist, request, command.seq

    def _valid_twist(self, command: RobotCommand) -> np.ndarray | None:
        if command.gripper not in _GRIPPER_REQUESTS:
            return None
        try:
            twist = np.asarray(command.twist, dtype=float).reshape(6)
        except (TypeError, ValueError):
            return None
        if not np.all(np.isfinite(twist)):
            return None
        if np.max(np.abs(twist)) > max(self.config.max_linear_speed, self.config.max_angular_speed):
            return None  # settled before the norms, which would overflow on values like 1e300
        if np.linalg.norm(twist[:3]) > self.config.max_linear_speed:
            return None
        if np.linalg.norm(twist[3:]) > self.config.max_angular_speed:
            return None
        return twist

    # --- state ---
    def _forward(self) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, self._q)
        return self.data.oMf[self.gripper_frame]

    def _make_state(self) -> RobotState:
        """The state message of the current configuration (forward kinematics already done)."""
        gripper_pose = self.data.oMf[self.gripper_frame]
        links = [LinkPose(name, pose_of(self.data.oMf[fid])) for name, fid in self._link_frames]
        return RobotState(
            stamp_ns=self.time_ns,
            tick=self.tick,
            q=[float(a) for a in to_angles(self.model, self._q)],
            dq=[float(v) for v in self._dq],
            gripper_pose=pose_of(gripper_pose),
            gripper_aperture=self.gripper.aperture,
            held_object=self.gripper.held,
            object_poses=self.gripper.object_poses(),
            link_poses=links,
            applied_twist=tuple(float(v) for v in self._applied),  # type: ignore[arg-type]
            command_seq=self._command_seq,
            trial_id=self.trial_id,
        )

    def gripper_placement(self) -> pin.SE3:
        """gripper_link in base_link at the current configuration (a copy)."""
        return pin.SE3(self._forward())
