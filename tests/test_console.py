"""The experimenter's console (/experimenter on the viz bridge) on a real bridge: in-process zenoh
nodes, the bridge's HTTPS server, Debian's chromium through Playwright, aiohttp as a raw client.

- without the token, or with a wrong one: 401 on the page, its files, its JSON and its socket;
  the token is kept in the state directory (0600) and the same after a restart; the bridge
  process prints the console's URL, which opens;
- the study's SessionStatus shows on the page, a stranger's does not; Pause and Redo (with a
  reason) publish the matching ExperimenterAction; the health table lists a service that
  publishes stats, and the rig faults show newest first;
- malformed presses are refused, counted, and never published;
- Re-register the headset reaches a connected headset page (its registration opens).
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import stat

import aiohttp
import pytest

from common.context import RigFault, fault_key
from common.keys import Topic
from common.service import Publisher
from services.viz_bridge.console_token import TOKEN_FILE
from tests.conftest import spawned, wait_for
from tests.test_viz_web import CHROMIUM, chromium_trusting, open_page
from tests.web_bridge import get, get_json, publish_until, running_bridge, session_pub, status, tls

pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="no Debian chromium (/usr/bin/chromium)")


@pytest.fixture
def bridge(make_node, tmp_path):
    with running_bridge(make_node, tmp_path / "state") as b:
        yield b


@pytest.fixture
def study(make_node, bridge):
    """The study runner's stand-in: a node named study (registered, so only it speaks for the study),
    its SessionStatus publisher and the ExperimenterActions it hears."""
    node = make_node("study")
    actions: list = []
    node.subscribe(Topic.EXPERIMENTER, actions.append)
    assert bridge.web.console.publisher.wait_matched(10.0)  # the bridge's presses reach it from the first
    return node, session_pub(node), actions


def ws_exchange(
    web, query: str, sends: list[str], cookie: str | None = None, origin: str | None = None
) -> tuple[int | None, list[dict]]:
    """Open /experimenter/ws (``query``: e.g. ``?token=...``), send ``sends`` one by one, each
    followed by the bridge's reply to it; the handshake's HTTP status when it is refused."""

    async def run() -> tuple[int | None, list[dict]]:
        headers = {"Cookie": cookie} if cookie else {}
        if origin:
            headers["Origin"] = origin
        async with aiohttp.ClientSession() as http:
            try:
                ws = await http.ws_connect(
                    f"wss://127.0.0.1:{web.port}/experimenter/ws{query}", ssl=tls(web), headers=headers
                )
            except aiohttp.WSServerHandshakeError as err:
                return err.status, []
            replies = []
            async with ws:
                for text in sends:
                    await ws.send_str(text)
                    while True:  # the pushed views come between: skip to the reply
                        msg = json.loads((await ws.receive(timeout=10)).data)
                        if msg["type"] != "console":
                            replies.append(msg)
                            break
                if not sends:
                    replies.append(json.loads((await ws.receive(timeout=10)).data))
            return None, replies

    return asyncio.run(run())


def test_the_console_wants_its_token_everywhere_and_keeps_it(bridge, tmp_path):
    web = bridge.web
    token = web.console.token
    path = tmp_path / "state" / TOKEN_FILE
    assert path.read_text().strip() == token and len(token) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    wrong = token[:-1] + ("A" if token[-1] != "A" else "B")
    for route in ("experimenter", "experimenter/state", "experimenter/console.js"):
        for query in ("", f"?token={wrong}", "?token="):
            code, body, _ = get(web, route + query)
            assert code == 401, (route, query, code)
            assert b"token" in body
    assert ws_exchange(web, "", [])[0] == 401
    assert ws_exchange(web, f"?token={wrong}", [])[0] == 401
    assert ws_exchange(web, "", [], cookie=f"sc_console={wrong}")[0] == 401
    # with it: the page sets the cookie its files and socket then carry
    code, body, headers = get(web, f"experimenter?token={token}")
    assert code == 200 and b"Experimenter console" in body
    assert f"sc_console={token}" in headers["Set-Cookie"] and "HttpOnly" in headers["Set-Cookie"]
    assert get(web, f"experimenter/console.js?token={token}")[0] == 200
    assert get_json(web, f"experimenter/state?token={token}")["type"] == "console"
    code, replies = ws_exchange(web, "", [], cookie=f"sc_console={token}")
    assert code is None and replies[0]["type"] == "console"
    # the token is not enough from another site's page
    assert ws_exchange(web, f"?token={token}", [], origin="https://elsewhere.example")[0] == 403
    # the page's HTML is not reachable through the public file route either
    assert get(web, "console.html")[0] == 404
    # a second bridge on the same state directory (a restart) has the same token
    from services.viz_bridge.web_view import WebView

    again = WebView("127.0.0.1", 0, tmp_path / "state", on_anchor=lambda pose: None)
    try:
        assert again.console.token == token
    finally:
        again.close()


def test_malformed_presses_are_refused_counted_and_never_published(bridge, study):
    node, _, actions = study
    web = bridge.web
    sends = [
        "not json",
        '{"type": "action", "action": "explode"}',
        '{"type": "action", "action": "redo_trial"}',
        '{"type": "action", "action": "skip_object", "reason": "   "}',
        '{"type": "shout"}',
        '{"type": "action", "action": "pause", "reason": "' + "x" * 1001 + '"}',
        '{"type": "action", "action": "resume"}',
    ]
    code, replies = ws_exchange(web, f"?token={web.console.token}", sends)
    assert code is None
    assert [r["type"] for r in replies] == ["refused"] * 6 + ["sent"], replies
    assert "reason" in replies[2]["error"] and "reason" in replies[3]["error"]
    assert web.console.rejected_messages == 6
    assert bridge.node.counters["rejected_console_press"] == 6  # in the bridge's stats: rig health shows them
    assert wait_for(lambda: len(actions) >= 1, timeout=5.0)
    assert [a.action for a in actions] == ["resume"] and actions[0].action_id == replies[-1]["action_id"]


def test_a_strangers_session_status_is_not_shown(bridge, study, make_node):
    node, pub, _ = study
    stranger = make_node("intruder")
    fake = session_pub(stranger)
    assert publish_until(fake, status(participant="X99"), lambda: bridge.node.counters["foreign_session"] > 0)
    view = get_json(bridge.web, f"experimenter/state?token={bridge.web.console.token}")
    assert view["session"] is None and bridge.web.session.received == 0
    assert publish_until(pub, status(participant="P07"), lambda: bridge.web.session.received > 0)
    before = bridge.node.counters["foreign_session"]
    assert publish_until(fake, status(participant="X99"), lambda: bridge.node.counters["foreign_session"] > before)
    assert (
        get_json(bridge.web, f"experimenter/state?token={bridge.web.console.token}")["session"]["participant"] == "P07"
    )
    assert get_json(bridge.web, "session")["phase"] == "trial"


def text_of(page, selector: str) -> str:
    return page.inner_text(selector).strip()


def test_the_console_shows_the_session_and_its_presses_reach_the_runner(bridge, study, make_node):
    node, pub, actions = study
    web = bridge.web
    make_node("arbiter")  # a service that publishes its stats (about once a second)
    faults = Publisher(node.session, fault_key(node.rig), block=True)
    running = status(
        participant="P07",
        condition="goal+trajectory",
        phase="trial",
        round=2,
        alpha=0.75,
        object="C",
        attempt=1,
        elapsed_s=12.3,
        trials_done=5,
        trials_total=16,
    )
    assert publish_until(pub, running, lambda: web.session.received > 0)
    assert faults.wait_matched(10.0)  # each fault is published once, as the orchestrator does
    for n, service in enumerate(("robot_sim", "inference")):  # the newest is listed first
        faults.put(RigFault(trial_ids=[n + 1], round=1, object="A", service=service, reason=f"gone {n}"))
    assert wait_for(lambda: len(web.console.view()["faults"]) == 2, timeout=10.0)
    with chromium_trusting(web.creds.cert) as browser:
        context = browser.new_context(viewport={"width": 1280, "height": 900})
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(web.console_url)
        page.wait_for_function("() => document.getElementById('participant').textContent === 'P07'", timeout=20_000)
        assert text_of(page, "#condition") == "goal+trajectory"
        assert text_of(page, "#phase") == "trial"
        assert text_of(page, "#round") == "2" and text_of(page, "#alpha") == "0.75"
        assert text_of(page, "#object") == "C" and text_of(page, "#attempt") == "1"
        assert text_of(page, "#elapsed") == "12.3 s" and text_of(page, "#trials") == "5 / 16"
        # the controls follow the phase: a trial runs, so pause, redo and skip; no round to start
        page.wait_for_function("() => !document.querySelector('[data-action=pause]').disabled", timeout=10_000)
        assert page.is_disabled("[data-action=start_round]") and page.is_disabled("[data-action=resume]")
        assert page.is_disabled("[data-action=redo_trial]")  # no reason typed yet
        # the health table: the arbiter is alive and reports its traffic
        page.wait_for_selector("#health tr[data-service=arbiter]", timeout=10_000)
        # its row appears with its token; its figures with its first stats, about a second later
        page.wait_for_function(
            "() => /^\\d+$/.test(document.querySelectorAll('#health tr[data-service=arbiter] td')[2].textContent)",
            timeout=10_000,
        )
        cells = page.eval_on_selector_all("#health tr[data-service=arbiter] td", "tds => tds.map(t => t.textContent)")
        assert cells[1] == "yes" and re.fullmatch(r"\d+", cells[2]), cells
        assert page.eval_on_selector_all("#health th", "ths => ths.map(t => t.textContent)")[:3] == [
            "service",
            "alive",
            "in/s",
        ]
        faults_shown = page.eval_on_selector_all("#faults li", "lis => lis.map(l => l.textContent)")
        assert len(faults_shown) == 2, faults_shown
        assert "inference" in faults_shown[0] and "gone 1" in faults_shown[0] and "robot_sim" in faults_shown[1]

        page.click("[data-action=pause]")
        assert wait_for(lambda: len(actions) >= 1, timeout=10.0)
        assert actions[0].action == "pause" and actions[0].reason == ""
        page.fill("#reason", "the participant sneezed")
        page.click("[data-action=redo_trial]")
        assert wait_for(lambda: len(actions) >= 2, timeout=10.0)
        assert actions[1].action == "redo_trial" and actions[1].reason == "the participant sneezed"
        assert actions[0].action_id != actions[1].action_id
        assert len(actions) == 2  # one press, one message
        # the runner reports the press taken; and a new phase re-enables other controls
        pub.put(status(phase="waiting", waiting_for="start_round", object="", last_action=actions[1].action_id))
        page.wait_for_function(
            "() => document.getElementById('reply').textContent.includes('runner took it')", timeout=10_000
        )
        page.wait_for_function("() => !document.querySelector('[data-action=start_round]').disabled", timeout=10_000)
        assert page.is_disabled("[data-action=pause]")
        assert text_of(page, "#phase") == "waiting (waiting for start round)"
        assert errors == []
        context.close()


def test_reregister_reaches_a_connected_headset(bridge, study):
    _, _, actions = study
    web = bridge.web
    with chromium_trusting(web.creds.cert) as browser:
        context, headset, errors = open_page(browser, web.url)
        assert headset.evaluate("() => window.__rig.registration().active") is False
        console = context.new_page()
        console.goto(web.console_url)
        console.wait_for_function(
            "() => !document.querySelector('[data-action=reregister_headset]').disabled", timeout=20_000
        )
        console.click("[data-action=reregister_headset]")
        headset.wait_for_function("() => window.__rig.registration().active", timeout=10_000)
        assert wait_for(lambda: [a.action for a in actions] == ["reregister_headset"], timeout=10.0)
        # the console's own live view (an iframe of the client) is not a headset: it does not register
        frame = next(f for f in console.frames if "view=console" in f.url)
        frame.wait_for_function("() => window.__rig && window.__rig.ready()", timeout=20_000)
        assert frame.evaluate("() => window.__rig.registration().active") is False
        assert errors == []
        context.close()


def test_the_bridge_prints_the_console_url_and_keeps_it_across_restarts(tmp_path, rig):
    urls = []
    for _ in range(2):
        with spawned(
            "services.viz_bridge",
            "--rig",
            rig,
            "--listen",
            "tcp/127.0.0.1:0",
            "--foxglove-port",
            "-1",
            "--https-port",
            "0",
            "--state-dir",
            str(tmp_path),
        ) as proc:
            for line in proc.stdout:
                found = re.match(
                    rb"viz_bridge: experimenter console (https://\S+/experimenter\?token=\S+)$", line.strip()
                )
                if found:
                    urls.append(found.group(1).decode())
                    break
            assert len(urls) == _ + 1, proc.stderr.read().decode()[-2000:]
            import ssl
            import urllib.request

            ctx = ssl.create_default_context(cafile=str(tmp_path / "tls" / "ca.crt"))
            with urllib.request.urlopen(urls[-1], context=ctx, timeout=10) as r:
                assert r.status == 200
            proc.terminate()
            proc.wait(timeout=20)
    token = (tmp_path / TOKEN_FILE).read_text().strip()
    assert urls[0].split("token=")[1] == urls[1].split("token=")[1] == token
