"""The one interface every input backend implements, and the modal controller they share.

A ``CommandSource`` is polled once per publishing tick with the current time and answers
with the ``UserCommand`` for that tick. Gamepad, keyboard and replay are polled by the node's
fixed-rate loop; the simulated operator answers robot states instead (see ``simulated.py``)
but builds its commands with the same ``Modal`` helper, so every source reports mode, mode
switches and gripper requests the same way.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from common.messages import ZERO_TWIST, Mode, UserCommand

__all__ = ["CommandSource", "Modal", "AXES"]

#: The six twist axes in order; position mode drives the first three, angular mode the rest.
AXES = ("x", "y", "z", "roll", "pitch", "yaw")


class CommandSource(ABC):
    """A backend producing one ``UserCommand`` per tick."""

    #: Reported in ``UserCommand.source``.
    name: str = ""

    @abstractmethod
    def poll(self, now_ns: int) -> UserCommand:
        """Read whatever input is pending and return the command for this tick. ``now_ns``
        is the caller's clock (monotonic for live sources); the node stamps the message."""

    def on_reset(self) -> None:
        """The simulator was reset into a new attempt (a trial_start): its gripper is open again.
        A source whose gripper control is a toggle starts it open too, or a person's first press
        after a grasp would ask to open an open gripper and need a second press to close it."""
        modal = getattr(getattr(self, "logic", None), "modal", None)
        if isinstance(modal, Modal):
            modal.gripper_opened()

    def close(self) -> None:
        """Release devices and terminals. Safe to call twice."""

    def __enter__(self) -> "CommandSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Modal:
    """The paper's modal controller state: one mode at a time, a toggle for the mode, a
    toggle for the gripper, and scaling of unit deflections to the speed limits.

    ``linear_speed`` (m/s) and ``angular_speed`` (rad/s) are the maxima a full deflection
    maps to; the defaults are the action set U's speeds (common.geometry.ActionSet).
    The gripper starts open, so its first toggle requests ``close``.
    """

    linear_speed: float = 0.10
    angular_speed: float = 0.50
    mode: Mode = "position"
    mode_switches: int = 0
    gripper_closed: bool = False
    _gripper_edge: str = "none"
    _switched: bool = False

    def __post_init__(self) -> None:
        for name in ("linear_speed", "angular_speed"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 < v <= 10.0):
                raise ValueError(f"{name}: {v} is outside (0, 10]")

    def toggle_mode(self) -> None:
        self.mode = "angular" if self.mode == "position" else "position"
        self.mode_switches += 1
        self._switched = True

    def toggle_gripper(self) -> None:
        self.gripper_closed = not self.gripper_closed
        self._gripper_edge = "close" if self.gripper_closed else "open"

    def gripper_opened(self) -> None:
        """The gripper was opened by someone else (a reset): the next toggle asks to close it."""
        self.gripper_closed = False

    def request_gripper(self, request: str) -> None:
        """Ask for ``open`` or ``close`` directly (the simulated operator's way)."""
        self.gripper_closed = request == "close"
        self._gripper_edge = request

    def command(
        self, deflection: np.ndarray | Sequence[float] | None, source: str, state_seq: int = 0, stamp_ns: int = 0
    ) -> UserCommand:
        """The command for this tick. ``deflection`` is six values in [-1, 1] (fractions of
        the speed limit per axis; None or all zero for no motion). The gripper request and the
        mode-switch flag are edges: they appear in exactly one command."""
        twist = ZERO_TWIST
        moving = False
        if deflection is not None:
            # Plain floats: this runs once per tick for every source, numpy would dominate it.
            values = [min(1.0, max(-1.0, float(v))) for v in deflection]
            if any(values):
                moving = True
                lin, ang = self.linear_speed, self.angular_speed
                twist = tuple(v * (lin if i < 3 else ang) for i, v in enumerate(values))  # type: ignore[assignment]
        gripper, self._gripper_edge = self._gripper_edge, "none"
        switched, self._switched = self._switched, False
        return UserCommand(
            twist=twist,
            mode=self.mode,
            gripper=gripper,  # type: ignore[arg-type]
            active=moving or switched or gripper != "none",
            source=source,
            mode_switches=self.mode_switches,
            state_seq=state_seq,
            stamp_ns=stamp_ns,
        )

    def reset_edges(self) -> None:
        """Forget pending edges (after a disconnect nothing the device said is trusted)."""
        self._gripper_edge, self._switched = "none", False
