"""The page's keyboard (services/viz_bridge/web/keys.js) means what the terminal keyboard
(services/input/keyboard.py) means: each key's snapshot, through input --source browser's logic
(BrowserPadSource, the default dualshock4 mapping), gives the command KeyboardLogic gives for
that key, plain and shifted, in both modes; m and space toggle mode and gripper alike. The
table is read from keys.js itself (node imports the module)."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess

import pytest

from common.messages import PadState
from services.input.browser import BrowserPadSource
from services.input.keyboard import ARROWS, KEYS, KeyboardConfig, KeyboardLogic
from services.input.mapping import load_mapping
from tests.conftest import ROOT

KEYS_JS = ROOT / "services" / "viz_bridge" / "web" / "keys.js"
DS4 = load_mapping("dualshock4")
MS = 1_000_000
REST = PadState(axes=[0.0] * 4, buttons=[0.0] * 17)
#: keyboard.py's ANSI arrow finals -> the DOM's KeyboardEvent.key.
DOM_ARROWS = {"A": "ArrowUp", "B": "ArrowDown", "C": "ArrowRight", "D": "ArrowLeft"}


def keys_js(cases: list[tuple[list[str], bool]]) -> dict:
    """keys.js's constants, and snapshotFor(letters, slow) for each case, computed by node."""
    if shutil.which("node") is None:
        pytest.skip("node is not installed: keys.js is read by importing it in Node.js")
    # As a data: URL, so node takes it for the ES module it is (the repository's package.json
    # declares no "type": "module").
    source = "data:text/javascript;base64," + base64.b64encode(KEYS_JS.read_bytes()).decode()
    script = (
        f"import * as k from {json.dumps(source)};"
        f"const cases = {json.dumps(cases)};"
        "console.log(JSON.stringify({axes: k.KEY_AXES, buttons: k.KEY_BUTTONS, arrows: k.ARROWS,"
        " slow: k.SLOW_FRACTION, deadzone: k.DEADZONE, snaps: cases.map(([l, s]) => k.snapshotFor(l, s))}));"
    )
    out = subprocess.run(["node", "--input-type=module", "-e", script], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def pad(snap: dict) -> PadState:
    return PadState(axes=snap["axes"], buttons=snap["buttons"])


def test_the_table_has_keyboard_py_s_keys_and_constants():
    js = keys_js([])
    assert set(js["axes"]) == set(KEYS)
    assert set(js["buttons"]) == {"m", " "}
    assert js["arrows"] == {DOM_ARROWS[final]: letter for final, letter in ARROWS.items()}
    assert js["slow"] == KeyboardConfig().slow_fraction
    assert js["deadzone"] == DS4.deadzone  # the slow value is placed against the default mapping's deadzone


@pytest.mark.parametrize("mode", ["position", "angular"])
def test_each_key_gives_the_terminal_keyboard_s_command(mode):
    letters = sorted(KEYS)
    js = keys_js([([k], slow) for k in letters for slow in (False, True)] + [(["m"], False)])
    snaps = iter(js["snaps"])
    m_down = pad(js["snaps"][-1])
    for letter in letters:
        for slow in (False, True):
            snap = pad(next(snaps))
            terminal, page = KeyboardLogic(), BrowserPadSource(DS4)
            page.offer(REST, 0)
            if mode == "angular":
                terminal.feed(b"m", 0)
                page.offer(m_down, 1 * MS)
                page.offer(REST, 2 * MS)
            terminal.feed((letter.upper() if slow else letter).encode(), 3 * MS)
            page.offer(snap, 3 * MS)
            want, got = terminal.command(4 * MS), page.poll(4 * MS)
            assert (got.mode, got.active) == (want.mode, want.active) == (mode, True), (letter, slow)
            # A stick reports 0..255: the slow value lands within one step of 128 on the fraction.
            tol = 1e-9 if not slow else max(DS4.linear_speed, DS4.angular_speed) / 128
            assert got.twist == pytest.approx(want.twist, abs=tol), (letter, slow, mode)
            assert sum(1 for v in got.twist if v) == 1  # one twist axis, the key's


def test_m_and_space_toggle_mode_and_gripper_as_in_the_terminal():
    js = keys_js([(["m"], False), ([" "], False)])
    m_down, space_down = pad(js["snaps"][0]), pad(js["snaps"][1])
    terminal, page = KeyboardLogic(), BrowserPadSource(DS4)
    page.offer(REST, 0)
    page.poll(0)
    t = 1
    for key, down in ((b"m", m_down), (b" ", space_down), (b" ", space_down), (b"m", m_down)):
        terminal.feed(key, t * MS)
        page.offer(down, t * MS)
        page.offer(REST, t * MS + MS // 2)
        want, got = terminal.command(t * MS + MS), page.poll(t * MS + MS)
        assert (got.mode, got.gripper, got.mode_switches) == (want.mode, want.gripper, want.mode_switches), key
        t += 2
    assert terminal.modal.mode_switches == 2 and terminal.modal.gripper_closed is False


def test_the_last_pressed_of_an_axis_two_keys_wins():
    js = keys_js([(["w", "s"], False), (["s", "w"], False), (["w", "a", "r"], True)])
    assert js["snaps"][0]["axes"] == [0, 1, 0, 0]  # s (stick down, -x) pressed after w
    assert js["snaps"][1]["axes"] == [0, -1, 0, 0]
    slow = js["snaps"][2]["axes"]
    assert slow[0] == slow[1] == slow[3] < 0 and slow[2] == 0 and not any(js["snaps"][2]["buttons"])
