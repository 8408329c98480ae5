"""The study's post-round surveys on the viz bridge's HTTPS server: the experimenter's screen.

A study runner started with ``--survey web`` publishes a ``SurveyRequest`` on
``study/survey_request`` when a round's surveys are due and repeats it about every second until
it gets the ``SurveyAnswers`` of its request id on ``study/survey_answer``
(services/study/web_survey.py). ``SurveyDesk`` is the bridge's side, with no I/O of its own:

- it keeps the newest request (a request with another id replaces the current one when it is
  stamped no earlier, or when the current one is stale, so a stray repeat of an old one cannot
  take the page back and a runner with a slow clock still gets through) and when it was last
  repeated: a pending request not repeated for ``STALE_S`` is *stale* (the runner has stopped),
  shown so on the page, and a submission to it is refused (409) rather than accepted into
  answers nobody records;
- ``take(body)`` validates a submission on the server: valid JSON ``{"request_id": ...,
  "answers": {item: answer}}``, the request id the one being asked, every item of the request
  answered exactly once (a JSON key given twice counts as twice), each answer an integer 1..5,
  no other items. Anything else is refused with HTTP 400 and a message naming each item at
  fault; a request already answered is refused with 409, so a second submission (a double
  click, another screen, a resent form) never makes a second set of answers;
- the answers of the last ``ANSWERED_KEPT`` answered requests are kept to be published again
  when their request is repeated (the runner missed them: the repeat is how it says so), never
  to be accepted again. Answers another bridge published for the current request close it here
  too.

Routes (``add_routes``, on the same aiohttp app and TLS as the headset client): ``GET /survey``
(``web/survey.html`` with ``survey.js`` and ``survey.css``), ``GET /survey/current`` (JSON: the
pending or answered request and whether it is stale), ``POST /survey/answer`` (a submission:
200 ``{"ok": true}``, or 400/409 ``{"ok": false, "error": ..., "items": [...]}``; 403 from
another site's page; 503 when the bridge is on no rig). The page polls ``/survey/current``
every second rather than joining the headset's WebSocket: that socket streams robot states at
30 Hz and counts against the viewer limit, polling needs no reconnect logic across a bridge
restart, and a second is nothing next to how long a person takes to come to the screen.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any, Callable

from aiohttp import web

from common.keys import Topic
from common.messages import SurveyAnswers, SurveyRequest
from common.service import Node

__all__ = [
    "SurveyDesk",
    "Refused",
    "parse_submission",
    "check_answers",
    "wire",
    "add_routes",
    "STALE_S",
    "ANSWERED_KEPT",
]

log = logging.getLogger("sc.viz_bridge.survey")

WEB_DIR = Path(__file__).resolve().parent / "web"
#: A pending request not repeated for this long (s) belongs to a runner that stopped.
STALE_S = 5.0
#: Answered requests whose answers are kept (to publish again when the request is repeated).
ANSWERED_KEPT = 32
LIKERT = range(1, 6)


class Refused(Exception):
    """A submission the bridge does not accept: HTTP ``status``, a ``message`` for the person,
    and the ``items`` at fault (for the page to mark)."""

    def __init__(self, status: int, message: str, items: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.status, self.message, self.items = status, message, items


class _Pairs(list):
    """A JSON object as its list of (key, value) pairs, so that a key given twice is seen twice."""


def _shown(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def parse_submission(body: bytes) -> tuple[str, list[tuple[str, Any]]]:
    """The request id and the (item, answer) pairs of a submission's JSON, as sent (a repeated
    item is kept twice). Refused (400) when it is not that shape."""
    try:
        doc = json.loads(body.decode("utf-8"), object_pairs_hook=_Pairs)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise Refused(400, f"the submission is not JSON ({exc})") from None
    if not isinstance(doc, _Pairs):
        raise Refused(400, 'the submission must be a JSON object {"request_id": ..., "answers": {...}}')
    fields = dict(doc)
    request_id = fields.get("request_id")
    if not isinstance(request_id, str) or not request_id:
        raise Refused(400, "request_id: missing (the id of the survey being answered)")
    answers = fields.get("answers")
    if not isinstance(answers, _Pairs):
        raise Refused(400, 'answers: missing, or not an object {"item": answer, ...}')
    return request_id, list(answers)


def check_answers(request: SurveyRequest, pairs: list[tuple[str, Any]]) -> dict[str, int]:
    """Item -> answer in the request's order, when every item of ``request`` is answered exactly
    once with an integer 1..5 and nothing else is; otherwise Refused (400) naming every item at
    fault, in the request's order (then the items it does not ask)."""
    given: dict[str, list[Any]] = {}
    for item, value in pairs:
        given.setdefault(item, []).append(value)
    problems: list[tuple[str, str]] = []
    for it in request.items:
        values = given.get(it.id, [])
        if not values:
            problems.append((it.id, f"{it.id}: not answered (every statement needs an answer from 1 to 5)"))
        elif len(values) > 1:
            problems.append((it.id, f"{it.id}: answered {len(values)} times (once only)"))
        elif type(values[0]) is not int or values[0] not in LIKERT:  # bool, float, "4": not an answer
            problems.append((it.id, f"{it.id}: {_shown(values[0])} is not an answer (an integer from 1 to 5)"))
    asked = {it.id for it in request.items}
    for item in given:
        if item not in asked:
            problems.append((item, f"{_shown(item)}: not a statement of this survey"))
    if problems:
        raise Refused(400, "; ".join(p for _, p in problems), tuple(i for i, _ in problems))
    return {it.id: given[it.id][0] for it in request.items}


def _request_view(req: SurveyRequest) -> dict:
    return {
        "request_id": req.request_id,
        "participant": req.participant,
        "condition": req.condition,
        "alpha": req.alpha,
        "round": req.round,
        "items": [{"id": i.id, "text": i.text} for i in req.items],
        "scale": list(req.scale),
    }


class SurveyDesk:
    """The pending survey and the answered ones (thread-safe: zenoh's threads bring requests,
    the web server's loop brings submissions). ``publish(answers)`` is set by ``wire``; while
    it is None the bridge is on no rig and refuses submissions."""

    def __init__(self, stale_s: float = STALE_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.stale_s = stale_s
        self.clock = clock
        self.publish: Callable[[SurveyAnswers], Any] | None = None
        self.requests = 0  # request announcements received, repeats included
        self.accepted = 0  # submissions that became answers
        self.refused = 0
        self._lock = threading.Lock()
        self._current: SurveyRequest | None = None
        self._seen = 0.0  # clock() of the current request's newest repeat
        self._answered: OrderedDict[str, SurveyAnswers] = OrderedDict()

    # --- from the study runner (zenoh threads) ---
    def on_request(self, req: SurveyRequest) -> SurveyAnswers | None:
        """A request (new or repeated). Returns the answers to publish again when it was answered
        already (the runner is still asking: it has not got them), else None."""
        with self._lock:
            self.requests += 1
            if req.request_id in self._answered:
                return self._answered[req.request_id]
            ids = [i.id for i in req.items]
            if len(set(ids)) != len(ids):
                log.warning("survey request %s lists an item twice (%s): ignored", req.request_id, ids)
                return None
            cur = self._current
            if (
                cur is not None
                and req.request_id != cur.request_id
                and req.stamp_ns < cur.stamp_ns
                and self.clock() - self._seen <= self.stale_s
            ):
                return None  # an older request than the one still being asked (a stale one gives way)
            if cur is None or req.request_id != cur.request_id:
                log.info(
                    "survey asked: %s round %d (alpha %g), %d items (request %s)",
                    req.participant,
                    req.round,
                    req.alpha,
                    len(req.items),
                    req.request_id,
                )
            self._current, self._seen = req, self.clock()
            return None

    def on_answers(self, answers: SurveyAnswers) -> None:
        """Answers published on the rig (this bridge's own, or another screen's): the current
        request, if they answer it, is closed."""
        with self._lock:
            cur = self._current
            if answers.request_id in self._answered or cur is None or answers.request_id != cur.request_id:
                return
            self._keep(answers)
            log.info("survey %s answered elsewhere", answers.request_id)

    # --- from the page (the web server's loop) ---
    def take(self, body: bytes) -> SurveyAnswers:
        """Validate a submission and, when it is the first valid one for the current request,
        turn it into the answers to publish (it is then answered: a second one is refused)."""
        try:
            request_id, pairs = parse_submission(body)
            with self._lock:
                if request_id in self._answered:
                    raise Refused(409, f"request {request_id} is answered already: a second submission is refused")
                cur = self._current
                if cur is None:
                    raise Refused(400, f"request_id: {request_id} is not being asked (no survey is)")
                if request_id != cur.request_id:
                    raise Refused(400, f"request_id: {request_id} is not the survey being asked ({cur.request_id})")
                quiet = self.clock() - self._seen
                if quiet > self.stale_s:
                    raise Refused(
                        409,
                        f"request {request_id}: the study runner has not asked for it for {quiet:.0f} s "
                        "(stopped?), so the answers would not be recorded; leave the page open: "
                        "the survey comes back when the runner asks again",
                    )
                answers = check_answers(cur, pairs)
                msg = SurveyAnswers(
                    request_id=cur.request_id, participant=cur.participant, round=cur.round, answers=answers
                )
                self._keep(msg)
                self.accepted += 1
                return msg
        except Refused:
            self.refused += 1
            raise

    def undo(self, answers: SurveyAnswers) -> None:
        """Publishing ``answers`` failed: their request is open again."""
        with self._lock:
            if self._answered.get(answers.request_id) is answers:
                del self._answered[answers.request_id]
                self.accepted -= 1

    def view(self) -> dict:
        """What the page shows: ``state`` none, pending or answered; the request; whether the
        runner still asks for it (``stale``); whether the bridge is on a rig (``connected``)."""
        with self._lock:
            cur = self._current
            out: dict[str, Any] = {"state": "none", "connected": self.publish is not None}
            if cur is None:
                return out
            quiet = self.clock() - self._seen
            answered = cur.request_id in self._answered
            out.update(
                state="answered" if answered else "pending",
                request=_request_view(cur),
                asked_s_ago=round(quiet, 1),
                stale=not answered and quiet > self.stale_s,
            )
            return out

    def _keep(self, answers: SurveyAnswers) -> None:
        self._answered[answers.request_id] = answers
        while len(self._answered) > ANSWERED_KEPT:
            self._answered.popitem(last=False)


def wire(node: Node, desk: SurveyDesk) -> None:
    """Connect ``desk`` to the rig of ``node``: requests in, answers out (and in, from other
    screens). Call before ``node.announce()``."""
    pub = node.publisher(Topic.SURVEY_ANSWER)

    def on_request(req: SurveyRequest) -> None:
        again = desk.on_request(req)
        if again is not None:
            pub.put(again)

    desk.publish = pub.put
    node.subscribe(Topic.SURVEY_REQUEST, on_request)
    node.subscribe(Topic.SURVEY_ANSWER, desk.on_answers)


def add_routes(app: web.Application, desk: SurveyDesk) -> None:
    """The survey page's routes on ``app`` (before any catch-all route)."""
    headers = {"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff"}

    async def page(request: web.Request) -> web.StreamResponse:
        return web.FileResponse(
            WEB_DIR / "survey.html", headers={"Content-Type": "text/html; charset=utf-8", **headers}
        )

    async def current(request: web.Request) -> web.StreamResponse:
        return web.json_response(desk.view(), headers=headers)

    async def answer(request: web.Request) -> web.StreamResponse:
        origin = request.headers.get("Origin")
        if origin is not None and origin != f"https://{request.host}":
            log.warning("refused survey answers from origin %s (served on %s)", origin, request.host)
            return web.json_response(
                {"ok": False, "error": "answers from another site's page", "items": []}, status=403, headers=headers
            )
        publish = desk.publish
        if publish is None:
            return web.json_response(
                {"ok": False, "error": "this bridge is on no rig: the answers would go nowhere", "items": []},
                status=503,
                headers=headers,
            )
        try:
            msg = desk.take(await request.read())
        except Refused as exc:
            log.info("survey submission refused (%d): %s", exc.status, exc.message)
            return web.json_response(
                {"ok": False, "error": exc.message, "items": list(exc.items)}, status=exc.status, headers=headers
            )
        try:
            # a blocking put (study topics wait on congestion): off the event loop
            await asyncio.get_running_loop().run_in_executor(None, publish, msg)
        except Exception as exc:  # noqa: BLE001 - the session closed under us: the request stays open
            desk.undo(msg)
            log.error("survey answers %s could not be published (%s)", msg.request_id, exc)
            return web.json_response(
                {"ok": False, "error": f"the answers could not be sent to the rig ({exc}); submit again", "items": []},
                status=503,
                headers=headers,
            )
        log.info("survey %s answered: %s", msg.request_id, msg.answers)
        return web.json_response({"ok": True, "request_id": msg.request_id}, headers=headers)

    app.router.add_get("/survey", page)
    app.router.add_get("/survey/current", current)
    app.router.add_post("/survey/answer", answer)
