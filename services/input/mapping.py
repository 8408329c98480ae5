"""Gamepad mappings: which evdev codes drive which twist axis in each mode, loaded from TOML.

A mapping names its device (``device_names``, exact evdev names), the deadzone, the speed
limits, the two toggle buttons and one entry per analog axis. An axis entry says what the
control drives in position mode and in angular mode as a signed axis name (``+x``, ``-roll``,
``none``). Codes are evdev names (``ABS_Y``, ``BTN_SOUTH``) so the file reads like the
kernel's documentation; they are resolved to numbers once, at load time.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Literal

import msgspec

from common.extras import needs
from services.input.source import AXES

__all__ = [
    "AxisMapping",
    "GamepadMapping",
    "MappingError",
    "BUILTIN",
    "load_mapping",
    "parse_mapping",
    "mapping_for_name",
]

MAPPINGS_DIR = Path(__file__).with_name("mappings")
#: The mappings shipped with the package, by name.
BUILTIN = {"dualshock4": MAPPINGS_DIR / "dualshock4.toml", "dualsense": MAPPINGS_DIR / "dualsense.toml"}


@cache
def _codes() -> dict[str, int]:
    """evdev's code numbers by name. Imported here, not above: the input service's other sources
    (simulated, keyboard, replay) run without evdev (the ``gamepad`` extra)."""
    with needs("gamepad", "a gamepad mapping (the gamepad and browser sources)"):
        from evdev import ecodes
    return ecodes.ecodes


class MappingError(ValueError):
    """A mapping file that is not valid; the message names the field."""


class AxisMapping(msgspec.Struct, frozen=True, kw_only=True):
    """One analog control. ``kind``: ``stick`` rests at the middle of [min, max] and reads
    -1..1; ``trigger`` rests at ``min`` and reads 0..1. ``min``/``max``: raw range (defaults;
    the device's absinfo replaces them on connect). ``position``/``angular``: the signed
    twist axis it drives in each mode, or ``none``."""

    code: str
    kind: Literal["stick", "trigger"] = "stick"
    min: int = 0
    max: int = 255
    position: str = "none"
    angular: str = "none"

    @property
    def number(self) -> int:
        return _codes()[self.code]


class GamepadMapping(msgspec.Struct, frozen=True, kw_only=True):
    """A controller layout. ``deadzone``: fraction of full deflection read as rest, in
    [0, 0.9). ``linear_speed`` (m/s) / ``angular_speed`` (rad/s): twist at full deflection.
    ``mode_button``/``gripper_button``: EV_KEY codes of the two toggles."""

    name: str
    device_names: list[str] = []
    deadzone: float = 0.12
    linear_speed: float = 0.10
    angular_speed: float = 0.5
    mode_button: str = "BTN_SOUTH"
    gripper_button: str = "BTN_EAST"
    axes: list[AxisMapping] = []

    @property
    def mode_code(self) -> int:
        return _codes()[self.mode_button]

    @property
    def gripper_code(self) -> int:
        return _codes()[self.gripper_button]


def _signed_axis(where: str, value: str) -> tuple[int, float] | None:
    """(axis index, sign) of ``+x``/``-roll``; None for ``none``."""
    if value == "none":
        return None
    if len(value) < 2 or value[0] not in "+-" or value[1:] not in AXES:
        raise MappingError(
            f"{where}: {value!r} is not 'none' or a signed axis like +x, -roll (axes: {', '.join(AXES)})"
        )
    return AXES.index(value[1:]), (1.0 if value[0] == "+" else -1.0)


def validate_mapping(m: GamepadMapping) -> GamepadMapping:
    """Check what the schema cannot express; return ``m`` or raise MappingError."""
    if not 0.0 <= m.deadzone < 0.9:
        raise MappingError(f"$.deadzone: {m.deadzone} is outside [0, 0.9)")
    for name in ("linear_speed", "angular_speed"):
        v = getattr(m, name)
        if not 0.0 < v <= 10.0:
            raise MappingError(f"$.{name}: {v} is outside (0, 10]")
    for name in ("mode_button", "gripper_button"):
        code = getattr(m, name)
        if _codes().get(code) is None or not code.startswith(("BTN_", "KEY_")):
            raise MappingError(f"$.{name}: {code!r} is not an evdev key code like BTN_SOUTH")
    if m.mode_button == m.gripper_button:
        raise MappingError("$.gripper_button: must differ from mode_button")
    seen: set[str] = set()
    for i, ax in enumerate(m.axes):
        where = f"$.axes[{i}]"
        if not ax.code.startswith("ABS_") or _codes().get(ax.code) is None:
            raise MappingError(f"{where}.code: {ax.code!r} is not an evdev absolute axis like ABS_X")
        if ax.code in seen:
            raise MappingError(f"{where}.code: {ax.code} is mapped twice")
        seen.add(ax.code)
        if ax.max <= ax.min:
            raise MappingError(f"{where}.max: {ax.max} must be greater than min {ax.min}")
        position, angular = _signed_axis(f"{where}.position", ax.position), _signed_axis(f"{where}.angular", ax.angular)
        if position is not None and position[0] >= 3:
            raise MappingError(f"{where}.position: {ax.position} is a rotation; position mode drives x, y, z")
        if angular is not None and angular[0] < 3:
            raise MappingError(f"{where}.angular: {ax.angular} is a translation; angular mode drives roll, pitch, yaw")
    return m


def parse_mapping(text: str | bytes) -> GamepadMapping:
    try:
        m = msgspec.toml.decode(text, type=GamepadMapping)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise MappingError(f"mapping: {exc}") from exc
    return validate_mapping(m)


def load_mapping(path_or_name: str | Path) -> GamepadMapping:
    """Load a mapping file, or a built-in mapping by name (``dualshock4``, ``dualsense``)."""
    path = BUILTIN.get(str(path_or_name), Path(path_or_name))
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise MappingError(
            f"mapping: cannot read {path}: {exc.strerror} (built-in mappings: {', '.join(BUILTIN)})"
        ) from exc
    try:
        return parse_mapping(text)
    except MappingError as exc:
        raise MappingError(f"{path}: {exc}") from exc


def mapping_for_name(device_name: str) -> GamepadMapping:
    """The built-in mapping for a device name: DualSense if it says so, else DualShock 4."""
    return load_mapping("dualsense" if "dualsense" in device_name.lower() else "dualshock4")
