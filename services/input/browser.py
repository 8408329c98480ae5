"""The participant's pad read by a web page (the W3C Gamepad API, its "standard" mapping) as a
``CommandSource`` with the evdev source's own logic.

A page (the participant page or the headset client) reads ``navigator.getGamepads()`` and sends
``PadState`` snapshots (common/messages.py, on ``input/pad_state``): the four stick axes in
-1..1 and the seventeen button values in 0..1, as
the standard mapping orders them (DualShock 4, DualSense and Xbox pads on Windows, macOS and
Linux alike). Each snapshot is turned back into the evdev events a Linux pad of the same layout
reports (an axis to its evdev code, its value back on the mapping's raw range; a button's press
or release to EV_KEY 1 or 0) and fed to ``GamepadLogic``: dead zones, the two modes, the mode
switch and the gripper are the evdev source's, so completion effort means the same whatever the
source. A browser normalises a raw axis as ``2 (raw - min) / (max - min) - 1`` (a trigger as
``(raw - min) / (max - min)``), which ``raw_value`` inverts exactly.

Snapshots are offered as they arrive (``offer``, which sets ``arrived`` so the node can poll at
once rather than at its next tick) and taken in order at each poll, so a press and release
between two polls still toggles. A page sends at its frame rate while a pad is
connected; no snapshot for ``stale_s`` (0.25 s) is no input (the pad at rest, commands
inactive), as a lost link must not leave a stick held.
"""

from __future__ import annotations

import logging
import threading
from collections import deque

from evdev import InputEvent, ecodes

from common.messages import PadState, UserCommand
from services.input.gamepad import GamepadLogic
from services.input.mapping import GamepadMapping
from services.input.source import CommandSource

__all__ = ["STANDARD_AXES", "STANDARD_TRIGGERS", "STANDARD_BUTTONS", "raw_value", "pad_events", "BrowserPadSource"]

#: The standard mapping's stick axes and their evdev codes (left x, left y, right x, right y).
STANDARD_AXES = {0: "ABS_X", 1: "ABS_Y", 2: "ABS_RX", 3: "ABS_RY"}
#: The standard mapping's analog triggers (buttons 6 and 7: L2 / LT, R2 / RT) as evdev axes.
STANDARD_TRIGGERS = {6: "ABS_Z", 7: "ABS_RZ"}
#: The standard mapping's other buttons as evdev keys (0 bottom face: Cross / A; 1 right face:
#: Circle / B; 2 left: Square / X; 3 top: Triangle / Y), as Linux' hid-playstation and xpad name them.
STANDARD_BUTTONS = {
    0: "BTN_SOUTH",
    1: "BTN_EAST",
    2: "BTN_WEST",
    3: "BTN_NORTH",
    4: "BTN_TL",
    5: "BTN_TR",
    8: "BTN_SELECT",
    9: "BTN_START",
    10: "BTN_THUMBL",
    11: "BTN_THUMBR",
    12: "BTN_DPAD_UP",
    13: "BTN_DPAD_DOWN",
    14: "BTN_DPAD_LEFT",
    15: "BTN_DPAD_RIGHT",
    16: "BTN_MODE",
}
#: A button value at or above this is pressed (the Gamepad API's ``pressed`` for analog buttons
#: is the browser's own threshold; the value is what every browser reports alike).
PRESSED = 0.5


def raw_value(value: float, lo: int, hi: int, trigger: bool) -> int:
    """The raw evdev value a browser read as ``value`` from an axis of range ``lo..hi``."""
    fraction = value if trigger else (value + 1.0) / 2.0
    return lo + round(min(1.0, max(0.0, fraction)) * (hi - lo))


def pad_events(before: PadState | None, now: PadState, logic: GamepadLogic) -> list[InputEvent]:
    """The evdev events that take a pad from ``before`` to ``now``, each axis on ``logic``'s raw
    range for its code (the mapping's: a browser reports no absinfo), ending with SYN_REPORT as a
    device's report does. ``before`` None (the first snapshot, or the first after a silence):
    every mapped axis' value and no button edge, as the evdev source resyncs a pad it connects
    to (a button held at that moment is not a press)."""
    events: list[InputEvent] = []
    for index, code_name in (*STANDARD_AXES.items(), *STANDARD_TRIGGERS.items()):
        code = ecodes.ecodes[code_name]
        span = logic.raw_range(code)
        if span is None:
            continue
        trigger = index in STANDARD_TRIGGERS
        value = now.buttons[index] if trigger else now.axes[index]
        old = None if before is None else (before.buttons[index] if trigger else before.axes[index])
        if old is None or old != value:
            events.append(InputEvent(0, 0, ecodes.EV_ABS, code, raw_value(value, *span, trigger)))
    if before is not None:
        for index, code_name in STANDARD_BUTTONS.items():
            pressed = now.buttons[index] >= PRESSED
            if pressed != (before.buttons[index] >= PRESSED):
                events.append(InputEvent(0, 0, ecodes.EV_KEY, ecodes.ecodes[code_name], int(pressed)))
    events.append(InputEvent(0, 0, ecodes.EV_SYN, ecodes.SYN_REPORT, 0))
    return events


class BrowserPadSource(CommandSource):
    """A pad in a web page as a ``CommandSource``: ``offer(state, received_ns)`` from the
    transport's thread, ``poll(now_ns)`` on the input loop (the same clock for both)."""

    name = "browser"

    def __init__(
        self,
        mapping: GamepadMapping,
        deadzone: float | None = None,
        linear_speed: float | None = None,
        angular_speed: float | None = None,
        stale_s: float = 0.25,
        log: logging.Logger | None = None,
    ) -> None:
        if not 0.0 < stale_s <= 5.0:
            raise ValueError(f"stale_s: {stale_s} is outside (0, 5]")
        self.logic = GamepadLogic(mapping, deadzone=deadzone, linear_speed=linear_speed, angular_speed=angular_speed)
        self._stale_ns = int(stale_s * 1e9)
        self._arrived: deque[tuple[PadState, int]] = deque()
        self._last: PadState | None = None
        self._last_ns: int | None = None
        self.arrived = threading.Event()  # set by offer: a snapshot is waiting for a poll
        self.log = log or logging.getLogger("sc.input.browser")

    def offer(self, state: PadState, received_ns: int) -> None:
        self._arrived.append((state, received_ns))  # deque.append: safe from another thread
        self.arrived.set()

    def poll(self, now_ns: int) -> UserCommand:
        while self._arrived:
            state, received_ns = self._arrived.popleft()
            for event in pad_events(self._last, state, self.logic):
                self.logic.feed(event)
            self._last, self._last_ns = state, received_ns
        if self._last_ns is None or now_ns - self._last_ns > self._stale_ns:
            if self._last is not None:  # the page went quiet: the pad at rest until it speaks again
                self.log.warning("no pad state for %.2f s: no input until the page sends again", self._stale_ns / 1e9)
                self._last = None
                self.logic.rest()
                self.logic.modal.reset_edges()
            return self.logic.modal.command(None, self.name)
        return self.logic.command(self.name)
