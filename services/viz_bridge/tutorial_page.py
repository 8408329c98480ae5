"""The participant's tutorial and the session's phase, on the bridge's HTTPS server.

- ``GET /tutorial``: the tutorial page (``web/tutorial.html``): a drawing of the participant's
  pad (or keyboard) with what each control does in position and angular mode, the mode switch
  and the gripper. The pad is the study runner's ``SessionStatus.pad`` (``?pad=`` overrides it,
  to show another one);
- ``GET /tutorial/layout?pad=NAME``: that drawing's data (common/pad_layout.py: read from the
  input service's mapping files; empty or ``keyboard``: the keyboard's keys), 404 naming the
  known pads for another name;
- ``GET /session``: what the participant's pages may know of the session (phase, pad, practice
  time left: ``session_feed.public_view``), which the tutorial and survey pages poll.

None of this needs the console's token: it is what the participant sees anyway.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
from aiohttp import web

from common.pad_layout import layout
from services.viz_bridge.session_feed import SessionFeed, public_view

__all__ = ["add_routes"]

WEB_DIR = Path(__file__).resolve().parent / "web"
_HEADERS = {"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff"}


def _json(obj: object, status: int = 200) -> web.Response:
    return web.Response(body=msgspec.json.encode(obj), status=status, content_type="application/json", headers=_HEADERS)


def add_routes(app: web.Application, feed: SessionFeed) -> None:
    """The tutorial's and the session's routes on ``app`` (before any catch-all route)."""

    async def page(request: web.Request) -> web.StreamResponse:
        return web.FileResponse(
            WEB_DIR / "tutorial.html", headers={"Content-Type": "text/html; charset=utf-8", **_HEADERS}
        )

    async def pad_layout(request: web.Request) -> web.StreamResponse:
        pad = request.query.get("pad", "")
        try:
            return _json(layout(pad))
        except ValueError as exc:
            return _json({"error": str(exc)}, status=404)

    async def session(request: web.Request) -> web.StreamResponse:
        return _json(public_view(*feed.current()))

    app.router.add_get("/tutorial", page)
    app.router.add_get("/tutorial/layout", pad_layout)
    app.router.add_get("/session", session)
