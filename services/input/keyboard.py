"""The keyboard source, for people without a gamepad: the same modal scheme from a terminal.

Keys (position mode / angular mode; the same key drives x <-> roll, y <-> pitch, z <-> yaw,
as on the gamepad):

    w / s   +x / -x      +roll / -roll          (arrow up / down too)
    a / d   +y / -y      +pitch / -pitch        (arrow left / right too)
    r / f   +z / -z      +yaw / -yaw
    m       toggle mode (position <-> angular)
    space   toggle gripper (open <-> close)
    shift   (W, A, ...) the same at ``slow_fraction`` of the speed, for the last centimetres

A terminal reports key presses, not releases: holding a key sends it once, then (after the
terminal's autorepeat delay, typically 250-600 ms) repeats it at ~30 Hz. So a key counts as
held for ``first_hold_s`` after its first press (bridging the autorepeat delay) and for
``repeat_hold_s`` after each repeat; releasing it stops the arm within ``repeat_hold_s``.

``KeyboardLogic`` is pure (bytes in, command out); ``KeyboardSource`` only puts the terminal
in cbreak mode (Ctrl-C still interrupts), reads what is pending, and restores the terminal.
"""

from __future__ import annotations

import os
import select
import termios
import tty
from typing import Any
from dataclasses import dataclass

import numpy as np

from common.config import check_ranges
from common.messages import UserCommand
from services.input.source import CommandSource, Modal

__all__ = ["KeyboardConfig", "KeyboardLogic", "KeyboardSource", "KEYS"]

#: Key -> (axis index in position mode, sign). Angular mode uses axis + 3.
KEYS: dict[str, tuple[int, float]] = {
    "w": (0, 1.0),
    "s": (0, -1.0),
    "a": (1, 1.0),
    "d": (1, -1.0),
    "r": (2, 1.0),
    "f": (2, -1.0),
}
#: ANSI cursor keys (ESC [ A..D, or ESC O A..D in application mode) -> the letter they stand for.
ARROWS = {"A": "w", "B": "s", "C": "d", "D": "a"}


@dataclass(frozen=True)
class KeyboardConfig:
    """``first_hold_s``: a newly pressed key is held this long (must exceed the terminal's
    autorepeat delay, default 0.55 s). ``repeat_hold_s``: held this long after each repeat
    (must exceed the repeat interval, default 0.12 s). ``slow_fraction``: speed of shifted
    keys as a fraction of the limit (default 0.3)."""

    first_hold_s: float = 0.55
    repeat_hold_s: float = 0.12
    slow_fraction: float = 0.3

    def __post_init__(self) -> None:
        check_ranges(self, {"first_hold_s": (0.01, 5.0), "repeat_hold_s": (0.01, 5.0), "slow_fraction": (0.01, 1.0)})


class KeyboardLogic:
    """Pure key-byte -> command logic. ``feed(data, now_ns)`` takes the bytes read from the
    terminal; ``command(now_ns)`` is the command at ``now_ns``."""

    def __init__(self, config: KeyboardConfig | None = None, modal: Modal | None = None) -> None:
        self.config = config or KeyboardConfig()
        self.modal = modal or Modal()
        self._held: dict[str, tuple[int, float]] = {}  # key letter -> (release deadline ns, speed fraction)
        self._pending = ""  # an incomplete escape sequence carried to the next read

    def _press(self, ch: str, now_ns: int) -> None:
        letter = ch.lower()
        if letter == "m":
            self.modal.toggle_mode()
            self._held.clear()  # a switch ends every motion: a held key now means another axis
            return
        if ch == " ":
            self.modal.toggle_gripper()
            return
        if letter not in KEYS:
            return
        axis, _ = KEYS[letter]
        # The opposite key of the same axis is released at once, so reversing is immediate.
        for other in [k for k in self._held if k != letter and KEYS[k][0] == axis]:
            del self._held[other]
        hold = self.config.repeat_hold_s if letter in self._held else self.config.first_hold_s
        fraction = self.config.slow_fraction if ch.isupper() else 1.0
        self._held[letter] = (now_ns + int(hold * 1e9), fraction)

    def feed(self, data: bytes, now_ns: int) -> None:
        text = self._pending + data.decode("latin-1")
        self._pending = ""
        i = 0
        while i < len(text):
            ch = text[i]
            if ch == "\x1b":
                if i + 2 >= len(text):  # split across reads: keep it for the next feed
                    self._pending = text[i:]
                    return
                if text[i + 1] in "[O":
                    final = text[i + 2]
                    if final in ARROWS:
                        self._press(ARROWS[final], now_ns)
                    # Skip the rest of a longer CSI sequence (e.g. ESC [ 1 ; 5 A).
                    j = i + 2
                    while j < len(text) and not ("@" <= text[j] <= "~"):
                        j += 1
                    i = j + 1
                    continue
                i += 1  # a lone ESC
                continue
            self._press(ch, now_ns)
            i += 1

    def deflection(self, now_ns: int) -> np.ndarray:
        d = np.zeros(6)
        offset = 0 if self.modal.mode == "position" else 3
        for letter, (deadline, fraction) in list(self._held.items()):
            if now_ns >= deadline:
                del self._held[letter]
                continue
            axis, sign = KEYS[letter]
            d[axis + offset] = sign * fraction
        return d

    def command(self, now_ns: int, source: str = "keyboard") -> UserCommand:
        return self.modal.command(self.deflection(now_ns), source)


class KeyboardSource(CommandSource):
    """Reads keys from the terminal ``fd`` (default stdin) without echo or line buffering."""

    name = "keyboard"

    def __init__(
        self,
        fd: int | None = None,
        config: KeyboardConfig | None = None,
        linear_speed: float = 0.10,
        angular_speed: float = 0.5,
    ) -> None:
        self.fd = 0 if fd is None else fd
        if not os.isatty(self.fd):
            raise ValueError("keyboard: the keyboard source needs a terminal on stdin (got a pipe or file)")
        self.logic = KeyboardLogic(config, Modal(linear_speed=linear_speed, angular_speed=angular_speed))
        self._saved: list[Any] | None = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)  # no echo, no line buffering; Ctrl-C still raises SIGINT

    def poll(self, now_ns: int) -> UserCommand:
        while self.fd >= 0 and select.select([self.fd], [], [], 0)[0]:
            data = os.read(self.fd, 1024)
            if not data:
                break
            self.logic.feed(data, now_ns)
        return self.logic.command(now_ns, self.name)

    def close(self) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None
