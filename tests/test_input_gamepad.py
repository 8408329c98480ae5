"""Gamepad source: real evdev InputEvent sequences through the pure logic and through the
device seam (a fake evdev device bus standing in for /dev/input; the logic is the real one)."""

from __future__ import annotations

import errno
import logging

import pytest
from evdev import AbsInfo, InputEvent, ecodes

from services.input.gamepad import GamepadLogic, GamepadSource
from services.input.mapping import BUILTIN, MappingError, load_mapping, parse_mapping

DS4 = load_mapping("dualshock4")
SPEED = 0.10
ANG = 0.5


def ev(type_: int, code: int, value: int) -> InputEvent:
    return InputEvent(1700000000, 0, type_, code, value)


def syn() -> InputEvent:
    return ev(ecodes.EV_SYN, ecodes.SYN_REPORT, 0)


def axis(code: int, value: int) -> list[InputEvent]:
    return [ev(ecodes.EV_ABS, code, value), syn()]


def press(code: int) -> list[InputEvent]:
    return [ev(ecodes.EV_KEY, code, 1), syn(), ev(ecodes.EV_KEY, code, 0), syn()]


def feed(logic: GamepadLogic, events: list[InputEvent]) -> None:
    for e in events:
        logic.feed(e)


def expected(v: float, dz: float = DS4.deadzone) -> float:
    return 0.0 if abs(v) <= dz else (abs(v) - dz) / (1 - dz) * (1 if v > 0 else -1)


# --- pure logic -----------------------------------------------------------------------------


def test_sticks_at_rest_give_an_inactive_zero_command():
    cmd = GamepadLogic(DS4).command()
    assert cmd.twist == (0.0,) * 6 and not cmd.active and cmd.mode == "position" and cmd.gripper == "none"


@pytest.mark.parametrize(
    "code,value,index,twist",
    [
        (ecodes.ABS_Y, 0, 0, SPEED),  # left stick up: forward
        (ecodes.ABS_Y, 255, 0, -SPEED),
        (ecodes.ABS_X, 0, 1, SPEED),  # left stick left: +y
        (ecodes.ABS_X, 255, 1, -SPEED),
        (ecodes.ABS_RY, 0, 2, SPEED),  # right stick up: +z
        (ecodes.ABS_RZ, 255, 2, SPEED),  # R2: up
        (ecodes.ABS_Z, 255, 2, -SPEED),  # L2: down
    ],
)
def test_full_deflection_in_position_mode_drives_one_axis_at_the_speed_limit(code, value, index, twist):
    logic = GamepadLogic(DS4)
    feed(logic, axis(code, value))
    cmd = logic.command()
    assert cmd.active
    assert cmd.twist[index] == pytest.approx(twist)
    assert all(v == 0.0 for i, v in enumerate(cmd.twist) if i != index)


def test_deadzone_hides_small_deflections_and_rescales_larger_ones():
    logic = GamepadLogic(DS4)
    feed(logic, axis(ecodes.ABS_Y, 128 - 14))  # 11 % of full: inside the 12 % deadzone
    assert not logic.command().active
    feed(logic, axis(ecodes.ABS_Y, 128 - 40))  # 31 % up
    v = 40 / 128
    assert logic.command().twist[0] == pytest.approx(SPEED * expected(v))
    assert 0.0 < logic.command().twist[0] < SPEED * v  # continuous from the deadzone edge


def test_deadzone_override_and_half_trigger():
    logic = GamepadLogic(DS4, deadzone=0.0, linear_speed=0.2)
    feed(logic, axis(ecodes.ABS_RZ, 51))  # R2 at 20 %
    assert logic.command().twist[2] == pytest.approx(0.2 * 51 / 255)


def test_opposite_controls_cancel_and_sums_saturate_at_the_limit():
    logic = GamepadLogic(DS4, deadzone=0.0)
    feed(logic, axis(ecodes.ABS_RZ, 255) + axis(ecodes.ABS_Z, 255))
    assert logic.command().twist[2] == pytest.approx(0.0)
    assert not logic.command().active
    feed(logic, axis(ecodes.ABS_Z, 0) + axis(ecodes.ABS_RY, 0))  # R2 and right stick both up
    assert logic.command().twist[2] == pytest.approx(SPEED)


def test_mode_button_switches_to_angular_where_the_same_controls_rotate():
    logic = GamepadLogic(DS4)
    feed(logic, press(ecodes.BTN_SOUTH))
    switch = logic.command()
    assert switch.mode == "angular" and switch.mode_switches == 1 and switch.active
    assert switch.twist == (0.0,) * 6
    assert not logic.command().active  # the switch is an edge: one command only
    feed(logic, axis(ecodes.ABS_Y, 0) + axis(ecodes.ABS_X, 255) + axis(ecodes.ABS_RZ, 255))
    cmd = logic.command()
    assert cmd.twist[:3] == (0.0, 0.0, 0.0)
    assert cmd.twist[3:] == pytest.approx((ANG, -ANG, ANG))  # roll, pitch, yaw
    feed(logic, press(ecodes.BTN_SOUTH))
    cmd = logic.command()
    assert cmd.mode == "position" and cmd.mode_switches == 2
    assert cmd.twist[:3] == pytest.approx((SPEED, -SPEED, SPEED))


def test_autorepeat_and_release_do_not_toggle():
    logic = GamepadLogic(DS4)
    feed(
        logic,
        [ev(ecodes.EV_KEY, ecodes.BTN_SOUTH, 1), syn()]
        + [ev(ecodes.EV_KEY, ecodes.BTN_SOUTH, 2), syn()] * 5
        + [ev(ecodes.EV_KEY, ecodes.BTN_SOUTH, 0), syn()],
    )
    assert logic.command().mode_switches == 1


def test_gripper_button_toggles_close_then_open_as_single_edges():
    logic = GamepadLogic(DS4)
    feed(logic, press(ecodes.BTN_EAST))
    assert [logic.command().gripper for _ in range(3)] == ["close", "none", "none"]
    feed(logic, press(ecodes.BTN_EAST))
    first = logic.command()
    assert first.gripper == "open" and first.active
    assert logic.command().gripper == "none"


def test_events_after_syn_dropped_are_discarded_until_the_next_report():
    logic = GamepadLogic(DS4)
    feed(
        logic,
        [
            ev(ecodes.EV_SYN, ecodes.SYN_DROPPED, 0),
            ev(ecodes.EV_ABS, ecodes.ABS_Y, 0),
            ev(ecodes.EV_KEY, ecodes.BTN_EAST, 1),
        ],
    )
    assert not logic.command().active
    logic.feed(syn())
    assert logic.needs_resync
    feed(logic, axis(ecodes.ABS_Y, 0))
    assert logic.command().twist[0] == pytest.approx(SPEED)


# --- device seam ------------------------------------------------------------------------------


class FakeDevice:
    """An evdev device as the source sees it: read() yields pending events, raises
    BlockingIOError when none are pending and OSError(ENODEV) once unplugged."""

    def __init__(self, bus: "FakeBus") -> None:
        self.bus, self.name, self.path, self.closed = bus, bus.name, "/dev/input/event7", False

    def read(self):
        if not self.bus.plugged:
            raise OSError(errno.ENODEV, "No such device")
        if not self.bus.pending:
            raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")
        events, self.bus.pending = self.bus.pending, []
        return iter(events)

    def absinfo(self, code: int) -> AbsInfo:
        lo, hi = self.bus.ranges.get(code, (0, 255))
        return AbsInfo(
            self.bus.values.get(code, (lo + hi + 1) // 2 if code not in (ecodes.ABS_Z, ecodes.ABS_RZ) else lo),
            lo,
            hi,
            0,
            0,
            0,
        )

    def close(self) -> None:
        self.closed = True


class FakeBus:
    """What /dev/input holds: one controller that can be unplugged and plugged back."""

    def __init__(self, name: str = "Wireless Controller") -> None:
        self.name, self.plugged, self.pending, self.opens = name, True, [], 0
        self.ranges: dict[int, tuple[int, int]] = {}
        self.values: dict[int, int] = {}

    def opener(self) -> FakeDevice | None:
        self.opens += 1
        return FakeDevice(self) if self.plugged else None


MS = 1_000_000


def test_source_reads_absinfo_ranges_from_the_device():
    bus = FakeBus()
    bus.ranges = {c: (-32768, 32767) for c in (ecodes.ABS_X, ecodes.ABS_Y, ecodes.ABS_RY)}
    src = GamepadSource(DS4, bus.opener)
    assert not src.poll(0).active  # centred at 0 on this device
    bus.pending = axis(ecodes.ABS_Y, -32768)
    assert src.poll(20 * MS).twist[0] == pytest.approx(SPEED)
    bus.pending = axis(ecodes.ABS_Y, -16384)
    assert src.poll(40 * MS).twist[0] == pytest.approx(SPEED * expected(16384 / 32768))


def test_source_resyncs_axis_values_from_the_device_after_syn_dropped():
    bus = FakeBus()
    src = GamepadSource(DS4, bus.opener)
    src.poll(0)
    bus.values[ecodes.ABS_Y] = 0  # the stick went full up while the kernel buffer overflowed
    bus.pending = [ev(ecodes.EV_SYN, ecodes.SYN_DROPPED, 0), ev(ecodes.EV_ABS, ecodes.ABS_Y, 200), syn()]
    assert src.poll(20 * MS).twist[0] == pytest.approx(SPEED)


def test_disconnect_publishes_inactive_logs_once_and_reconnects_when_the_device_returns(caplog):
    caplog.set_level(logging.INFO, logger="sc.input.gamepad")
    bus = FakeBus()
    src = GamepadSource(DS4, bus.opener, reconnect_s=0.5)
    bus.pending = axis(ecodes.ABS_Y, 0) + press(ecodes.BTN_SOUTH)  # stick held, angular mode
    cmd = src.poll(0)
    assert cmd.active and cmd.mode == "angular" and cmd.twist[3] == pytest.approx(ANG)
    assert src.poll(20 * MS).active  # held stick: still active

    bus.plugged = False
    t = 40 * MS
    lost = [src.poll(t + k * 20 * MS) for k in range(100)]  # 2 s unplugged
    assert all(not c.active and c.twist == (0.0,) * 6 and c.gripper == "none" for c in lost)
    assert not src.connected and src.disconnects == 1
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "lost" in warnings[0].getMessage()
    assert bus.opens - 1 == 3  # looked for it every 0.5 s (at 0.54, 1.04, 1.54 s), not every tick

    bus.plugged = True
    t += 100 * 20 * MS
    back = [src.poll(t + k * 20 * MS) for k in range(30)]
    assert src.connected and bus.opens <= 7
    assert not any(c.active for c in back)  # it returns at rest: no stale stick value
    assert back[-1].mode == "angular" and back[-1].mode_switches == 1  # the operator's mode survives
    bus.pending = axis(ecodes.ABS_RZ, 255)
    assert src.poll(t + 30 * 20 * MS).twist[5] == pytest.approx(ANG)
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
    src.close()


def test_missing_device_at_start_is_inactive_and_logged_once(caplog):
    caplog.set_level(logging.INFO, logger="sc.input.gamepad")
    bus = FakeBus()
    bus.plugged = False
    src = GamepadSource(DS4, bus.opener, reconnect_s=0.1)
    assert not any(src.poll(k * 20 * MS).active for k in range(50))
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
    bus.plugged = True
    bus.pending = axis(ecodes.ABS_X, 0)
    src.poll(50 * 20 * MS + 200 * MS)  # connects (the press before connecting is not trusted)
    bus.pending = axis(ecodes.ABS_X, 0)
    assert src.poll(52 * 20 * MS + 200 * MS).twist[1] == pytest.approx(SPEED)


def test_auto_mapping_picks_the_dualsense_layout_by_device_name():
    bus = FakeBus("Sony Interactive Entertainment DualSense Wireless Controller")
    src = GamepadSource(DS4, bus.opener, auto_mapping=True)
    src.poll(0)
    assert src.logic.mapping.name == "dualsense"


# --- mapping files --------------------------------------------------------------------------


def test_builtin_mappings_load_and_name_their_devices():
    for name in BUILTIN:
        m = load_mapping(name)
        assert m.name == name and m.device_names and len(m.axes) == 5
    assert "DualSense Wireless Controller" in load_mapping("dualsense").device_names


GOOD = """
name = "x"
[[axes]]
code = "ABS_Y"
position = "-x"
angular = "-roll"
"""


@pytest.mark.parametrize(
    "edit,field",
    [
        (("deadzone", "deadzone = 0.95\n"), "$.deadzone"),
        (("speed", "linear_speed = 0\n"), "$.linear_speed"),
        (("button", 'mode_button = "ABS_X"\n'), "$.mode_button"),
        (("same", 'gripper_button = "BTN_SOUTH"\n'), "$.gripper_button"),
        (("axis", None), "$.axes[0].position"),
    ],
)
def test_bad_mappings_raise_naming_the_field(edit, field):
    text = edit[1] + GOOD if edit[1] else GOOD.replace('"-x"', '"-roll"')
    with pytest.raises(MappingError, match=field.replace("$", r"\$").replace("[", r"\[").replace("]", r"\]")):
        parse_mapping(text)


def test_unknown_mapping_file_names_the_builtins(tmp_path):
    with pytest.raises(MappingError, match="dualshock4"):
        load_mapping(tmp_path / "nope.toml")
