"""Keyboard source: byte sequences through the pure key logic, and the real terminal I/O on a
pseudo-terminal."""

from __future__ import annotations

import os
import termios

import pytest

from services.input.keyboard import KeyboardConfig, KeyboardLogic, KeyboardSource

MS = 1_000_000
V, W = 0.10, 0.5


def twist_at(logic: KeyboardLogic, t_ms: float) -> tuple:
    return logic.command(int(t_ms * MS)).twist


@pytest.mark.parametrize(
    "key,index,sign",
    [
        (b"w", 0, 1),
        (b"s", 0, -1),
        (b"a", 1, 1),
        (b"d", 1, -1),
        (b"r", 2, 1),
        (b"f", 2, -1),
        (b"\x1b[A", 0, 1),
        (b"\x1b[B", 0, -1),
        (b"\x1b[D", 1, 1),
        (b"\x1b[C", 1, -1),
        (b"\x1bOA", 0, 1),
    ],
)
def test_each_key_drives_one_axis_in_position_mode(key, index, sign):
    logic = KeyboardLogic()
    logic.feed(key, 0)
    cmd = logic.command(10 * MS)
    assert cmd.active and cmd.twist[index] == pytest.approx(sign * V)
    assert sum(1 for v in cmd.twist if v) == 1


def test_m_switches_mode_and_the_same_keys_rotate():
    logic = KeyboardLogic()
    logic.feed(b"m", 0)
    switch = logic.command(0)
    assert switch.mode == "angular" and switch.mode_switches == 1 and switch.active and not any(switch.twist)
    logic.feed(b"w", 10 * MS)
    logic.feed(b"d", 10 * MS)
    logic.feed(b"r", 10 * MS)
    assert twist_at(logic, 20) == pytest.approx((0, 0, 0, W, -W, W))


def test_a_mode_switch_releases_held_keys():
    logic = KeyboardLogic()
    logic.feed(b"w", 0)
    logic.feed(b"m", 100 * MS)
    assert not any(twist_at(logic, 110))


def test_a_tap_holds_across_the_autorepeat_delay_and_repeats_keep_it_held():
    cfg = KeyboardConfig(first_hold_s=0.55, repeat_hold_s=0.12)
    logic = KeyboardLogic(cfg)
    logic.feed(b"w", 0)
    assert twist_at(logic, 540)[0] == V  # still held: autorepeat has not started yet
    assert not logic.command(560 * MS).active  # a single tap ends
    logic.feed(b"w", 1000 * MS)
    for t in range(1500, 2000, 33):  # autorepeat every 33 ms from 1.5 s
        logic.feed(b"w", t * MS)
        assert twist_at(logic, t + 20)[0] == V
    assert twist_at(logic, 1995 + 100)[0] == V
    assert not logic.command(1995 * MS + 130 * MS).active  # released: stops within repeat_hold_s


def test_opposite_key_reverses_at_once():
    logic = KeyboardLogic()
    logic.feed(b"w", 0)
    logic.feed(b"s", 100 * MS)
    assert twist_at(logic, 110)[0] == -V


def test_shifted_keys_move_slowly():
    logic = KeyboardLogic(KeyboardConfig(slow_fraction=0.3))
    logic.feed(b"W", 0)
    assert twist_at(logic, 10)[0] == pytest.approx(0.3 * V)


def test_space_toggles_the_gripper_as_single_edges():
    logic = KeyboardLogic()
    logic.feed(b" ", 0)
    assert [logic.command(0).gripper for _ in range(2)] == ["close", "none"]
    logic.feed(b" ", MS)
    assert logic.command(MS).gripper == "open"


def test_escape_sequences_split_across_reads_and_modified_keys_are_not_letters():
    logic = KeyboardLogic()
    logic.feed(b"\x1b", 0)
    logic.feed(b"[", 0)
    assert not logic.command(0).active
    logic.feed(b"A", 0)
    assert twist_at(logic, 1)[0] == V
    logic = KeyboardLogic()
    logic.feed(b"\x1b[1;5D\x1b[3~", 0)  # ctrl-left and delete: neither an arrow nor the letters D, 3
    assert not logic.command(0).active and logic.modal.mode == "position"


def test_unknown_keys_are_ignored():
    logic = KeyboardLogic()
    logic.feed(b"zqx19\t\n", 0)
    assert not logic.command(0).active


@pytest.mark.parametrize("field,value", [("first_hold_s", 0.0), ("repeat_hold_s", 9.0), ("slow_fraction", 2.0)])
def test_bad_keyboard_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        KeyboardConfig(**{field: value})


def test_keyboard_source_reads_a_real_terminal_and_restores_it():
    master, slave = os.openpty()
    try:
        before = termios.tcgetattr(slave)
        src = KeyboardSource(fd=slave)
        assert not termios.tcgetattr(slave)[3] & termios.ICANON  # cbreak: no line buffering
        assert not src.poll(0).active
        os.write(master, b"a")
        assert src.poll(10 * MS).twist[1] == pytest.approx(V)
        os.write(master, b"m\x1b[A")
        cmd = src.poll(20 * MS)
        assert cmd.mode == "angular" and cmd.twist[3] == pytest.approx(W)
        src.close()
        src.close()
        assert termios.tcgetattr(slave) == before
    finally:
        os.close(master)
        os.close(slave)


def test_keyboard_source_refuses_a_pipe():
    r, w = os.pipe()
    try:
        with pytest.raises(ValueError, match="terminal"):
            KeyboardSource(fd=r)
    finally:
        os.close(r)
        os.close(w)
