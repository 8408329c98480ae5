"""The experimenter's console on the bridge's HTTPS server: ``/experimenter`` and its socket.

Every route wants the console's token (console_token.py): ``?token=...`` or the cookie the page
sets when it is opened with one (``sc_console``: Secure, HttpOnly, SameSite=Strict, path
/experimenter), compared in constant time. Without it: 401, on the page, its files, its socket
and its JSON alike.

- ``GET /experimenter``: the page (``web/console/console.html``); ``GET /experimenter/{file}``:
  its script and style (``web/console/``, which the public catch-all route cannot reach);
- ``GET /experimenter/state``: what the page shows, as JSON (``Console.view``);
- ``GET /experimenter/ws``: a WebSocket pushing that view on every change (at most every
  ``PUSH_MIN_S``, and every ``PUSH_S`` regardless, so the ages and the health table move) and
  taking the presses: ``{"type": "action", "action": ..., "reason": ...}`` answered with
  ``{"type": "sent", "action", "action_id"}`` once published, or ``{"type": "refused", "error"}``.
  A socket from another site's page is refused (403), as the headset's is; past ``MAX_CONSOLES``
  open pages, 503.
"""

from __future__ import annotations

import asyncio
import hmac
import logging
from pathlib import Path

import msgspec
from aiohttp import WSMsgType, web

from services.viz_bridge.console import Console, Refused

__all__ = ["add_routes", "COOKIE", "PUSH_S", "PUSH_MIN_S", "MAX_CONSOLES"]

log = logging.getLogger("sc.viz_bridge.console")

CONSOLE_DIR = Path(__file__).resolve().parent / "web" / "console"
COOKIE = "sc_console"
PUSH_S = 1.0
PUSH_MIN_S = 0.1
#: Console pages connected at once (each is pushed a view every second).
MAX_CONSOLES = 8
_FILES = {"console.js": "text/javascript; charset=utf-8", "console.css": "text/css; charset=utf-8"}
_HEADERS = {"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff"}


def _authorized(request: web.Request, token: str) -> bool:
    given = request.query.get("token") or request.cookies.get(COOKIE) or ""
    return hmac.compare_digest(given.encode("utf-8", "replace"), token.encode())


def add_routes(app: web.Application, console: Console) -> None:
    """The console's routes on ``app`` (before any catch-all route)."""

    open_sockets: set[web.WebSocketResponse] = set()

    def check(request: web.Request) -> None:
        if not _authorized(request, console.token):
            log.warning(
                "console: refused %s %s from %s without the token", request.method, request.path, request.remote
            )
            raise web.HTTPUnauthorized(
                text="the experimenter console needs its token: open the URL the bridge "
                "printed at start (viz_bridge: experimenter console ...)",
                headers=_HEADERS,
            )

    async def page(request: web.Request) -> web.StreamResponse:
        check(request)
        response = web.FileResponse(
            CONSOLE_DIR / "console.html", headers={"Content-Type": "text/html; charset=utf-8", **_HEADERS}
        )
        if "token" in request.query:  # the page's files and socket then carry it, and the URL need not
            response.set_cookie(
                COOKIE, console.token, path="/experimenter", secure=True, httponly=True, samesite="Strict"
            )
        return response

    async def file(request: web.Request) -> web.StreamResponse:
        check(request)
        name = request.match_info["name"]
        if name not in _FILES:
            raise web.HTTPNotFound(text=f"no {name} here")
        return web.FileResponse(CONSOLE_DIR / name, headers={"Content-Type": _FILES[name], **_HEADERS})

    async def state(request: web.Request) -> web.StreamResponse:
        check(request)
        return web.json_response(console.view(), headers=_HEADERS, dumps=lambda o: msgspec.json.encode(o).decode())

    async def socket(request: web.Request) -> web.StreamResponse:
        check(request)
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"https://{request.host}":
            log.warning("console: refused a WebSocket from origin %s (served on %s)", origin, request.host)
            raise web.HTTPForbidden(text="WebSocket from another origin")
        if len(open_sockets) >= MAX_CONSOLES:
            raise web.HTTPServiceUnavailable(text=f"{MAX_CONSOLES} console pages are open already")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=16 * 1024)
        await ws.prepare(request)
        open_sockets.add(ws)
        loop = asyncio.get_running_loop()
        wake = asyncio.Event()
        stop_watching = console.watch(lambda: loop.call_soon_threadsafe(wake.set))
        pusher = asyncio.ensure_future(_push(ws, console, wake))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await ws.send_str(await _press(console, msg.data, loop))
                elif msg.type == WSMsgType.BINARY:
                    console.rejected_messages += 1
                    await ws.send_str(_refusal("binary messages are not console presses"))
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            open_sockets.discard(ws)
            stop_watching()
            pusher.cancel()
            try:
                await pusher
            except (asyncio.CancelledError, ConnectionError):
                pass
        return ws

    app.router.add_get("/experimenter", page)
    app.router.add_get("/experimenter/state", state)
    app.router.add_get("/experimenter/ws", socket)
    app.router.add_get(r"/experimenter/{name:[A-Za-z0-9_.-]+}", file)


def _refusal(error: str) -> str:
    return msgspec.json.encode({"type": "refused", "error": error}).decode()


async def _press(console: Console, data: str, loop: asyncio.AbstractEventLoop) -> str:
    """Publish the press ``data`` asks for; the reply for the page."""
    try:
        action = console.take(data)
        await loop.run_in_executor(None, console.send, action)  # a blocking put must not hold the loop
    except Refused as exc:
        return _refusal(str(exc))
    except Exception as exc:  # noqa: BLE001 - the session is closing, say: the page must know it did not go
        log.warning("console: publishing %s failed: %s", data[:100], exc)
        return _refusal(f"the action was not published ({exc})")
    if action.action == "reregister_headset" and console.request_registration is not None:
        told = console.request_registration()
        log.info("console: %d headset client(s) told to open the registration", told)
    return msgspec.json.encode({"type": "sent", "action": action.action, "action_id": action.action_id}).decode()


async def _push(ws: web.WebSocketResponse, console: Console, wake: asyncio.Event) -> None:
    """Send the console's view now, on every change (at most every PUSH_MIN_S) and every PUSH_S."""
    try:
        while not ws.closed:
            wake.clear()
            await ws.send_str(msgspec.json.encode(console.view()).decode())
            try:
                await asyncio.wait_for(wake.wait(), PUSH_S)
            except asyncio.TimeoutError:
                pass
            await asyncio.sleep(PUSH_MIN_S)  # a burst of changes: one view
    except (ConnectionError, RuntimeError) as exc:
        log.debug("console page gone: %s", exc)
