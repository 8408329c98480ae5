"""The PlayStation gamepad source: evdev events -> modal twist commands.

Two layers, so the logic is testable with real ``evdev.InputEvent`` objects and no device:

- ``GamepadLogic`` is pure: ``feed(event)`` updates the axes and toggles, ``command()`` says
  what the operator asks for now. It follows the evdev protocol: values arrive as EV_ABS and
  EV_KEY events in frames closed by SYN_REPORT; after SYN_DROPPED the kernel's buffer
  overflowed, so events up to the next SYN_REPORT are discarded and the axes are re-read.
- ``GamepadSource`` does the device I/O through an injectable ``opener`` (a function
  returning an open device or None). A read that fails with OSError (ENODEV when the
  controller is unplugged or its Bluetooth link drops) closes the device, logs once, and from
  then on publishes inactive commands while it polls the opener every ``reconnect_s`` until
  the device returns.
"""

from __future__ import annotations

import errno
import logging
from typing import Any, Callable, Iterable, Protocol

import numpy as np
from evdev import InputEvent, ecodes

from common.messages import UserCommand
from services.input.mapping import GamepadMapping, _signed_axis, mapping_for_name
from services.input.source import CommandSource, Modal

__all__ = ["GamepadLogic", "GamepadSource", "Device", "open_gamepad"]


class Device(Protocol):
    """What the source needs of an evdev.InputDevice."""

    name: str
    path: str | bytes  # as evdev's

    def read(self) -> Iterable[InputEvent]: ...  # raises BlockingIOError when nothing is pending
    def absinfo(self, axis_num: int): ...  # -> evdev.AbsInfo (value, min, max, ...)
    def close(self) -> None: ...


class GamepadLogic:
    """Pure event -> command logic for one mapping. ``deadzone``, ``linear_speed`` and
    ``angular_speed`` override the mapping's values when given; ``modal`` carries the mode
    and gripper state over from a previous logic (a reconnect keeps the operator's mode)."""

    def __init__(
        self,
        mapping: GamepadMapping,
        deadzone: float | None = None,
        linear_speed: float | None = None,
        angular_speed: float | None = None,
        modal: Modal | None = None,
    ) -> None:
        self.mapping = mapping
        self.deadzone = mapping.deadzone if deadzone is None else deadzone
        if not 0.0 <= self.deadzone < 0.9:
            raise ValueError(f"deadzone: {self.deadzone} is outside [0, 0.9)")
        self.modal = modal or Modal()
        self.modal.linear_speed = mapping.linear_speed if linear_speed is None else linear_speed
        self.modal.angular_speed = mapping.angular_speed if angular_speed is None else angular_speed
        self.modal.__post_init__()  # validate the speeds
        self._axes = {ax.number: ax for ax in mapping.axes}
        # Per code: (axis index, sign) in position mode and in angular mode.
        self._targets = {
            ax.number: (_signed_axis("position", ax.position), _signed_axis("angular", ax.angular))
            for ax in mapping.axes
        }
        self._range = {code: (ax.min, ax.max) for code, ax in self._axes.items()}
        self._raw: dict[int, int] = {}
        self._dropping = False
        self.needs_resync = False
        self.rest()

    # --- inputs ---
    def set_range(self, code: int, lo: int, hi: int) -> None:
        """Use the device's absinfo range for ``code`` (ignored if degenerate)."""
        if code in self._range and hi > lo:
            self._range[code] = (lo, hi)

    def raw_range(self, code: int) -> tuple[int, int] | None:
        """The raw (min, max) of mapped axis ``code``; None for a code the mapping has not."""
        return self._range.get(code)

    def set_value(self, code: int, value: int) -> None:
        if code in self._axes:
            self._raw[code] = value

    def rest(self) -> None:
        """Every axis at rest: sticks centred, triggers released."""
        for code, ax in self._axes.items():
            lo, hi = self._range[code]
            self._raw[code] = lo if ax.kind == "trigger" else self._centre(code)

    def _centre(self, code: int) -> int:
        """A stick's rest value: the middle of its range, rounded up (128 of 0..255, 0 of
        -32768..32767), which is what the controllers report at rest."""
        lo, hi = self._range[code]
        return (lo + hi + 1) // 2

    def feed(self, event: InputEvent) -> None:
        """Apply one evdev event."""
        if event.type == ecodes.EV_SYN:
            if event.code == ecodes.SYN_DROPPED:
                self._dropping = True
            elif event.code == ecodes.SYN_REPORT and self._dropping:
                self._dropping, self.needs_resync = False, True
            return
        if self._dropping:
            return
        if event.type == ecodes.EV_ABS:
            self.set_value(event.code, event.value)
        elif event.type == ecodes.EV_KEY and event.value == 1:  # 1 press, 0 release, 2 autorepeat
            if event.code == self.mapping.mode_code:
                self.modal.toggle_mode()
            elif event.code == self.mapping.gripper_code:
                self.modal.toggle_gripper()

    # --- outputs ---
    def normalized(self, code: int) -> float:
        """The deflection of axis ``code`` after the deadzone: -1..1 (stick) or 0..1 (trigger).
        A stick's two halves are scaled separately, so rest reads exactly 0 and both ends read
        exactly -1 and 1 although an integer range has no exact middle. Outside the deadzone the
        value is rescaled so it starts from 0 at the deadzone's edge rather than jumping."""
        ax, (lo, hi) = self._axes[code], self._range[code]
        raw = self._raw[code]
        if ax.kind == "trigger":
            v = (raw - lo) / (hi - lo)
        else:
            c = self._centre(code)
            v = (raw - c) / ((c - lo) if raw < c else max(hi - c, 1))
        v = float(np.clip(v, -1.0, 1.0))
        if abs(v) <= self.deadzone:
            return 0.0
        return float(np.sign(v)) * (abs(v) - self.deadzone) / (1.0 - self.deadzone)

    def deflection(self) -> np.ndarray:
        """Six fractions of the speed limits for the current mode (summed, then clipped)."""
        d = np.zeros(6)
        which = 0 if self.modal.mode == "position" else 1
        for code, targets in self._targets.items():
            target = targets[which]
            if target is not None:
                d[target[0]] += target[1] * self.normalized(code)
        return np.clip(d, -1.0, 1.0)

    def command(self, source: str = "gamepad") -> UserCommand:
        return self.modal.command(self.deflection(), source)


def _matches(device, names: list[str], mapping: GamepadMapping) -> bool:
    """A device node that is one of ``names`` and has the mapped buttons and axes (the
    controller's touchpad and motion-sensor nodes share its name but not its buttons)."""
    if device.name not in names:
        return False
    caps = device.capabilities(absinfo=False)
    return mapping.mode_code in caps.get(ecodes.EV_KEY, []) and all(
        ax.number in caps.get(ecodes.EV_ABS, []) for ax in mapping.axes
    )


def open_gamepad(spec: str | None, mapping: GamepadMapping, names: list[str] | None = None) -> Device | None:
    """Open the gamepad named by ``spec``: a device path (``/dev/input/event5``), an exact
    device name, or None for any device named in ``names`` (default: the mapping's
    device_names). Returns None when no such device is present right now."""
    import evdev  # late: listing devices needs /dev/input, the pure logic does not

    if spec and spec.startswith("/"):
        try:
            return evdev.InputDevice(spec)
        except OSError:
            return None
    wanted = [spec] if spec else (names or mapping.device_names)
    for path in sorted(evdev.list_devices()):
        try:
            device = evdev.InputDevice(path)
        except OSError:  # vanished or not readable by this user
            continue
        if _matches(device, wanted, mapping):
            return device
        device.close()
    return None


class GamepadSource(CommandSource):
    """A gamepad as a ``CommandSource``. ``opener()`` returns an open device or None (the
    seam: the node passes ``open_gamepad``, tests pass a fake device bus). With
    ``auto_mapping`` the built-in mapping is chosen by the connected device's name.
    ``reconnect_s``: how often (in the poll clock) to look for a missing device."""

    name = "gamepad"

    def __init__(
        self,
        mapping: GamepadMapping,
        opener: Callable[[], Device | None],
        deadzone: float | None = None,
        linear_speed: float | None = None,
        angular_speed: float | None = None,
        reconnect_s: float = 1.0,
        auto_mapping: bool = False,
        log: logging.Logger | None = None,
    ) -> None:
        if not 0.0 < reconnect_s <= 60.0:
            raise ValueError(f"reconnect_s: {reconnect_s} is outside (0, 60]")
        self._overrides: dict[str, Any] = dict(
            deadzone=deadzone, linear_speed=linear_speed, angular_speed=angular_speed
        )
        self.logic = GamepadLogic(mapping, **self._overrides)
        self._opener = opener
        self._auto = auto_mapping
        self._reconnect_ns = int(reconnect_s * 1e9)
        self._next_try_ns = 0
        self.device: Device | None = None
        self.disconnects = 0
        self._missing_logged = False
        self.log = log or logging.getLogger("sc.input.gamepad")

    @property
    def connected(self) -> bool:
        return self.device is not None

    def _connect(self, now_ns: int) -> None:
        self._next_try_ns = now_ns + self._reconnect_ns
        try:
            device = self._opener()
        except OSError as exc:
            device = None
            self.log.debug("opening the gamepad failed: %s", exc)
        if device is None:
            if not self._missing_logged:
                self._missing_logged = True
                self.log.warning(
                    "no gamepad found; publishing inactive commands and looking again every %.1f s",
                    self._reconnect_ns / 1e9,
                )
            return
        if self._auto:
            self.logic = GamepadLogic(mapping_for_name(device.name), modal=self.logic.modal, **self._overrides)
        self.logic.rest()
        self.logic.modal.reset_edges()
        self.device = device
        self._resync()
        self._missing_logged = False
        self.log.info("gamepad connected: %s (%s), mapping %s", device.name, device.path, self.logic.mapping.name)

    def _resync(self) -> None:
        """Read ranges and current values from the device (on connect and after SYN_DROPPED)."""
        assert self.device is not None
        for ax in self.logic.mapping.axes:
            info = self.device.absinfo(ax.number)
            self.logic.set_range(ax.number, info.min, info.max)
            self.logic.set_value(ax.number, info.value)
        self.logic.needs_resync = False

    def _disconnect(self, exc: OSError) -> None:
        self.disconnects += 1
        self.log.warning(
            "gamepad lost (%s); publishing inactive commands until it returns", errno.errorcode.get(exc.errno or 0, exc)
        )
        try:
            self.device.close()  # type: ignore[union-attr]
        except OSError:
            pass
        self.device = None
        self._missing_logged = True  # this loss is logged; don't log "no gamepad" as well
        self.logic.rest()
        self.logic.modal.reset_edges()

    def poll(self, now_ns: int) -> UserCommand:
        if self.device is None and now_ns >= self._next_try_ns:
            self._connect(now_ns)
        if self.device is not None:
            try:
                for event in self.device.read():
                    self.logic.feed(event)
                if self.logic.needs_resync:
                    self._resync()
            except BlockingIOError:  # nothing pending this tick
                pass
            except OSError as exc:  # ENODEV: unplugged; EIO/EBADF: link gone
                self._disconnect(exc)
                self._next_try_ns = now_ns + self._reconnect_ns
        if self.device is None:
            return self.logic.modal.command(None, self.name)
        return self.logic.command(self.name)

    def close(self) -> None:
        if self.device is not None:
            try:
                self.device.close()
            except OSError:
                pass
            self.device = None
