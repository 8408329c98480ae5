"""The participant's tutorial: its data follow the input service's own mappings and keys, and a
real bridge (in-process zenoh, HTTPS, Debian's chromium) draws it for the study's pad on /tutorial,
over the headset client in the tutorial phase (a DOM overlay on the desktop, a panel in an
emulated headset), and on the survey page, which counts the practice down."""

from __future__ import annotations

import os

import pytest

from common import pad_layout
from services.input import keyboard
from services.input.mapping import BUILTIN, load_mapping
from tests.test_viz_web import CHROMIUM, chromium_trusting, open_page
from tests.web_bridge import get, get_json, publish_until, running_bridge, session_pub, status

needs_chromium = pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="no Debian chromium (/usr/bin/chromium)")


@pytest.mark.parametrize("pad", sorted(BUILTIN))
def test_the_layout_says_what_the_mapping_does(pad):
    mapping = load_mapping(pad)
    lay = pad_layout.layout(pad)
    assert lay.pad == pad
    driving = [ax for ax in mapping.axes if (ax.position, ax.angular) != ("none", "none")]
    assert len(lay.controls) == len(driving)
    for ax, control in zip(driving, lay.controls):
        words = pad_layout.AXIS_WORDS
        if ax.kind == "trigger":  # a press drives the mapped sign
            assert (control.position, control.angular) == (words[ax.position], words[ax.angular])
        else:  # a stick reads low up/left: the mapped sign is what down/right does
            assert control.position.endswith(f"/ {words[ax.position]}") and control.angular.endswith(
                f"/ {words[ax.angular]}"
            )
    # the toggles are the mapping's buttons: Cross switches the mode, Circle the gripper
    assert mapping.mode_button == "BTN_SOUTH" and lay.mode.where == "cross" and "mode" in lay.mode.action
    assert mapping.gripper_button == "BTN_EAST" and lay.gripper.where == "circle" and "gripper" in lay.gripper.action
    left_up = next(c for c in lay.controls if c.name == "Left stick up / down")
    assert left_up.position == "forward / back" and left_up.angular == "roll + / roll \u2212"


def test_the_keyboard_layout_is_the_keyboard_sources():
    lay = pad_layout.layout("")
    for plus, minus, lin, ang in pad_layout.KEYBOARD:
        axis = "xyz".index(lin)
        assert keyboard.KEYS[plus] == (axis, 1.0) and keyboard.KEYS[minus] == (axis, -1.0)
        assert ["roll", "pitch", "yaw"][axis] == ang
    assert {p for p, _, _, _ in pad_layout.KEYBOARD} | {m for _, m, _, _ in pad_layout.KEYBOARD} == set(keyboard.KEYS)
    arrows = {"\u2191": "A", "\u2193": "B", "\u2192": "C", "\u2190": "D"}  # the cursor keys' ANSI finals
    assert {letter: keyboard.ARROWS[arrows[sym]] for letter, sym in pad_layout.ARROW_KEYS.items()} == {
        letter: letter for letter in pad_layout.ARROW_KEYS
    }
    # m switches the mode and space the gripper, as the layout says
    logic = keyboard.KeyboardLogic()
    logic.feed(pad_layout.MODE_KEY.encode(), 0)
    assert logic.modal.mode == "angular"
    assert not logic.modal.gripper_closed
    logic.feed(b" ", 1)  # GRIPPER_KEY, "space"
    assert logic.command(1).gripper == "close"
    assert lay.mode.name == "M" and lay.gripper.name == "Space"
    assert [c.name for c in lay.controls][:2] == ["W / S (or \u2191 / \u2193)", "A / D (or \u2190 / \u2192)"]


def test_an_unknown_pad_has_no_layout():
    for bad in ("xbox", "../dualshock4", "DualShock4"):
        with pytest.raises(ValueError, match="no mapping file"):
            pad_layout.layout(bad)


@pytest.fixture
def bridge(make_node, tmp_path):
    with running_bridge(make_node, tmp_path / "state") as b:
        yield b


@pytest.fixture
def study(make_node, bridge):
    return session_pub(make_node("study"))


def expected_texts(pad: str) -> list[str]:
    lay = pad_layout.layout(pad)
    out = []
    for c in [*lay.controls, lay.mode, lay.gripper]:
        out.append(c.name)
        out += [f"position mode: {c.position}"] if c.position else []
        out += [f"angular mode: {c.angular}"] if c.angular else []
        out += [c.action] if c.action else []
    return out


def callouts(page, root: str) -> list[str]:
    return page.eval_on_selector_all(f"{root} svg g.callout text", "ts => ts.map(t => t.textContent)")


def test_the_layout_endpoint_answers_and_names_the_known_pads(bridge):
    assert get_json(bridge.web, "tutorial/layout?pad=dualsense")["title"] == "DualSense"
    assert get_json(bridge.web, "tutorial/layout?pad=")["pad"] == "keyboard"
    code, body, _ = get(bridge.web, "tutorial/layout?pad=nope")
    assert code == 404 and b"dualshock4" in body


@needs_chromium
def test_the_tutorial_page_draws_the_sessions_pad_and_the_keyboard(bridge, study):
    web = bridge.web
    assert publish_until(study, status(phase="tutorial", pad="dualshock4"), lambda: web.session.received > 0)
    with chromium_trusting(web.creds.cert) as browser:
        page = browser.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(web.url + "tutorial")
        page.wait_for_selector("#tutorial[data-pad=dualshock4] svg", timeout=20_000)
        shown = callouts(page, "#tutorial")
        for text in expected_texts("dualshock4"):
            assert text in shown, (text, shown)
        assert "DualShock 4" in page.text_content("#tutorial svg")
        # the runner names another pad: the page follows
        study.put(status(phase="tutorial", pad=""))
        page.wait_for_selector("#tutorial[data-pad=keyboard] svg", timeout=10_000)
        shown = callouts(page, "#tutorial")
        for text in expected_texts(""):
            assert text in shown, (text, shown)
        assert "Cross \u2715" not in shown
        page.goto(web.url + "tutorial?pad=dualsense")
        page.wait_for_selector("#tutorial[data-pad=dualsense] svg", timeout=20_000)
        assert "DualSense" in page.text_content("#tutorial svg")
        assert errors == []


@needs_chromium
def test_the_headset_shows_the_tutorial_in_the_tutorial_phase_only(bridge, study):
    web = bridge.web
    with chromium_trusting(web.creds.cert) as browser:
        context, page, errors = open_page(browser, web.url)
        assert page.evaluate("() => window.__rig.tutorial().shown") is False
        assert publish_until(
            study,
            status(phase="tutorial", pad="dualsense"),
            lambda: page.evaluate("() => window.__rig.tutorial().shown"),
        )
        tut = page.evaluate("() => window.__rig.tutorial()")
        assert tut["pad"] == "dualsense"
        for text in expected_texts("dualsense"):
            assert text in tut["text"], text
        study.put(status(phase="practice", pad="dualsense", practice_left_s=60.0))
        page.wait_for_function("() => !window.__rig.tutorial().shown", timeout=10_000)
        assert errors == []
        context.close()


@needs_chromium
def test_the_emulated_headset_shows_the_tutorial_on_a_panel(bridge, study):
    web = bridge.web
    with chromium_trusting(web.creds.cert) as browser:
        context, page, errors = open_page(browser, web.url + "?emulate=hololens")
        page.wait_for_function("() => document.getElementById('XRButton')?.textContent === 'START XR'", timeout=10_000)
        page.click("#XRButton")
        page.wait_for_function("() => window.__rig.xr.presenting()", timeout=10_000)
        assert publish_until(
            study,
            status(phase="tutorial", pad="dualshock4"),
            lambda: (p := page.evaluate("() => window.__rig.tutorial().panel")) and p["visible"],
        )
        tut = page.evaluate("() => window.__rig.tutorial()")
        assert tut["shown"] is False  # no DOM overlay in the headset: the panel
        assert tut["panel"]["scale"][0] == pytest.approx(1.0)
        study.put(status(phase="waiting", waiting_for="start_round", pad="dualshock4"))
        page.wait_for_function("() => !window.__rig.tutorial().panel.visible", timeout=10_000)
        assert errors == []
        context.close()


@needs_chromium
def test_the_survey_page_shows_the_tutorial_then_counts_the_practice_down(bridge, study):
    web = bridge.web
    assert publish_until(study, status(phase="tutorial", pad=""), lambda: web.session.received > 0)
    with chromium_trusting(web.creds.cert) as browser:
        page = browser.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(web.url + "survey")
        page.wait_for_selector("#survey-tutorial[data-pad=keyboard] svg", timeout=20_000)
        assert page.is_visible("#session-tutorial") and not page.is_visible("#waiting")
        assert "W / S (or \u2191 / \u2193)" in callouts(page, "#survey-tutorial")
        study.put(status(phase="practice", pad="", practice_left_s=94.2))
        page.wait_for_function("() => document.getElementById('practice-left').textContent === '1:35'", timeout=10_000)
        assert page.is_visible("#session-practice") and not page.is_visible("#session-tutorial")
        study.put(status(phase="waiting", waiting_for="start_round", pad=""))
        page.wait_for_function("() => document.getElementById('session-practice').hidden", timeout=10_000)
        assert page.is_visible("#waiting")
        assert errors == []
