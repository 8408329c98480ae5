"""The post-round surveys answered on a screen: ``python -m services.study --survey web``.

When a round's surveys are due, ``WebSurvey`` publishes a ``SurveyRequest`` on
``study/survey_request`` (participant, condition, alpha, round, the items of
``services.study.surveys.items_for`` in order, the scale's labels, a request id new for every
request) and repeats the same announcement (one stamp) every ``REPEAT_S`` until the
``SurveyAnswers`` with its request id arrive on ``study/survey_answer``. The viz bridge shows
the request on its ``/survey`` page and publishes what the person submitted (its page and its
validation: services/viz_bridge/survey_page.py); a bridge that starts or restarts late gets the
request from the next repeat, and answers the bridge sends while the runner was not listening
are sent again on the repeat.

There is no timeout: a person is filling the page in. A set ``stop`` (Ctrl-C) ends the wait
with None, and the session records nothing for that round: a resumed session asks it again,
under a new request id, so an answer to the old request can never be taken for the new one.
Answers that do not match the request (another participant or round, an item missing or
extra) are logged and ignored; the first matching answers win, repeats are ignored.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time

from common.keys import Topic
from common.messages import SurveyAnswers, SurveyItem, SurveyRequest
from common.service import Node
from common.throttle import Throttle
from services.study.protocol import ParticipantPlan, Round
from services.study.surveys import SCALE_LABELS, items_for

__all__ = ["WebSurvey", "REPEAT_S", "NO_BRIDGE_WARNING_S"]

log = logging.getLogger("sc.study")

#: Wall-clock period (s) of repeating a request that is not answered yet.
REPEAT_S = 1.0
#: After this long (s) with no subscriber to the requests, say that no viz bridge is there.
NO_BRIDGE_WARNING_S = 5.0


class WebSurvey:
    """Asks ``plan``'s post-round surveys over ``node`` and waits for the answers.

    Call it as a session's survey: ``survey(round, trials, stop)`` -> item -> answer 1..5 in
    the items' order, or None once ``stop`` is set."""

    def __init__(self, node: Node, plan: ParticipantPlan, repeat_s: float = REPEAT_S) -> None:
        if not repeat_s > 0:
            raise ValueError(f"repeat_s: {repeat_s} must be positive")
        self.plan = plan
        self.repeat_s = repeat_s
        self.requests_sent = 0  # announcements published, repeats included
        self.ignored = 0  # SurveyAnswers of this runner's request that did not match it
        self.current: SurveyRequest | None = None
        self._answers: dict[str, int] | None = None
        self._cond = threading.Condition()
        self._warn = Throttle()
        self._pub = node.publisher(Topic.SURVEY_REQUEST)
        node.subscribe(Topic.SURVEY_ANSWER, self._on_answers)

    def request(self, rnd: Round) -> SurveyRequest:
        """A new request for ``rnd``'s surveys (a new request id, stamped once)."""
        p = self.plan
        return SurveyRequest(
            request_id=f"{p.participant}-r{rnd.index}-{secrets.token_hex(4)}",
            participant=p.participant,
            condition=p.condition,
            alpha=rnd.alpha,
            round=rnd.index,
            items=[SurveyItem(id=item, text=text) for item, text in items_for(rnd.alpha)],
            scale=SCALE_LABELS,
            stamp_ns=time.time_ns(),
        )

    def __call__(self, rnd: Round, trials: list[dict], stop: threading.Event) -> dict[str, int] | None:
        req = self.request(rnd)
        with self._cond:
            self.current, self._answers = req, None
        log.info(
            "%s round %d (alpha %g): survey asked on the viz bridge's /survey page (request %s); "
            "waiting for the answers",
            req.participant,
            req.round,
            req.alpha,
            req.request_id,
        )
        started = time.monotonic()
        warned = False
        try:
            while not stop.is_set():
                self._pub.put(req)
                self.requests_sent += 1
                next_put = time.monotonic() + self.repeat_s
                with self._cond:
                    # short waits, so that Ctrl-C (stop) ends the wait at once
                    while self._answers is None and not stop.is_set() and time.monotonic() < next_put:
                        self._cond.wait(min(0.1, max(0.0, next_put - time.monotonic())))
                    if self._answers is not None:
                        log.info(
                            "%s round %d: survey answered (request %s)", req.participant, req.round, req.request_id
                        )
                        return dict(self._answers)
                if not warned and time.monotonic() - started >= NO_BRIDGE_WARNING_S and not self._pub.wait_matched(0.0):
                    warned = True
                    log.warning(
                        "no viz bridge subscribes to %s: start one on this rig (python -m services.viz_bridge) "
                        "and open its https://HOST:8443/survey page; still waiting",
                        self._pub.key,
                    )
            return None
        finally:
            with self._cond:
                self.current = None

    def _on_answers(self, msg: SurveyAnswers) -> None:
        with self._cond:
            req = self.current
            if req is None or msg.request_id != req.request_id or self._answers is not None:
                return  # another runner's, an old request's, or a repeat of answers already taken
            wanted = [item.id for item in req.items]
            problem = None
            if (msg.participant, msg.round) != (req.participant, req.round):
                problem = f"they are for {msg.participant} round {msg.round}"
            elif set(msg.answers) != set(wanted):
                missing = [i for i in wanted if i not in msg.answers]
                extra = sorted(set(msg.answers) - set(wanted))
                problem = f"missing {missing}, not asked {extra}"
            if problem is not None:
                self.ignored += 1
                if self._warn.ready():
                    log.warning(
                        "answers to survey request %s ignored: %s (%d so far)", req.request_id, problem, self.ignored
                    )
                return
            self._answers = {item: msg.answers[item] for item in wanted}  # in the order asked
            self._cond.notify_all()
