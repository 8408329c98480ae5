"""The study's post-round surveys answered on the viz bridge's web page (``--survey web``).

- the server-side validation of a submission (``survey_page.check_answers``,
  ``parse_submission``) and the bridge's desk (current request, stale runner, a second
  submission refused, answers published again when the request is repeated), without network;
- the study side (``WebSurvey``) over real zenoh sessions and the real bridge (VizNode + WebView
  over TLS) with a real chromium: the request appears on ``/survey``, a person's clicks are the
  answers the study side receives, and an HTTP client's submission with an item missing, with
  a 6, or a second one for an answered request is refused;
- ``python -m services.study --survey web`` as a process: Ctrl-C while a survey waits stops it
  with nothing recorded for that round, a SIGKILL likewise, and each resumed run re-asks the
  unanswered survey under a new request id; every survey is recorded once, as SurveyResponses on
  ``study/survey`` and in the progress file;
- the recorder records the two new topics under their types (it records every topic of
  ``TOPIC_TYPES``).
"""

from __future__ import annotations

import json
import shutil
import signal
import ssl
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import msgspec
import pytest

from common import codec, keys
from common.keys import Topic
from common.messages import SurveyAnswers, SurveyItem, SurveyRequest, SurveyResponse
from common.scene import load_scene
from services.study.progress import Progress
from services.study.protocol import plan_participant
from services.study.surveys import SCALE_LABELS, items_for
from services.study.web_survey import WebSurvey
from services.viz_bridge.holograms import IntentHolograms
from services.viz_bridge.node import VizNode
from services.viz_bridge.survey_page import Refused, SurveyDesk, check_answers, parse_submission
from services.viz_bridge.web_view import WebView
from tests.conftest import spawned, wait_for

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
needs_chromium = pytest.mark.skipif(
    not Path(CHROMIUM).exists(),
    reason="no Debian chromium (/usr/bin/chromium): the set-up installs it with `apt-get install -y chromium`",
)
SCENE = load_scene()


def request(alpha: float = 0.5, request_id: str = "P05-r2-aa", stamp_ns: int = 1_000, round_: int = 2) -> SurveyRequest:
    return SurveyRequest(
        request_id=request_id,
        participant="P05",
        condition="goal",
        alpha=alpha,
        round=round_,
        items=[SurveyItem(id=i, text=t) for i, t in items_for(alpha)],
        scale=SCALE_LABELS,
        stamp_ns=stamp_ns,
    )


def full(req: SurveyRequest, value: int = 3) -> dict[str, int]:
    return {i.id: value for i in req.items}


def body(request_id: str, answers: dict) -> bytes:
    return json.dumps({"request_id": request_id, "answers": answers}).encode()


# --- the server-side validation, no network ------------------------------------------------


def test_a_complete_submission_gives_the_answers_in_the_order_asked():
    req = request()
    pairs = list(reversed([(i.id, n % 5 + 1) for n, i in enumerate(req.items)]))
    answers = check_answers(req, pairs)
    assert list(answers) == [i.id for i in req.items] == [f"sus{k}" for k in range(1, 11)] + ["pred1", "pred2"]
    assert answers == {i.id: n % 5 + 1 for n, i in enumerate(req.items)}
    assert list(check_answers(request(alpha=0.0), list(full(request(alpha=0.0)).items()))) == [
        f"sus{k}" for k in range(1, 11)
    ]  # no predictability items after the teleoperation round


@pytest.mark.parametrize(
    "change, item, words",
    [
        (lambda a: a.pop("sus4"), "sus4", "not answered"),
        (lambda a: a.update(pred2=6), "pred2", "6 is not an answer"),
        (lambda a: a.update(sus1=0), "sus1", "0 is not an answer"),
        (lambda a: a.update(sus2="4"), "sus2", '"4" is not an answer'),
        (lambda a: a.update(sus3=4.0), "sus3", "4.0 is not an answer"),
        (lambda a: a.update(sus5=True), "sus5", "true is not an answer"),
        (lambda a: a.update(sus6=None), "sus6", "null is not an answer"),
        (lambda a: a.update(sus11=3), "sus11", "not a statement of this survey"),
    ],
    ids=["missing", "six", "zero", "string", "float", "bool", "null", "unknown_item"],
)
def test_a_bad_answer_is_refused_with_400_naming_the_item(change, item, words):
    req = request()
    answers = full(req)
    change(answers)
    with pytest.raises(Refused) as err:
        check_answers(req, list(answers.items()))
    assert err.value.status == 400 and err.value.items == (item,)
    assert err.value.message.startswith(f"{item}:") or err.value.message.startswith(f'"{item}":')
    assert words in err.value.message


def test_an_item_answered_twice_is_refused_even_when_json_repeats_the_key():
    req = request()
    raw = (
        b'{"request_id": "P05-r2-aa", "answers": {'
        + b", ".join(f'"{i.id}": 3'.encode() for i in req.items)
        + b', "sus7": 4}}'
    )
    request_id, pairs = parse_submission(raw)
    assert request_id == "P05-r2-aa" and len(pairs) == len(req.items) + 1
    with pytest.raises(Refused) as err:
        check_answers(req, pairs)
    assert err.value.items == ("sus7",) and "sus7: answered 2 times" in err.value.message


def test_every_item_at_fault_is_named_in_the_order_asked():
    req = request()
    answers = full(req)
    del answers["pred1"], answers["sus2"]
    answers["sus9"] = 7
    with pytest.raises(Refused) as err:
        check_answers(req, list(answers.items()))
    assert err.value.items == ("sus2", "sus9", "pred1")
    assert err.value.message.index("sus2") < err.value.message.index("sus9") < err.value.message.index("pred1")


@pytest.mark.parametrize(
    "raw, words",
    [
        (b"not json", "not JSON"),
        (b"\xff\xfe", "not JSON"),
        (b"[1, 2]", "must be a JSON object"),
        (b'{"answers": {}}', "request_id: missing"),
        (b'{"request_id": 3, "answers": {}}', "request_id: missing"),
        (b'{"request_id": "x"}', "answers: missing"),
        (b'{"request_id": "x", "answers": [["sus1", 3]]}', "answers: missing"),
    ],
)
def test_a_submission_that_is_not_the_expected_json_is_refused(raw, words):
    with pytest.raises(Refused) as err:
        parse_submission(raw)
    assert err.value.status == 400 and words in err.value.message


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_the_desk_accepts_one_valid_submission_for_the_current_request_only():
    clock = Clock()
    desk = SurveyDesk(stale_s=5.0, clock=clock)
    assert desk.view() == {"state": "none", "connected": False}
    req = request()
    with pytest.raises(Refused) as err:
        desk.take(body(req.request_id, full(req)))
    assert err.value.status == 400 and "no survey is" in err.value.message
    assert desk.on_request(req) is None
    view = desk.view()
    assert view["state"] == "pending" and not view["stale"] and view["request"]["request_id"] == req.request_id
    assert [i["id"] for i in view["request"]["items"]] == [i.id for i in req.items]
    assert view["request"]["scale"] == list(SCALE_LABELS)
    with pytest.raises(Refused) as err:
        desk.take(body("P05-r2-old", full(req)))
    assert err.value.status == 400 and "not the survey being asked" in err.value.message
    msg = desk.take(body(req.request_id, full(req, 4)))
    assert (msg.request_id, msg.participant, msg.round, msg.answers) == (req.request_id, "P05", 2, full(req, 4))
    assert desk.view()["state"] == "answered"
    with pytest.raises(Refused) as err:  # a second submission: nothing to duplicate
        desk.take(body(req.request_id, full(req, 1)))
    assert err.value.status == 409 and "answered already" in err.value.message
    assert (desk.accepted, desk.refused) == (1, 3)
    # the runner repeats the request (it missed the answers): the same answers go out again
    assert desk.on_request(req) is msg
    # the next round's request replaces it; a late repeat of an older request does not come back
    nxt = request(request_id="P05-r3-bb", round_=3, stamp_ns=2_000)
    desk.on_request(nxt)
    assert desk.view()["request"]["request_id"] == "P05-r3-bb" and desk.view()["state"] == "pending"
    older = request(request_id="P05-r1-cc", round_=1, stamp_ns=500)
    assert desk.on_request(older) is None and desk.view()["request"]["request_id"] == "P05-r3-bb"
    clock.t += 6.0  # ... unless the one shown is no longer asked for (a runner with a slower clock took over)
    desk.on_request(older)
    assert desk.view()["request"]["request_id"] == "P05-r1-cc"


def test_a_request_the_runner_stopped_asking_for_is_stale_and_refuses_answers():
    clock = Clock()
    desk = SurveyDesk(stale_s=5.0, clock=clock)
    req = request()
    desk.on_request(req)
    clock.t += 6.0
    assert desk.view()["stale"] and desk.view()["asked_s_ago"] == 6.0
    with pytest.raises(Refused) as err:
        desk.take(body(req.request_id, full(req)))
    assert err.value.status == 409 and "has not asked for it for 6 s" in err.value.message
    desk.on_request(req)  # it asks again (repeat): accepted now
    assert not desk.view()["stale"]
    msg = desk.take(body(req.request_id, full(req)))
    desk.undo(msg)  # publishing failed: the request is open again
    assert desk.view()["state"] == "pending"
    assert desk.take(body(req.request_id, full(req, 2))).answers == full(req, 2)


def test_answers_published_by_another_screen_close_the_request_here():
    desk = SurveyDesk()
    req = request()
    desk.on_request(req)
    desk.on_answers(SurveyAnswers(request_id="P05-r9-zz", participant="P05", round=9, answers={"sus1": 1}))
    assert desk.view()["state"] == "pending"  # not this request's
    desk.on_answers(SurveyAnswers(request_id=req.request_id, participant="P05", round=2, answers=full(req)))
    assert desk.view()["state"] == "answered"
    with pytest.raises(Refused) as err:
        desk.take(body(req.request_id, full(req)))
    assert err.value.status == 409


def test_a_request_listing_an_item_twice_is_ignored():
    desk = SurveyDesk()
    req = request()
    bad = msgspec.structs.replace(req, items=req.items + [req.items[0]])
    desk.on_request(bad)
    assert desk.view()["state"] == "none"


# --- the study side over zenoh ---------------------------------------------------------------


def test_the_study_side_takes_only_answers_that_match_its_request(make_node):
    plan = plan_participant(0, 4, objects=("A",))
    rnd = next(r for r in plan.rounds if r.alpha > 0)
    survey = WebSurvey(make_node("study"), plan, repeat_s=0.2)
    bridge = make_node("stand_in_bridge")
    requests: list[SurveyRequest] = []
    bridge.subscribe(Topic.SURVEY_REQUEST, requests.append)
    answers_pub = bridge.publisher(Topic.SURVEY_ANSWER)
    stop, out = threading.Event(), {}
    thread = threading.Thread(target=lambda: out.update(answers=survey(rnd, [], stop)), daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: len(requests) >= 2, timeout=10.0)  # repeated...
        first = requests[0]
        assert all(r == msgspec.structs.replace(first, seq=r.seq) for r in requests)  # ...unchanged, one stamp
        assert [i.id for i in first.items] == [i for i, _ in items_for(rnd.alpha)]
        assert (first.participant, first.condition, first.round, first.alpha) == (
            plan.participant,
            plan.condition,
            rnd.index,
            rnd.alpha,
        )
        wanted = {i.id: 5 for i in first.items}
        answers_pub.put(
            SurveyAnswers(request_id="someone-else", participant=plan.participant, round=rnd.index, answers=wanted)
        )
        answers_pub.put(
            SurveyAnswers(
                request_id=first.request_id, participant=plan.participant, round=rnd.index, answers={"sus1": 2}
            )
        )  # items missing
        assert wait_for(lambda: survey.ignored == 1, timeout=5.0)
        assert thread.is_alive()
        answers_pub.put(
            SurveyAnswers(
                request_id=first.request_id,
                participant=plan.participant,
                round=rnd.index,
                answers=dict(reversed(list(wanted.items()))),
            )
        )
        thread.join(5.0)
        assert not thread.is_alive() and out["answers"] == wanted and list(out["answers"]) == list(wanted)
    finally:
        stop.set()
        thread.join(5.0)
    # stopped while waiting: None, at once
    stop2, out2 = threading.Event(), {}
    t = threading.Thread(target=lambda: out2.update(answers=survey(rnd, [], stop2)), daemon=True)
    t.start()
    time.sleep(0.3)
    t0 = time.monotonic()
    stop2.set()
    t.join(2.0)
    assert not t.is_alive() and out2["answers"] is None and time.monotonic() - t0 < 1.0


# --- the bridge, a browser, an HTTP client ------------------------------------------------


@pytest.fixture
def bridge(make_node, tmp_path):
    """The viz bridge as it runs: VizNode and WebView (TLS, a free loopback port), the survey
    desk wired to the rig, the run loop in a thread."""
    holder: dict[str, VizNode] = {}
    web = WebView("127.0.0.1", 0, tmp_path / "state", on_anchor=lambda pose: holder["viz"].set_anchor(pose))
    try:
        viz = VizNode(
            make_node("viz_bridge", announce=False),
            IntentHolograms(SCENE),
            viewers=[web],
            anchor_file=tmp_path / "state" / "anchor.json",
            survey=web.survey,
        )
    except BaseException:
        web.close()
        raise
    holder["viz"] = viz
    stop = threading.Event()
    thread = threading.Thread(target=viz.run, args=(stop,), daemon=True)
    thread.start()
    ctx = ssl.create_default_context(cafile=str(web.creds.ca))  # the bridge's own CA verifies it
    yield SimpleNamespace(viz=viz, web=web, desk=web.survey, ctx=ctx)
    stop.set()
    thread.join(5.0)
    web.close()
    assert not thread.is_alive()


def post(bridge, payload: bytes, headers: dict | None = None) -> tuple[int, dict]:
    req = urllib.request.Request(
        bridge.web.url + "survey/answer",
        data=payload,
        method="POST",
        headers={"Content-Type": "application/json", **(headers or {})},
    )
    try:
        with urllib.request.urlopen(req, context=bridge.ctx, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def get_json(bridge, path: str) -> dict:
    with urllib.request.urlopen(bridge.web.url + path, context=bridge.ctx, timeout=5) as r:
        assert r.headers["Cache-Control"] == "no-store"
        return json.loads(r.read())


def test_without_a_study_runner_the_page_says_none_is_asked_and_the_client_still_loads(bridge):
    with urllib.request.urlopen(bridge.web.url + "survey", context=bridge.ctx, timeout=5) as r:
        assert r.headers["Content-Type"].startswith("text/html") and "survey.js" in r.read().decode()
    for name in ("survey.js", "survey.css"):
        with urllib.request.urlopen(bridge.web.url + name, context=bridge.ctx, timeout=5) as r:
            assert r.status == 200
    with urllib.request.urlopen(bridge.web.url, context=bridge.ctx, timeout=5) as r:
        assert "client.js" in r.read().decode()  # the headset client is where it was
    assert get_json(bridge, "survey/current") == {"state": "none", "connected": True}
    status, reply = post(bridge, body("P01-r0-xx", {"sus1": 3}))
    assert status == 400 and "no survey is" in reply["error"]
    status, reply = post(bridge, body("P01-r0-xx", {"sus1": 3}), headers={"Origin": "https://elsewhere.example"})
    assert status == 403


def test_a_bridge_on_no_rig_refuses_answers(tmp_path):
    web = WebView("127.0.0.1", 0, tmp_path / "state", on_anchor=lambda pose: None)
    try:
        web.survey.on_request(request())
        ns = SimpleNamespace(web=web, ctx=ssl.create_default_context(cafile=str(web.creds.ca)))
        status, reply = post(ns, body("P05-r2-aa", full(request())))
        assert status == 503 and "no rig" in reply["error"]
    finally:
        web.close()


@pytest.fixture
def browser(bridge):
    """Chromium trusting the bridge's server key only."""
    from tests.test_viz_web import chromium_trusting

    with chromium_trusting(bridge.web.creds.cert) as b:
        yield b


@needs_chromium
@pytest.mark.timeout(120)
def test_a_person_answers_on_the_page_and_the_study_side_gets_exactly_those_answers(
    make_node, bridge, browser, tmp_path
):
    plan = plan_participant(0, 4, objects=("A",))
    rnd = next(r for r in plan.rounds if r.alpha > 0)
    observer = make_node("observer")
    published: list[SurveyAnswers] = []
    observer.subscribe(Topic.SURVEY_ANSWER, published.append)
    survey = WebSurvey(make_node("study"), plan)
    stop, out = threading.Event(), {}
    asking = threading.Thread(target=lambda: out.update(answers=survey(rnd, [], stop)), daemon=True)
    asking.start()
    context = None
    try:
        assert wait_for(lambda: bridge.desk.view()["state"] == "pending", timeout=10.0)
        req = survey.current
        assert req is not None and bridge.desk.view()["request"]["request_id"] == req.request_id
        ids = [i for i, _ in items_for(rnd.alpha)]
        assert len(ids) == 12

        # an HTTP client: an item missing, a 6, another request's id: refused, naming the item
        answers = {i: 3 for i in ids}
        del answers["sus4"]
        status, reply = post(bridge, body(req.request_id, answers))
        assert status == 400 and reply["items"] == ["sus4"] and "sus4: not answered" in reply["error"]
        status, reply = post(bridge, body(req.request_id, dict({i: 3 for i in ids}, pred2=6)))
        assert status == 400 and reply["items"] == ["pred2"] and "pred2: 6 is not an answer" in reply["error"]
        status, reply = post(bridge, body("P01-r1-notthis", {i: 3 for i in ids}))
        assert status == 400 and "not the survey being asked" in reply["error"]

        # the page
        context = browser.new_context(viewport={"width": 1000, "height": 900})
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(bridge.web.url + "survey")
        page.wait_for_function("() => document.body.dataset.state === 'pending'", timeout=15_000)
        assert page.evaluate("() => document.body.dataset.request") == req.request_id
        who = page.inner_text("#who")
        assert plan.participant in who and f"round {rnd.index}" in who and f"alpha {rnd.alpha:.2f}" in who
        shown = page.eval_on_selector_all(
            "li.item", "els => els.map(e => [e.dataset.item, e.querySelector('legend').textContent])"
        )
        assert shown == [list(x) for x in items_for(rnd.alpha)]  # every item, its text, in order
        labels = page.eval_on_selector_all("li.item[data-item=sus1] label", "els => els.map(e => e.innerText)")
        assert [" ".join(t.split()) for t in labels] == [f"{n} {s}" for n, s in enumerate(SCALE_LABELS, start=1)]

        # submit with nothing answered, then with one left: the page refuses, nothing is sent
        page.click("#submit")
        assert "Please answer every statement" in page.inner_text("#message")
        chosen = {item: n % 5 + 1 for n, item in enumerate(ids)}
        for item in ids[:-1]:
            page.click(f"li[data-item={item}] label:has(input[value='{chosen[item]}'])")
        page.click("#submit")
        assert "12 still needs an answer" in page.inner_text("#message")
        assert page.eval_on_selector_all("li.missing", "els => els.map(e => e.dataset.item)") == [ids[-1]]
        assert bridge.desk.accepted == 0 and asking.is_alive()
        page.click(f"li[data-item={ids[-1]}] label:has(input[value='{chosen[ids[-1]]}'])")
        assert page.is_hidden("#message")  # every statement answered: the reminder goes
        page.wait_for_timeout(1500)  # a poll or two in between: the form keeps what was chosen
        assert page.inner_text("#count") == "12 of 12 answered"
        page.screenshot(path=str(tmp_path / "survey_form.png"), full_page=True)
        page.click("#submit")
        page.wait_for_function("() => document.body.dataset.state === 'answered'", timeout=10_000)
        assert page.is_visible("#thanks") and "Thank you" in page.inner_text("#thanks")
        assert "Waiting for the next survey" in page.inner_text("#thanks")
        page.screenshot(path=str(tmp_path / "survey_thanks.png"))

        asking.join(10.0)
        assert not asking.is_alive()
        assert out["answers"] == chosen and list(out["answers"]) == ids  # exactly the clicks, in order
        assert wait_for(lambda: published, timeout=5.0)
        assert all(p.request_id == req.request_id and p.answers == chosen for p in published)

        # a second submission of the same request is refused; the page stays thankful after polls
        status, reply = post(bridge, body(req.request_id, chosen))
        assert status == 409 and "answered already" in reply["error"]
        page.wait_for_timeout(1200)
        assert page.evaluate("() => document.body.dataset.state") == "answered"
        assert bridge.desk.accepted == 1

        # the next round's survey appears by itself, as a new, empty form
        nxt = plan.rounds[rnd.index + 1]
        asking = threading.Thread(target=lambda: out.update(answers=survey(nxt, [], stop)), daemon=True)
        asking.start()
        page.wait_for_function("() => document.body.dataset.state === 'pending'", timeout=10_000)
        assert page.evaluate("() => document.body.dataset.request") == survey.current.request_id != req.request_id
        assert f"round {nxt.index}" in page.inner_text("#who")
        assert page.inner_text("#count") == f"0 of {len(items_for(nxt.alpha))} answered"
        assert not errors, errors
    finally:
        stop.set()
        asking.join(5.0)
        if context is not None:
            context.close()


# --- the study runner as a process: stop, crash, resume ------------------------------------


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")] if path.exists() else []


@pytest.mark.timeout(180)
def test_the_runner_with_survey_web_records_each_survey_once_across_a_ctrl_c_and_a_crash(
    make_node, stand_in_rig, bridge, rig, endpoint, tmp_path
):
    """Every trial is already completed in the progress file, so the runner goes straight to the
    surveys; the rig's four services are stand-ins here (liveliness and a robot state, which is
    all the runner waits for before it resumes)."""
    plan = plan_participant(3, 1, objects=("A",))
    progress_path = tmp_path / f"{plan.participant}.progress.jsonl"
    progress = Progress.open(progress_path, plan)
    for rnd in plan.rounds:
        progress.add_trial(rnd.index, "A", {"success": True, "failures": 0, "acceptance_pct": 40.0, "alpha": rnd.alpha})
    observer = make_node("observer")
    responses: list[SurveyResponse] = []
    observer.subscribe(Topic.SURVEY, responses.append)
    args = [
        "--rig",
        rig,
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--participant",
        "2",
        "--study-seed",
        "3",
        "--objects",
        "A",
        "--survey",
        "web",
        "--out",
        str(tmp_path),
        "--ready-timeout",
        "30",
    ]
    asked: list[str] = []  # request ids, in the order answered or abandoned

    def pending_round(timeout: float = 30.0) -> dict:
        assert wait_for(
            lambda: (
                bridge.desk.view()["state"] == "pending" and bridge.desk.view()["request"]["request_id"] not in asked
            ),
            timeout=timeout,
        )
        req = bridge.desk.view()["request"]
        asked.append(req["request_id"])
        return req

    def answer(req: dict) -> dict[str, int]:
        answers = {item["id"]: (req["round"] + n) % 5 + 1 for n, item in enumerate(req["items"])}
        status, reply = post(bridge, body(req["request_id"], answers))
        assert status == 200 and reply["ok"], reply
        return answers

    given: dict[int, dict[str, int]] = {}
    with spawned("services.study", *args) as first:
        req = pending_round()
        assert req["round"] == 0 and len(req["items"]) == 10  # alpha 0: SUS only
        given[0] = answer(req)
        req = pending_round()
        assert req["round"] == 1
        assert wait_for(lambda: any(r["kind"] == "survey" for r in _lines(progress_path)), timeout=5.0)
        first.send_signal(signal.SIGINT)  # Ctrl-C while round 1's survey waits
        assert first.wait(10) == 0
        log = first.stderr.read().decode()
    assert "stopped; run again to resume" in log, log[-2000:]
    assert [r["round"] for r in _lines(progress_path) if r["kind"] == "survey"] == [0]

    with spawned("services.study", *args) as second:
        req = pending_round()
        assert req["round"] == 1 and req["request_id"] != asked[-2]  # re-asked, a new request id
        given[1] = answer(req)
        req = pending_round()
        assert req["round"] == 2
        second.send_signal(signal.SIGKILL)  # a crash while round 2's survey waits
        second.wait(10)
    assert [r["round"] for r in _lines(progress_path) if r["kind"] == "survey"] == [0, 1]

    with spawned("services.study", *args) as third:
        for expected_round in (2, 3):
            req = pending_round()
            assert req["round"] == expected_round and len(req["items"]) == 12
            given[expected_round] = answer(req)
        assert third.wait(30) == 0, third.stderr.read().decode()[-2000:]
        log = third.stderr.read().decode()
    assert f"{plan.participant}: complete" in log, log[-2000:]

    surveys = [r for r in _lines(progress_path) if r["kind"] == "survey"]
    assert [r["round"] for r in surveys] == [0, 1, 2, 3]  # each once, in order
    assert {r["round"]: r["answers"] for r in surveys} == given
    assert all(list(r["answers"]) == [i for i, _ in items_for(plan.rounds[r["round"]].alpha)] for r in surveys)
    expected = {(rnd, item): value for rnd, answers in given.items() for item, value in answers.items()}
    assert wait_for(lambda: len(responses) >= len(expected), timeout=5.0)
    time.sleep(0.2)
    assert sorted((r.round, r.item) for r in responses) == sorted(expected)  # none twice, none missing
    assert all(
        r.response == expected[(r.round, r.item)]
        and not r.simulated
        and r.participant == plan.participant
        and r.condition == plan.condition
        and r.alpha == plan.rounds[r.round].alpha
        for r in responses
    )


# --- the recorder ------------------------------------------------------------------------------


def test_the_recorder_records_the_survey_request_and_answer_topics(tmp_path):
    from services.recorder.read import messages
    from services.recorder.recording import Recorder, channel_of
    from services.recorder.segments import create_segment

    req = msgspec.structs.replace(request(), seq=3, stamp_ns=123)
    ans = SurveyAnswers(
        request_id=req.request_id, participant="P05", round=2, answers=full(req, 4), seq=1, stamp_ns=456
    )
    path, n, f = create_segment(tmp_path, "S1")
    rec = Recorder(f, "survey", "S1", n)
    rec.on_sample(keys.key("survey", Topic.SURVEY_REQUEST), codec.encode(req), time.time_ns())
    rec.on_sample(keys.key("survey", Topic.SURVEY_ANSWER), codec.encode(ans), time.time_ns())
    rec.finish()
    assert rec.undecodable == 0
    got = {r.topic: msg for r, msg in messages([path])}
    assert got[channel_of(Topic.SURVEY_REQUEST)] == req and got[channel_of(Topic.SURVEY_ANSWER)] == ans
