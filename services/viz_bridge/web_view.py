"""The headset and browser viewer: one HTTPS server for the reference client and its ``wss://``.

``WebView`` implements the ``Viewer`` protocol. It runs an aiohttp server over TLS in its own
thread with its own asyncio event loop, and serves:

- ``/`` (``web/index.html``), ``/client.js``, ``/style.css``: the reference client (three.js,
  ES modules and an import map, no bundler);
- ``/vendor/three/...`` and ``/vendor/iwer/...``: straight from the repository's
  ``node_modules`` (``npm ci`` of the set-up installs them), or in an installed copy from the
  package's ``vendor/``, which the wheel's build fills from them (``vendor``); a 503 page says so
  when missing;
- ``/ca.crt``: the local certificate authority to install on the headset (when the bridge
  made its own certificates);
- ``/ws``: a WebSocket sending JSON (msgspec.json) and receiving the registration;
- ``/survey`` (``web/survey.html``, ``/survey.js``, ``/survey.css``), ``/survey/current`` and
  ``/survey/answer``: the study's post-round surveys for the experimenter's screen
  (``survey_page``; its ``SurveyDesk`` is ``WebView.survey``, wired to the rig by the node);
- ``/experimenter`` (with its token), ``/experimenter/state``, ``/experimenter/ws``: the
  experimenter's console (``console_page``; its ``Console`` is ``WebView.console``);
- ``/tutorial``, ``/tutorial/layout``, ``/session``: the participant's tutorial and the session's
  phase (``tutorial_page``; the study's SessionStatus comes through ``WebView.session``).

Sent to each client, in this order on connect: ``scene`` (the Scene, the gripper's boxes, the
base's outline), ``anchor`` (the bridge's registration, if any), ``holograms`` (the current full
set, as a keyframe), ``session`` (the study's phase, pad and practice time left), ``status``,
``state``; then every hologram change in order, keyframes, the newest robot state, status,
anchor and session, and ``{"type": "register"}`` when the console asks the headset to register.
Received: ``{"type": "anchor", "pose": [[x, y, z], [qx, qy, qz, qw]]}`` -> ``on_anchor(Pose)``.

Nothing queues without bound: each client holds at most the newest robot state and status (a
slow client gets the latest, never a backlog), and at most ``MAX_PENDING`` hologram messages: a
keyframe replaces everything not yet sent before it, and a client that falls further behind has
its backlog replaced by the current full set. The Viewer calls return at once (they hand the
encoded message to the event loop). WebSocket connections whose ``Origin`` is another site are
refused (a page elsewhere must not move the registration).
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import threading
from collections import deque
from pathlib import Path
from typing import Any, Callable

import msgspec
from aiohttp import WSMsgType, web

from common.messages import Condition, Hologram, HologramScene, PadState, Pose, RobotState, Scene, SessionStatus
from common.throttle import Throttle
from services.robot_sim.body import FINGER_THICKNESS, GRIPPER_SHAPE
from services.robot_sim.model import GRIPPER_OPEN_APERTURE
from services.viz_bridge.certs import Credentials, credentials, local_addresses, ssl_server_context
from services.viz_bridge.holograms import NAMESPACES
from services.viz_bridge.console import Console
from services.viz_bridge.console_page import add_routes as add_console_routes
from services.viz_bridge.console_token import console_token
from services.viz_bridge.session_feed import SessionFeed, public_view
from services.viz_bridge.survey_page import SurveyDesk, add_routes as add_survey_routes
from services.viz_bridge.tutorial_page import add_routes as add_tutorial_routes

__all__ = ["WebView", "WEB_DIR", "NODE_MODULES", "VENDOR_DIR", "MAX_PENDING", "MAX_CLIENTS", "BASE_OUTLINE"]

log = logging.getLogger("sc.viz_bridge.web")

ROOT = Path(__file__).resolve().parents[2]
WEB_DIR = Path(__file__).resolve().parent / "web"
#: The files of node_modules the client loads, as an installed copy carries them (setup.py).
VENDOR_DIR = Path(__file__).resolve().parent / "vendor"
#: Where /vendor/ is served from: a checkout's node_modules, an installed copy's vendor/.
NODE_MODULES = ROOT / "node_modules" if (ROOT / "pyproject.toml").is_file() else VENDOR_DIR
VENDORED = ("three", "iwer")
#: Hologram messages a client may have unsent before its backlog becomes one keyframe.
MAX_PENDING = 64
MAX_CLIENTS = 32
#: Fetch's mobile base, drawn as the registration target: a round base (radius, height in m)
#: centred on base_link's origin on the floor, +x forward.
BASE_OUTLINE = {"radius": 0.28, "height": 0.37}

_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".map": "application/json",
    ".md": "text/plain; charset=utf-8",
}

Key = tuple[str, int]


class _AnchorIn(msgspec.Struct, frozen=True, tag_field="type", tag="anchor"):
    """The registration a client sends."""

    pose: Pose


class _PadIn(msgspec.Struct, frozen=True, tag_field="type", tag="pad"):
    """A snapshot of the participant's pad (the page's Gamepad API loop): ``PadState``'s fields,
    validated as PadState validates them."""

    axes: list[float]
    buttons: list[float]
    timestamp_ms: float = 0.0
    page: str = ""


class _Client:
    """One connected page: what it has not been sent yet."""

    __slots__ = ("ws", "pending", "state", "status", "anchor", "session", "register", "wake")

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.pending: deque[str] = deque()  # hologram messages, in order
        self.state: str | None = None  # the newest robot state only
        self.status: str | None = None
        self.anchor: str | None = None
        self.session: str | None = None
        self.register: str | None = None
        self.wake = asyncio.Event()

    def next(self) -> str | None:
        if self.pending:
            return self.pending.popleft()
        for slot in ("anchor", "register", "session", "status", "state"):
            msg = getattr(self, slot)
            if msg is not None:
                setattr(self, slot, None)
                return msg
        return None


def _encode(obj: Any) -> str:
    return msgspec.json.encode(obj).decode()


def _valid_pose(pose: Pose) -> Pose | None:
    """A usable registration (within 100 m, a unit quaternion up to 1e-3), normalized; else None."""
    if any(abs(v) > 100.0 for v in pose.position):
        return None
    n = math.sqrt(sum(q * q for q in pose.orientation))
    if abs(n - 1.0) > 1e-3:
        return None
    return Pose(pose.position, tuple(q / n for q in pose.orientation))  # type: ignore[arg-type]


class WebView:
    """Serves the reference client over HTTPS on ``host:port`` (0: a free port) until ``close()``.

    ``state_dir``: where the local certificate authority and server certificate live (see
    ``certs``), unless ``cert``/``key`` are given. ``on_anchor(pose)`` is called (from a worker
    thread, never the event loop) with each registration a client confirms. ``survey``: the
    survey page's desk (default a new one; ``survey_page.wire`` connects it to the rig)."""

    def __init__(
        self,
        host: str,
        port: int,
        state_dir: Path,
        on_anchor: Callable[[Pose], None],
        cert: Path | None = None,
        key: Path | None = None,
        node_modules: Path = NODE_MODULES,
        survey: SurveyDesk | None = None,
        on_pad: Callable[[PadState], object] | None = None,
        session: SessionFeed | None = None,
        console: Console | None = None,
    ) -> None:
        self.host = host
        self.survey = survey if survey is not None else SurveyDesk()
        # The study's session status (wired to the rig by the node) and the console it feeds.
        self.session = session if session is not None else SessionFeed()
        self.console = console if console is not None else Console(console_token(Path(state_dir)), self.session)
        self.console.request_registration = self.request_registration
        self.session.listen(self.on_session)
        self.on_anchor_from_client = on_anchor
        self.on_pad = on_pad
        self.received_pads = 0
        self.node_modules = Path(node_modules)
        self.creds: Credentials = credentials(Path(state_dir), host, cert, key)
        self._ssl = ssl_server_context(self.creds)
        self._port_requested = port
        self.port = 0
        self.received_anchors = 0
        self.rejected_messages = 0
        self._warn = Throttle()
        # loop-thread state
        self._clients: set[_Client] = set()
        self._scene_msg: str | None = None
        self._anchor_msg: str | None = None
        self._status_msg: str | None = None
        self._state_msg: str | None = None
        self._session_msg: str | None = None
        self._items: dict[Key, Hologram] = {}
        self._namespaces: set[str] = set(NAMESPACES)
        self._condition: Condition = "none"
        self._trial_id = 0
        self._closed = False
        self._loop = asyncio.new_event_loop()
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="viz-web", daemon=True)
        self._thread.start()
        self._started.wait(10.0)
        if self._error is not None:
            self._thread.join(2.0)
            raise self._error
        if not self.port:
            raise RuntimeError("the viz web server did not start within 10 s")

    @property
    def url(self) -> str:
        """Where to open the client: on a wildcard bind, at the machine's first LAN address
        (what a headset types), else at ``host``."""
        host = self.host
        if host in ("", "0.0.0.0", "::"):
            lan = [a for a in local_addresses() if ":" not in a and not a.startswith("127.")]
            host = lan[0] if lan else socket.gethostname()
        if ":" in host:
            host = f"[{host}]"
        return f"https://{host}:{self.port}/"

    # --- Viewer (any thread: hand over and return) ---
    def on_scene(self, scene: Scene) -> None:
        msg = _encode(
            {
                "type": "scene",
                "scene": scene,
                "base": BASE_OUTLINE,
                "gripper": {
                    "boxes": [{"name": b.name, "center": b.center, "size": b.size} for b in GRIPPER_SHAPE],
                    "finger_thickness": FINGER_THICKNESS,
                    "open_aperture": GRIPPER_OPEN_APERTURE,
                },
            }
        )
        self._call(self._set_scene, msg)

    def on_holograms(self, msg: HologramScene, keyframe: bool) -> None:
        self._call(self._holograms, msg, keyframe, _encode({"type": "holograms", "keyframe": keyframe, "scene": msg}))

    def on_robot_state(self, state: RobotState) -> None:
        self._call(self._slot, "state", _encode({"type": "state", "state": state}))

    def on_status(self, status: dict) -> None:
        self._call(self._slot, "status", _encode({"type": "status", "status": status}))

    def on_anchor(self, pose: Pose) -> None:
        self._call(self._slot, "anchor", _encode({"type": "anchor", "pose": pose}))

    def on_session(self, status: SessionStatus) -> None:
        """(Any thread.) The study's newest status: what the participant's pages need of it."""
        self._call(self._slot, "session", _encode({"type": "session", "session": public_view(status, 0.0)}))

    @property
    def console_url(self) -> str:
        """The experimenter's console, with its token (what the bridge prints at start)."""
        return f"{self.url}experimenter?token={self.console.token}"

    def request_registration(self) -> int:
        """(Loop thread.) Tell every connected headset client to open its registration; how many."""
        for c in self._clients:
            c.register = '{"type": "register"}'
            c.wake.set()
        return len(self._clients)

    def close(self) -> None:
        """Close every connection, stop the server and its thread (idempotent)."""
        if self._thread.is_alive():
            try:
                self._loop.call_soon_threadsafe(self._loop.stop)
            except RuntimeError:  # the loop is already closed
                pass
            self._thread.join(5.0)

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def _call(self, fn: Callable[..., None], *args: Any) -> None:
        if self._closed:
            return
        try:
            self._loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # closed meanwhile
            pass

    # --- loop thread: fan-out ---
    def _set_scene(self, msg: str) -> None:
        self._scene_msg = msg
        for c in self._clients:
            c.pending.clear()
            c.pending.append(msg)
            c.pending.append(self._keyframe_msg())
            c.wake.set()

    def _apply(self, scene: HologramScene) -> None:
        self._condition, self._trial_id = scene.condition, scene.trial_id
        for h in scene.items:
            self._namespaces.add(h.ns)
            if h.action == "deleteall":
                self._items = {k: v for k, v in self._items.items() if k[0] != h.ns}
            elif h.action == "delete":
                self._items.pop((h.ns, h.id), None)
            else:
                self._items[(h.ns, h.id)] = h

    def _keyframe_msg(self) -> str:
        clear = [Hologram(ns=ns, id=0, action="deleteall") for ns in sorted(self._namespaces)]
        scene = HologramScene(
            condition=self._condition, trial_id=self._trial_id, items=clear + list(self._items.values())
        )
        return _encode({"type": "holograms", "keyframe": True, "scene": scene})

    def _holograms(self, scene: HologramScene, keyframe: bool, msg: str) -> None:
        self._apply(scene)
        for c in self._clients:
            if keyframe:
                c.pending.clear()  # the keyframe says everything the backlog would
                c.pending.append(msg)
            elif len(c.pending) >= MAX_PENDING:
                c.pending.clear()
                c.pending.append(self._keyframe_msg())  # the set after this change too
            else:
                c.pending.append(msg)
            c.wake.set()

    def _slot(self, slot: str, msg: str) -> None:
        setattr(self, f"_{slot}_msg", msg)
        for c in self._clients:
            setattr(c, slot, msg)
            c.wake.set()

    # --- loop thread: the server ---
    def _run(self) -> None:
        loop = self._loop
        asyncio.set_event_loop(loop)
        runner: web.AppRunner | None = None
        try:
            runner = web.AppRunner(self._app(), access_log=None, shutdown_timeout=1.0)
            loop.run_until_complete(runner.setup())
            site = web.TCPSite(runner, self.host, self._port_requested, ssl_context=self._ssl)
            loop.run_until_complete(site.start())
            self.port = runner.addresses[0][1]
            log.info("viz client at %s", self.url)
        except BaseException as exc:  # noqa: BLE001 - handed to the constructor
            self._error = exc
            self._started.set()
            if runner is not None:
                loop.run_until_complete(runner.cleanup())
            loop.close()
            return
        self._started.set()
        try:
            loop.run_forever()
        finally:
            self._closed = True
            loop.run_until_complete(self._shutdown(runner))
            loop.close()

    async def _shutdown(self, runner: web.AppRunner) -> None:
        for c in list(self._clients):
            await c.ws.close(code=1001, message=b"bridge stopping")
        await runner.cleanup()

    def _app(self) -> web.Application:
        app = web.Application(client_max_size=64 * 1024)
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/ca.crt", self._ca)
        app.router.add_get(r"/vendor/{package}/{path:.+}", self._vendor)
        add_survey_routes(app, self.survey)  # before the catch-all: /survey is a page, not a file
        add_console_routes(app, self.console)
        add_tutorial_routes(app, self.session)
        app.router.add_get(r"/{name:[A-Za-z0-9_.-]+}", self._static)
        return app

    # --- HTTP ---
    @staticmethod
    def _file(path: Path, cache: str = "no-cache") -> web.StreamResponse:
        return web.FileResponse(
            path,
            headers={
                "Content-Type": _TYPES.get(path.suffix, "application/octet-stream"),
                "Cache-Control": cache,
                "X-Content-Type-Options": "nosniff",
            },
        )

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return self._file(WEB_DIR / "index.html")

    async def _static(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        path = WEB_DIR / name
        if name.startswith(".") or path.suffix not in _TYPES or not path.is_file():
            raise web.HTTPNotFound(text=f"no {name} here")
        return self._file(path)

    async def _vendor(self, request: web.Request) -> web.StreamResponse:
        package, rel = request.match_info["package"], request.match_info["path"]
        if package not in VENDORED:
            raise web.HTTPNotFound(text=f"{package} is not served here")
        root = self.node_modules / package
        if not (root / "package.json").is_file():
            return web.Response(
                status=503,
                content_type="text/html",
                text=(
                    f"<!doctype html><title>viz client: {package} missing</title><h1>{package} is not installed</h1>"
                    f"<p>The viz client loads <code>{package}</code> from <code>{root}</code>, which is missing. "
                    "Run the project's set-up from the repository root (<code>make venv</code>, which runs "
                    "<code>npm ci</code>), then reload this page.</p>"
                ),
            )
        base = root.resolve()
        path = (root / rel).resolve()
        if not path.is_relative_to(base) or not path.is_file():
            raise web.HTTPNotFound(text=f"no {rel} in {package}")
        return self._file(path, cache="max-age=3600")

    async def _ca(self, request: web.Request) -> web.StreamResponse:
        if self.creds.ca is None:
            raise web.HTTPNotFound(text="this bridge runs on a certificate given with --cert/--key: no local CA")
        return web.Response(
            body=self.creds.ca.read_bytes(),
            content_type="application/x-x509-ca-cert",
            headers={"Content-Disposition": 'attachment; filename="viz-bridge-ca.crt"'},
        )

    # --- WebSocket ---
    async def _ws(self, request: web.Request) -> web.StreamResponse:
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"https://{request.host}":
            log.warning("refused a WebSocket from origin %s (served on %s)", origin, request.host)
            raise web.HTTPForbidden(text="WebSocket from another origin")
        if len(self._clients) >= MAX_CLIENTS:
            raise web.HTTPServiceUnavailable(text=f"{MAX_CLIENTS} viewers connected already")
        ws = web.WebSocketResponse(heartbeat=10.0, compress=False, max_msg_size=64 * 1024)
        await ws.prepare(request)
        client = _Client(ws)
        if self._scene_msg is not None:
            client.pending.append(self._scene_msg)
        client.anchor, client.status, client.state = self._anchor_msg, self._status_msg, self._state_msg
        client.session = self._session_msg
        client.pending.append(self._keyframe_msg())
        client.wake.set()
        self._clients.add(client)
        sender = asyncio.ensure_future(self._send_loop(client))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._received(msg.data)
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._clients.discard(client)
            sender.cancel()
            try:
                await sender
            except (asyncio.CancelledError, ConnectionError):
                pass
        return ws

    async def _send_loop(self, client: _Client) -> None:
        try:
            while not client.ws.closed:
                await client.wake.wait()
                client.wake.clear()
                while (msg := client.next()) is not None:
                    await client.ws.send_str(msg)  # waits while the socket's buffer is full
        except (ConnectionError, RuntimeError) as exc:  # the page went away mid-send
            log.debug("viz client gone: %s", exc)
            await client.ws.close()

    def _received(self, data: str) -> None:
        try:
            got = msgspec.json.decode(data, type=_AnchorIn | _PadIn)
            if isinstance(got, _PadIn):
                pad = msgspec.convert(msgspec.structs.asdict(got), PadState)  # PadState's ranges and lengths
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            self.rejected_messages += 1
            if self._warn.ready():
                log.warning(
                    "viz client sent an unusable message (%s): dropped (%d so far)", exc, self.rejected_messages
                )
            return
        if isinstance(got, _PadIn):
            self.received_pads += 1
            if self.on_pad is not None:
                try:
                    self.on_pad(pad)  # on the loop thread: a put, which does not wait (the pad's latency counts)
                except Exception:  # noqa: BLE001 - a failing callback must not stop the server
                    log.exception("on_pad failed")
            return
        anchor = got
        pose = _valid_pose(anchor.pose)
        if pose is None:
            self.rejected_messages += 1
            if self._warn.ready():
                log.warning("viz client sent a registration that is no pose (%s): dropped", anchor.pose)
            return
        self.received_anchors += 1
        self._loop.run_in_executor(None, self._deliver_anchor, pose)

    def _deliver_anchor(self, pose: Pose) -> None:
        try:
            self.on_anchor_from_client(pose)
        except Exception:  # noqa: BLE001 - a failing callback must not stop the server
            log.exception("on_anchor failed")
