"""What each control of the participant's pad (or keyboard) does, for the tutorial's drawing.

Derived from the input service's own mapping files (services/input/mappings/<pad>.toml, read
here as data: common imports no service), so the tutorial says what the pad really does: per
control, where it is drawn (``where``: ``left_stick``, ``r2``, ``cross``...), its name, and what
it drives in position mode and in angular mode, or the toggle it is (mode switch, gripper). The
keyboard's keys are services/input/keyboard.py's (``KEYBOARD`` repeats them; a test checks that
they match). ``layout(pad)``: the pad's layout, the keyboard's for an empty name; ValueError for
a pad with no mapping file.
"""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path
from typing import Literal

import msgspec

__all__ = [
    "Control",
    "Layout",
    "layout",
    "MAPPINGS_DIR",
    "KEYBOARD",
    "MODE_KEY",
    "GRIPPER_KEY",
    "ARROW_KEYS",
    "AXIS_WORDS",
]

MAPPINGS_DIR = Path(__file__).resolve().parents[1] / "services" / "input" / "mappings"
_PAD_NAME = re.compile(r"^[a-z0-9_]{1,32}$")

#: What a signed twist axis means to the participant (base_link: x forward, y left, z up).
AXIS_WORDS = {
    "+x": "forward",
    "-x": "back",
    "+y": "left",
    "-y": "right",
    "+z": "up",
    "-z": "down",
    "+roll": "roll +",
    "-roll": "roll \u2212",
    "+pitch": "pitch +",
    "-pitch": "pitch \u2212",
    "+yaw": "yaw +",
    "-yaw": "yaw \u2212",
}
#: evdev axis -> (where it is drawn, its name, the motion that reads low, the one that reads high).
#: A stick reads low up and left, so its mapped sign is flipped for "up"/"left".
_AXES = {
    "ABS_X": ("left_stick", "Left stick", "left", "right"),
    "ABS_Y": ("left_stick", "Left stick", "up", "down"),
    "ABS_RX": ("right_stick", "Right stick", "left", "right"),
    "ABS_RY": ("right_stick", "Right stick", "up", "down"),
    "ABS_Z": ("l2", "L2 trigger", "", "press"),
    "ABS_RZ": ("r2", "R2 trigger", "", "press"),
}
#: evdev key -> (where it is drawn, its name on a PlayStation pad).
_BUTTONS = {
    "BTN_SOUTH": ("cross", "Cross \u2715"),
    "BTN_EAST": ("circle", "Circle \u25cb"),
    "BTN_WEST": ("square", "Square \u25a1"),
    "BTN_NORTH": ("triangle", "Triangle \u25b3"),
    "BTN_TL": ("l1", "L1"),
    "BTN_TR": ("r1", "R1"),
}
_TITLES = {"dualshock4": "DualShock 4", "dualsense": "DualSense"}

#: services/input/keyboard.py's keys: (key for +, key for -, position axis, angular axis).
KEYBOARD = (("w", "s", "x", "roll"), ("a", "d", "y", "pitch"), ("r", "f", "z", "yaw"))
MODE_KEY, GRIPPER_KEY = "m", "space"
#: The cursor keys that stand for letters (keyboard.py's ARROWS).
ARROW_KEYS = {"w": "\u2191", "s": "\u2193", "a": "\u2190", "d": "\u2192"}

TOGGLE_MODE = "switch mode (position \u2194 angular)"
TOGGLE_GRIPPER = "open / close the gripper"


class Control(msgspec.Struct, frozen=True, kw_only=True):
    """One control: ``where`` it is drawn, its ``name`` (with the motion: "Left stick up / down"),
    what it drives in each mode ("forward / back"), or, for a toggle, its ``action``."""

    where: str
    name: str
    kind: Literal["stick", "trigger", "button", "key"]
    position: str = ""
    angular: str = ""
    action: str = ""


class Layout(msgspec.Struct, frozen=True, kw_only=True):
    """A pad's (or the keyboard's) controls, for the tutorial: ``pad`` the mapping's name
    (``keyboard`` for none), ``title`` to show, the moving ``controls``, then the two toggles."""

    pad: str
    title: str
    controls: list[Control]
    mode: Control
    gripper: Control


class _Axis(msgspec.Struct, frozen=True):
    code: str
    kind: str = "stick"
    position: str = "none"
    angular: str = "none"


class _Mapping(msgspec.Struct, frozen=True):
    """The fields of a mapping file the tutorial needs (services/input/mapping.py has them all)."""

    name: str
    mode_button: str = "BTN_SOUTH"
    gripper_button: str = "BTN_EAST"
    axes: list[_Axis] = []


def _flip(signed: str) -> str:
    return ("-" if signed[0] == "+" else "+") + signed[1:] if signed[:1] in "+-" else signed


def _words(low: str, high: str) -> str:
    """What the control does at its low end / its high end ("forward / back"); "" when nothing."""
    parts = [AXIS_WORDS.get(s, "") for s in (low, high) if s]
    return " / ".join(p for p in parts if p)


def _axis_control(ax: _Axis) -> Control:
    if ax.code not in _AXES:
        raise ValueError(f"axis {ax.code}: not a control the tutorial can draw ({', '.join(_AXES)})")
    where, name, low, high = _AXES[ax.code]
    if ax.kind == "trigger":  # rests at 0: a press drives the mapped sign
        return Control(
            where=where, name=name, kind="trigger", position=_words("", ax.position), angular=_words("", ax.angular)
        )
    return Control(
        where=where,
        name=f"{name} {low} / {high}",
        kind="stick",
        position=_words(_flip(ax.position), ax.position),
        angular=_words(_flip(ax.angular), ax.angular),
    )


def _button(code: str, action: str) -> Control:
    if code not in _BUTTONS:
        raise ValueError(f"button {code}: not a button the tutorial can draw ({', '.join(_BUTTONS)})")
    where, name = _BUTTONS[code]
    return Control(where=where, name=name, kind="button", action=action)


def _keyboard() -> Layout:
    def name(plus: str, minus: str) -> str:
        arrows = f" (or {ARROW_KEYS[plus]} / {ARROW_KEYS[minus]})" if plus in ARROW_KEYS else ""
        return f"{plus.upper()} / {minus.upper()}{arrows}"

    controls = [
        Control(
            where=f"key_{plus}{minus}",
            name=name(plus, minus),
            kind="key",
            position=_words(f"+{lin}", f"-{lin}"),
            angular=_words(f"+{ang}", f"-{ang}"),
        )
        for plus, minus, lin, ang in KEYBOARD
    ]
    return Layout(
        pad="keyboard",
        title="Keyboard",
        controls=controls,
        mode=Control(where="key_m", name="M", kind="key", action=TOGGLE_MODE),
        gripper=Control(where="key_space", name="Space", kind="key", action=TOGGLE_GRIPPER),
    )


@lru_cache(maxsize=16)
def layout(pad: str) -> Layout:
    """The tutorial's layout for ``pad`` (a mapping file's name; "" or "keyboard": the keyboard)."""
    if pad in ("", "keyboard"):
        return _keyboard()
    path = MAPPINGS_DIR / f"{pad}.toml"
    if not _PAD_NAME.match(pad) or not path.is_file():
        known = sorted(p.stem for p in MAPPINGS_DIR.glob("*.toml"))
        raise ValueError(f"pad {pad!r}: no mapping file (known: {', '.join(known)}, or empty for the keyboard)")
    try:
        mapping = msgspec.toml.decode(path.read_bytes(), type=_Mapping)
    except (OSError, msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise ValueError(f"pad {pad!r}: {path} unreadable ({exc})") from exc
    controls = [_axis_control(ax) for ax in mapping.axes if (ax.position, ax.angular) != ("none", "none")]
    return Layout(
        pad=pad,
        title=_TITLES.get(pad, pad),
        controls=controls,
        mode=_button(mapping.mode_button, TOGGLE_MODE),
        gripper=_button(mapping.gripper_button, TOGGLE_GRIPPER),
    )
