"""The pad read by a web page (services/input/browser.py): fed the same presses as the evdev
source, it gives the same UserCommand stream; a silent page is no input; a button held when the
page (re)connects is not a press; out-of-range snapshots do not decode."""

from __future__ import annotations

import random
import time

import msgspec
import pytest
from evdev import ecodes

from common.messages import PadState
from services.input.browser import STANDARD_AXES, STANDARD_BUTTONS, STANDARD_TRIGGERS, BrowserPadSource
from services.input.gamepad import GamepadSource
from services.input.mapping import load_mapping
from tests.test_input_gamepad import FakeBus, ev, syn

DS4 = load_mapping("dualshock4")
MS = 1_000_000
REST_PAD = PadState(axes=[0.0] * 4, buttons=[0.0] * 17)
CODES = {name: index for index, name in (*STANDARD_AXES.items(), *STANDARD_TRIGGERS.items())}


def snapshot(raw: dict[int, int], held: set[int]) -> PadState:
    """What Chrome reports of a DualShock 4 whose evdev axes read ``raw`` with ``held`` pressed:
    axes 2 (raw - min) / (max - min) - 1, triggers (raw - min) / (max - min) as button values."""
    axes, buttons = [0.0] * 4, [0.0] * 17
    for code, value in raw.items():
        index = CODES[ecodes.ABS[code]]
        if index in STANDARD_TRIGGERS:
            buttons[index] = value / 255
        else:
            axes[index] = 2 * value / 255 - 1
    for index, name in STANDARD_BUTTONS.items():
        buttons[index] = 1.0 if ecodes.ecodes[name] in held else buttons[index]
    return PadState(axes=axes, buttons=buttons)


def _fields(cmd) -> tuple:
    return cmd.twist, cmd.mode, cmd.gripper, cmd.active, cmd.mode_switches


def test_the_same_presses_give_the_same_commands_as_the_evdev_source():
    rng = random.Random(7)
    bus = FakeBus()
    evdev_source, browser = GamepadSource(DS4, bus.opener), BrowserPadSource(DS4)
    raw = {
        ecodes.ABS_X: 128,
        ecodes.ABS_Y: 128,
        ecodes.ABS_RX: 128,
        ecodes.ABS_RY: 128,
        ecodes.ABS_Z: 0,
        ecodes.ABS_RZ: 0,
    }
    held: set[int] = set()
    browser.offer(snapshot(raw, held), 0)
    assert _fields(evdev_source.poll(0)) == _fields(browser.poll(0))
    toggles = 0
    for tick in range(1, 400):
        now, events, snaps = tick * 20 * MS, [], []
        for _ in range(rng.randint(0, 3)):
            if rng.random() < 0.7:  # an axis moves: anywhere, the ends and rest included
                code = rng.choice(list(raw))
                raw[code] = rng.choice([0, 255, 128, rng.randint(0, 255)])
                events += [ev(ecodes.EV_ABS, code, raw[code]), syn()]
            else:  # a button goes down or up (mode, gripper, or one the mapping ignores)
                code = rng.choice([ecodes.BTN_SOUTH, ecodes.BTN_EAST, ecodes.BTN_NORTH])
                held ^= {code}
                events += [ev(ecodes.EV_KEY, code, int(code in held)), syn()]
                toggles += code in held and code != ecodes.BTN_NORTH
            snaps.append(snapshot(raw, held))
        bus.pending = events
        for snap in snaps or [snapshot(raw, held)]:  # the page sends every frame, changed or not
            browser.offer(snap, now)
        assert _fields(browser.poll(now)) == _fields(evdev_source.poll(now)), tick
    assert toggles > 20  # the script pressed both toggles many times (modes and gripper changed)


def test_a_press_and_release_between_two_ticks_toggles_once():
    browser = BrowserPadSource(DS4)
    rest = PadState(axes=[0.0] * 4, buttons=[0.0] * 17)
    down = PadState(axes=[0.0] * 4, buttons=[1.0] + [0.0] * 16)
    browser.offer(rest, 0)
    assert browser.poll(0).mode == "position"
    browser.offer(down, 10 * MS)
    browser.offer(rest, 15 * MS)
    cmd = browser.poll(20 * MS)
    assert cmd.mode == "angular" and cmd.mode_switches == 1


def test_a_silent_page_is_no_input_and_a_held_button_is_no_press_when_it_speaks_again():
    browser = BrowserPadSource(DS4, stale_s=0.25)
    assert not browser.poll(0).active  # nothing sent yet
    full_up = PadState(axes=[0.0, -1.0, 0.0, 0.0], buttons=[0.0] * 17)
    browser.offer(full_up, 0)
    assert browser.poll(0).twist[0] == pytest.approx(DS4.linear_speed)
    assert browser.poll(250 * MS).twist[0] == pytest.approx(DS4.linear_speed)  # 0.25 s: not yet silent
    quiet = browser.poll(251 * MS)
    assert not quiet.active and not any(quiet.twist)  # silent past 0.25 s: the stick is not held
    held = PadState(axes=[0.0, -1.0, 0.0, 0.0], buttons=[1.0, 1.0] + [0.0] * 15)  # Cross and Circle down
    browser.offer(held, 300 * MS)
    back = browser.poll(300 * MS)
    assert back.twist[0] == pytest.approx(DS4.linear_speed)
    assert back.mode == "position" and back.gripper == "none" and back.mode_switches == 0


@pytest.mark.parametrize(
    "bad",
    [
        {"axes": [0.0, 1.5, 0.0, 0.0], "buttons": [0.0] * 17},
        {"axes": [0.0] * 3, "buttons": [0.0] * 17},
        {"axes": [0.0] * 4, "buttons": [0.0] * 16 + [-0.1]},
        {"axes": [float("nan")] + [0.0] * 3, "buttons": [0.0] * 17},
    ],
    ids=["axis out of range", "three axes", "negative button", "nan axis"],
)
def test_a_snapshot_out_of_range_does_not_decode(bad):
    with pytest.raises(msgspec.ValidationError):
        msgspec.msgpack.decode(msgspec.msgpack.encode(bad), type=PadState)


def test_the_input_service_drives_from_the_bridges_pad_states_and_not_a_strangers(make_node, rig, endpoint):
    """``python -m services.input --source browser``: the viz bridge's PadStates (full up on the
    left stick) become UserCommands at full +x speed; a stranger's session publishing the same
    key with the stick full down changes nothing; when the bridge falls silent, no input."""
    import threading

    from common.keys import Topic
    from tests.conftest import spawned, wait_for

    watcher = make_node("watcher")
    got: list = []
    watcher.subscribe(Topic.USER_COMMAND, got.append)
    alive = watcher.watch_alive()
    bridge, stranger = make_node("viz_bridge"), make_node("stranger")
    up = PadState(axes=[0.0, -1.0, 0.0, 0.0], buttons=[0.0] * 17, page="participant")
    down = PadState(axes=[0.0, 1.0, 0.0, 0.0], buttons=[0.0] * 17, page="participant")
    stop = threading.Event()

    def send(node, state) -> None:
        pub = node.publisher(Topic.PAD_STATE)
        while not stop.wait(0.02):  # a page's frames
            pub.put(state)

    with spawned(
        "services.input",
        "--source",
        "browser",
        "--rig",
        rig,
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--log-level",
        "WARNING",
    ) as proc:
        assert wait_for(lambda: "input" in alive or proc.poll() is not None, timeout=20.0)
        senders = [
            threading.Thread(target=send, args=(bridge, up), daemon=True),
            threading.Thread(target=send, args=(stranger, down), daemon=True),
        ]
        for t in senders:
            t.start()
        try:
            assert wait_for(lambda: sum(c.active for c in got) >= 20, timeout=20.0), proc.stderr.read1().decode()
        finally:
            stop.set()
            for t in senders:
                t.join()
        driven = [c for c in got if c.active]
        assert all(c.source == "browser" and c.twist[0] == pytest.approx(DS4.linear_speed) for c in driven)
        n = len(got)
        assert wait_for(lambda: len(got) > n + 25, timeout=10.0)  # 0.5 s more at 50 Hz: silent past 0.25 s
        assert not got[-1].active and not any(got[-1].twist)


def test_each_snapshot_is_published_as_it_arrives_and_the_timer_fills_the_silence(make_node):
    """``publish_on_arrival``: with a timer far too slow to be the cause (0.1 Hz), each offered
    snapshot gives exactly one command reflecting it; a snapshot with nothing new still gives its
    command (the commands stay as evenly spaced as the page's frames); without snapshots the
    timer publishes at its rate (here 50 Hz), the page gone quiet as no input."""
    import threading

    from services.input.node import publish_on_arrival
    from tests.conftest import wait_for

    node = make_node("input")
    up = PadState(axes=[0.0, -1.0, 0.0, 0.0], buttons=[0.0] * 17)
    for rate, snapshots in ((0.1, [REST_PAD, up, up, REST_PAD, up]), (50.0, [])):
        pad, sent, stop = BrowserPadSource(DS4, stale_s=0.25), [], threading.Event()
        thread = threading.Thread(target=publish_on_arrival, args=(node, pad, rate, stop, sent.append), daemon=True)
        thread.start()
        try:
            assert wait_for(lambda: len(sent) == 1)  # the loop's first tick, before any snapshot
            assert not sent[0].active
            for k, snap in enumerate(snapshots, start=2):
                pad.offer(snap, time.monotonic_ns())
                assert wait_for(lambda: len(sent) >= k), (rate, k, len(sent))
                assert len(sent) == k and sent[-1].twist[0] == pytest.approx(DS4.linear_speed if snap is up else 0.0)
            if not snapshots:  # the timer alone: a steady stream of inactive commands
                assert wait_for(lambda: len(sent) >= 10, timeout=5.0)
                assert not any(c.active for c in sent)
        finally:
            stop.set()
            thread.join(5.0)
        assert not thread.is_alive()
