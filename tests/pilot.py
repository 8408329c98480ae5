"""A participant for the session tests: the simulated operator's decisions, through a person's hands.

The tests of a person's session need someone who grasps the objects with a pad on a web page or
with the terminal's keyboard, as a person would: pressing the mode switch to change modes,
pressing the gripper toggle, pushing sticks or holding keys. ``Pilot`` is that someone: each
robot state goes to a ``SimulatedOperator`` (services/input/simulated.py) instructed by the
trial events, and what it would command is turned into the pad's axes and buttons
(``pad``: the standard mapping, services/input/browser.py and mappings/dualshock4.toml) or the
keys to type (``keys``: services/input/keyboard.py). The pilot keeps its own account of the
input service's modal state (mode, the gripper toggle, open again at each trial_start), since
presses, not commands, are all it sends.
"""

from __future__ import annotations

import threading

from common.messages import RobotState, TrialEvent
from common.scene import Scene
from services.input.keyboard import KEYS
from services.input.simulated import SimulatedOperator, attempt_seed

__all__ = ["Pilot", "MODE_BUTTON", "GRIPPER_BUTTON"]

#: The standard mapping's buttons the dualshock4 mapping uses: Cross switches modes, Circle the gripper.
MODE_BUTTON, GRIPPER_BUTTON = 0, 1
#: Twist axis (in either mode: x/roll, y/pitch, z/yaw) -> (standard axis, sign): the left stick's
#: y is -x and -roll, its x is -y and -pitch, the right stick's y is -z and -yaw.
STICKS = {0: (1, -1.0), 1: (0, -1.0), 2: (3, -1.0)}
DEADZONE = 0.12


class Pilot:
    """Thread-safe: ``on_state`` and ``on_event`` from zenoh threads, ``pad``/``keys`` from the test's."""

    def __init__(self, scene: Scene, seed: int = 0) -> None:
        self.operator = SimulatedOperator(scene, seed=seed)
        self._lock = threading.Lock()
        self._state: RobotState | None = None
        self._want = ("position", False, [0.0] * 6)  # the operator's mode, gripper closed, deflection
        self.mode, self.closed = "position", False  # the input service's, as our presses left it
        self._pressed: int | None = None
        self.presses = 0

    def on_event(self, event: TrialEvent) -> None:
        if event.kind == "trial_start" and event.object:
            with self._lock:
                seed = (
                    attempt_seed(event.seed, event.round, event.object, event.attempt)
                    if event.seed is not None
                    else None
                )
                self.operator.instruct(event.object, event.condition, seed=seed, trial_id=event.trial_id)
                self.closed = False  # the input service opens its toggle at each trial_start
        elif event.kind in ("trial_end", "skip", "round_end", "practice_start"):
            with self._lock:
                self.operator.stop()

    def on_state(self, state: RobotState) -> None:
        with self._lock:
            cmd = self.operator.command(state)
            speeds = (self.operator.modal.linear_speed,) * 3 + (self.operator.modal.angular_speed,) * 3
            self._want = (cmd.mode, self.operator.modal.gripper_closed, [v / s for v, s in zip(cmd.twist, speeds)])

    def _next_press(self) -> tuple[int | None, list[float], str]:
        """What to press now: a button (once, released next time), else the sticks for the mode."""
        mode, closed, deflection = self._want
        offset = 0 if self.mode == "position" else 3
        if self._pressed is not None:
            self._pressed = None  # release before pressing again: a press is an edge
            return None, [0.0] * 3, self.mode
        if mode != self.mode:
            self.mode = mode
            self._pressed = MODE_BUTTON
        elif closed != self.closed:
            self.closed = closed
            self._pressed = GRIPPER_BUTTON
        if self._pressed is not None:
            self.presses += 1
            return self._pressed, [0.0] * 3, self.mode
        return None, deflection[offset : offset + 3], self.mode

    def pad(self) -> tuple[list[float], list[float]]:
        """The pad's 4 axes and 17 buttons for now (call at the page's pace, ~every 30-50 ms)."""
        with self._lock:
            button, axis_values, _ = self._next_press()
        axes, buttons = [0.0] * 4, [0.0] * 17
        if button is not None:
            buttons[button] = 1.0
        for i, f in enumerate(axis_values):
            if f:
                index, sign = STICKS[i]
                # the input's dead zone rescales |v| in (dz, 1] onto (0, 1]: push so it reads f
                axes[index] = sign * (1.0 if f > 0 else -1.0) * (DEADZONE + abs(f) * (1.0 - DEADZONE))
        return axes, buttons

    def keys(self) -> str:
        """The keys to type now (the keyboard source's letters; shift for slow): repeat at ~30 Hz
        as a terminal's autorepeat would while a key is held."""
        with self._lock:
            button, axis_values, _ = self._next_press()
        if button == MODE_BUTTON:
            return "m"
        if button == GRIPPER_BUTTON:
            return " "
        out = ""
        for letter, (axis, sign) in KEYS.items():
            f = axis_values[axis]
            if f and (f > 0) == (sign > 0):
                out += letter if abs(f) > 0.65 else letter.upper()  # shift: the slow fraction
        return out
