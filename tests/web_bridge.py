"""A viz bridge as the rig runs it, in process, for the console and tutorial tests: a VizNode over
an in-process zenoh node with a WebView on a free loopback port, the study's session feed and the
experimenter's console wired as services/viz_bridge/__main__.py wires them, its run loop in a
thread; and the small clients those tests share (HTTPS with the bridge's own CA, its WebSocket)."""

from __future__ import annotations

import json
import ssl
import threading
import urllib.error
import urllib.request
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Iterator

from common.keys import Topic
from common.messages import SessionStatus
from common.scene import load_scene
from services.viz_bridge.holograms import IntentHolograms
from services.viz_bridge.node import VizNode
from services.viz_bridge.web_view import WebView
from tests.conftest import wait_for

SCENE = load_scene()


@contextmanager
def running_bridge(make_node, state_dir: Path) -> Iterator[SimpleNamespace]:
    """The bridge (``.viz``, ``.web``, ``.node``); closed, its thread joined, on exit."""
    holder: dict[str, VizNode] = {}
    web = WebView("127.0.0.1", 0, state_dir, on_anchor=lambda pose: holder["viz"].set_anchor(pose))
    try:
        node = make_node("viz_bridge", announce=False)
        viz = VizNode(
            node,
            IntentHolograms(SCENE),
            viewers=[web],
            anchor_file=state_dir / "anchor.json",
            survey=web.survey,
            session=web.session,
            console=web.console,
        )
    except BaseException:
        web.close()
        raise
    holder["viz"] = viz
    stop = threading.Event()
    thread = threading.Thread(target=viz.run, args=(stop,), daemon=True)
    thread.start()
    try:
        yield SimpleNamespace(viz=viz, web=web, node=node)
    finally:
        stop.set()
        thread.join(5.0)
        web.close()
    assert not thread.is_alive()


def status(**fields) -> SessionStatus:
    """A SessionStatus with plausible defaults (a trial of round 1 running)."""
    base = dict(
        participant="P07",
        condition="goal",
        phase="trial",
        round=1,
        alpha=0.5,
        object="B",
        attempt=0,
        elapsed_s=3.2,
        trials_done=2,
        trials_total=16,
        pad="dualshock4",
    )
    return SessionStatus(**{**base, **fields})  # type: ignore[arg-type]


def publish_until(pub, msg, arrived, timeout: float = 10.0) -> bool:
    """Put ``msg`` until ``arrived()`` (the bridge's subscription may not be matched yet)."""
    return wait_for(lambda: (pub.put(msg), arrived())[1], timeout=timeout, every=0.1)


def tls(web: WebView) -> ssl.SSLContext:
    return ssl.create_default_context(cafile=str(web.creds.ca))


def get(web: WebView, path: str) -> tuple[int, bytes, dict]:
    """GET ``path`` over HTTPS (the bridge's CA verifies it): status, body, headers."""
    try:
        with urllib.request.urlopen(web.url + path.lstrip("/"), context=tls(web), timeout=10) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as err:
        return err.code, err.read(), dict(err.headers)


def get_json(web: WebView, path: str) -> dict:
    code, body, _ = get(web, path)
    assert code == 200, (path, code, body[:300])
    return json.loads(body)


def session_pub(node):
    return node.publisher(Topic.SESSION)
