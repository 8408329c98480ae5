"""The headset and browser client in a real browser: Debian's chromium, driven by Playwright,
opens the page over HTTPS from a running bridge (VizNode + WebView over in-process zenoh) fed a
scripted episode, and the assertions read the three.js scene graph.

- the goal sphere sits at the goal object, the ghosts at the remaining keypoints, the overlay
  says who is instructed and what is inferred; a passed keypoint's ghost goes; trial_end clears;
- in an emulated see-through headset (iwer, ``?emulate=hololens``) the XR session starts with
  an additive blend mode, the arm is depth-only, and the registration done with the emulated
  controller reaches the bridge (``viz/anchor``) and survives a reload.

Screenshots go to pytest's tmp_path (their paths are printed). The browser trusts exactly the
bridge's server key (``--ignore-certificate-errors-spki-list``), not every certificate.
"""

from __future__ import annotations

import math
import shutil
import ssl
import threading
import time
import urllib.error
import urllib.request
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Literal

import msgspec
import pytest
from playwright.sync_api import sync_playwright

from common.keys import Topic
from common.messages import AnchorTransform, AssistPlan, Belief, RobotCommand, RobotState, TrialEvent
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from services.robot_sim.sim import ArmSim
from services.viz_bridge.certs import spki_sha256
from services.viz_bridge.holograms import IntentHolograms
from services.viz_bridge.node import VizNode
from services.viz_bridge.web_view import NODE_MODULES, WebView
from tests.conftest import wait_for

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(
    not Path(CHROMIUM).exists(),
    reason="no Debian chromium (/usr/bin/chromium): the set-up installs it with `apt-get install -y chromium`",
)

SCENE = load_scene()
OBJECTS = {o.id: o for o in SCENE.objects}
B_FRONT = [k.pose for g in OBJECTS["B"].grasps if g.id == "front" for k in g.keypoints]
MM = 1e-3
CHROMIUM_ARGS = [
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def three(p) -> tuple[float, float, float]:
    """A base_link point in three.js's world on the desktop (the base_link group turns z up to
    y: (x, y, z) -> (x, z, -y))."""
    return (p[0], p[2], -p[1])


def close(a, b, tol: float = MM) -> bool:
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


@pytest.fixture(scope="module", autouse=True)
def _node_modules():
    assert (NODE_MODULES / "three" / "package.json").is_file() and (NODE_MODULES / "iwer" / "package.json").is_file(), (
        f"{NODE_MODULES} lacks three or iwer: run `npm ci` in the repository root (the set-up does)"
    )


@pytest.fixture
def bridge(make_node, tmp_path):
    """A VizNode with a WebView on a free loopback port, its run loop in a thread."""
    holder: dict[str, VizNode] = {}
    web = WebView("127.0.0.1", 0, tmp_path / "state", on_anchor=lambda pose: holder["viz"].set_anchor(pose))
    try:
        viz = VizNode(
            make_node("viz_bridge", announce=False),
            IntentHolograms(SCENE),
            viewers=[web],
            anchor_file=tmp_path / "state" / "anchor.json",
        )
    except BaseException:
        web.close()
        raise
    holder["viz"] = viz
    stop = threading.Event()
    thread = threading.Thread(target=viz.run, args=(stop,), daemon=True)
    thread.start()
    yield SimpleNamespace(viz=viz, web=web)
    stop.set()
    thread.join(5.0)
    web.close()
    assert not thread.is_alive()


class Episode:
    """The rig around the bridge, scripted: a study node announcing trials, a real ArmSim
    stepping toward B and publishing its states, an arbiter publishing ``self.plan`` and an
    inference publishing a belief, all every 50 ms from one thread."""

    def __init__(self, make_node) -> None:
        node = make_node("stand_in")
        self.trial_pub, self.plan_pub = node.publisher(Topic.TRIAL_EVENT), node.publisher(Topic.ASSIST_PLAN)
        self.state_pub, self.belief_pub = node.publisher(Topic.ROBOT_STATE), node.publisher(Topic.BELIEF)
        self.anchors: list[AnchorTransform] = []
        node.subscribe(Topic.ANCHOR, self.anchors.append)
        self.sim = ArmSim(SCENE)
        self.sim.reset(1)
        self.plan: AssistPlan | None = None
        self.twist = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.belief = Belief(
            grasp_ids=["B/front", "B/left", "A/front"],
            grasp_probabilities=[0.7, 0.13, 0.17],
            goal_ids=["A", "B"],
            goal_probabilities=[0.17, 0.83],
            most_likely_goal="B",
            inferred_goal="B",
            trial_id=1,
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            state = self.sim.step(RobotCommand(twist=self.twist, stamp_ns=self.sim.time_ns)).state
            self.state_pub.put(state)
            if self.plan is not None:
                self.plan_pub.put(self.plan)
                self.belief_pub.put(self.belief)
            self._stop.wait(0.05)

    def trial(self, kind: Literal["trial_start", "trial_end"]) -> None:
        self.trial_pub.put(
            TrialEvent(
                kind=kind,
                trial_id=1,
                object="B",
                condition="goal+trajectory",
                alpha=0.5,
                success=True if kind == "trial_end" else None,
            )
        )

    @staticmethod
    def plan_for_b(passed: int) -> AssistPlan:
        return AssistPlan(
            target_goal="B",
            grasp_ids=["B/front", "B/left"],
            grasp_distribution=[0.84, 0.16],
            most_likely_grasp="B/front",
            remaining_keypoints=B_FRONT[passed:],
            alpha=0.5,
            trial_id=1,
        )

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


@pytest.fixture
def episode(make_node, bridge):
    ep = Episode(make_node)
    yield ep
    ep.stop()


@contextmanager
def chromium_trusting(cert: Path):
    """Debian's chromium, headless, trusting the server key of ``cert`` only."""
    args = CHROMIUM_ARGS + [f"--ignore-certificate-errors-spki-list={spki_sha256(cert)}"]
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=args, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def browser(bridge):
    """Chromium trusting the bridge's server key only."""
    with chromium_trusting(bridge.web.creds.cert) as b:
        yield b


def open_page(browser, url: str):
    context = browser.new_context(viewport={"width": 1100, "height": 720})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(url)
    page.wait_for_function("() => window.__rig && window.__rig.ready() && window.__rig.connected()", timeout=20_000)
    return context, page, errors


def holograms(page) -> dict[str, dict]:
    return {h["name"]: h for h in page.evaluate("() => window.__rig.holograms()")}


def wait_page(page, predicate, timeout: float = 10.0):
    """Poll ``predicate(page)`` in Python until truthy; return its last value."""
    value = None
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate(page)
        if value:
            return value
        time.sleep(0.1)
    return predicate(page)


def test_the_bridge_serves_the_client_and_says_when_three_is_missing(tmp_path, bridge):
    ctx = ssl.create_default_context(cafile=str(bridge.web.creds.ca))  # the bridge's own CA verifies it
    get = lambda path: urllib.request.urlopen(bridge.web.url + path, context=ctx, timeout=5)  # noqa: E731
    with get("") as r:
        page = r.read().decode()
        assert '"three": "/vendor/three/build/three.module.js"' in page and "client.js" in page
    with get("vendor/three/build/three.module.js") as r:
        assert r.headers["Content-Type"].startswith("text/javascript")
    with get("ca.crt") as r:
        assert r.read() == bridge.web.creds.ca.read_bytes()
    for bad in (
        "vendor/three/../../pyproject.toml",
        "vendor/three/%2e%2e/%2e%2e/pyproject.toml",
        "vendor/pip/x.js",
        "nothere.js",
    ):
        with pytest.raises(urllib.error.HTTPError) as err:
            get(bad)
        assert err.value.code in (403, 404)
    missing = WebView("127.0.0.1", 0, tmp_path / "state", on_anchor=lambda pose: None, node_modules=tmp_path / "none")
    try:
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(missing.url + "vendor/three/build/three.module.js", context=ctx, timeout=5)
        assert err.value.code == 503
        assert "npm ci" in err.value.read().decode()
    finally:
        missing.close()


def test_desktop_client_shows_sphere_ghosts_and_overlay_and_clears_them(bridge, episode, browser, tmp_path):
    t0 = time.monotonic()
    b_obj = OBJECTS["B"]
    episode.twist = (0.03, 0.0, -0.02, 0.0, 0.0, 0.0)  # the arm moves: the page draws real link poses
    assert wait_for(lambda: episode.trial("trial_start") or bridge.viz.core.in_trial, timeout=10.0, every=0.1)
    episode.plan = episode.plan_for_b(passed=0)
    assert wait_for(lambda: ("goal", 0) in bridge.viz.core.items, timeout=10.0)

    context, page, errors = open_page(browser, bridge.web.url)
    try:
        shown = wait_page(
            page, lambda p: (h := holograms(p)) and {"goal", "ghost-0", "ghost-1", "ghost-2"} <= set(h) and h
        )
        assert {"goal", "ghost-0", "ghost-1", "ghost-2", "instruction"} <= set(shown), shown.keys()
        # the sphere around B (its centre at B's position, converted from base_link), sized to B
        goal = shown["goal"]
        assert close(goal["position"], three(b_obj.pose.position)), (goal["position"], b_obj.pose.position)
        d = 1.15 * math.sqrt(sum(s * s for s in b_obj.size))
        assert close(goal["scale"], (d, d, d))
        assert goal["visible"]
        # a ghost gripper at each of B's front keypoints
        for i, kp in enumerate(B_FRONT):
            ghost = shown[f"ghost-{i}"]
            assert ghost["kind"] == "gripper" and ghost["visible"]
            assert close(ghost["position"], three(kp.position)), (i, ghost["position"], kp.position)
        assert shown["instruction"]["text"] == "B"
        # the object itself is where the scene says, in the same frame
        assert close(page.evaluate("() => window.__rig.object('object-B').position"), three(b_obj.pose.position))
        # the arm is drawn from the simulator's link poses: the gripper at the latest state's
        # gripper_link, which has moved off the start pose
        # (one evaluate: the page sets both in one handler, so they belong to the same state; two
        # evaluates could straddle a new state while the arm moves)
        state, drawn = page.evaluate("() => [window.__rig.state(), window.__rig.object('gripper').position]")
        gripper_link = dict((n, p) for n, p in state["link_poses"])["gripper_link"]
        assert close(drawn, three(gripper_link[0]))
        assert gripper_link[0][0] > SCENE.start_pose.position[0] + 0.005
        # the overlay
        text = wait_page(page, lambda p: (t := p.evaluate("() => window.__rig.status().text")) and "0.83" in t and t)
        for expected in (
            "instructed B",
            "inferred goal B (p = 0.83)",
            "alpha 0.50",
            "condition goal+trajectory",
            "assistance toward B",
        ):
            assert expected in " ".join(text.split()), text
        shot = tmp_path / "viz_client.png"
        page.wait_for_timeout(300)
        page.screenshot(path=str(shot))
        print(f"\nscreenshot: {shot}")

        # the approach keypoint is passed: its ghost goes, the others stay
        episode.plan = episode.plan_for_b(passed=1)
        after = wait_page(page, lambda p: (h := holograms(p)) and "ghost-0" not in h and h)
        assert {"goal", "ghost-1", "ghost-2"} <= set(after) and "ghost-0" not in after
        assert close(after["ghost-1"]["position"], three(B_FRONT[1].position))

        # trial_end: everything goes (the arbiter's plan keeps coming and is ignored)
        episode.trial("trial_end")
        assert wait_page(page, lambda p: not holograms(p)), holograms(page)
        time.sleep(0.3)
        assert holograms(page) == {}
        assert "instructed –" in " ".join(page.evaluate("() => window.__rig.status().text").split())
        page.screenshot(path=str(tmp_path / "viz_client_after.png"))
        assert not errors, errors
    finally:
        context.close()
    print(f"desktop test took {time.monotonic() - t0:.1f} s")


def look_at(origin, target) -> tuple[float, float, float, float]:
    """The (x, y, z, w) quaternion turning -z (a WebXR pointer's ray) from ``origin`` toward
    ``target``, y up."""
    dx, dy, dz = (t - o for t, o in zip(target, origin))
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    fx, fy, fz = dx / n, dy / n, dz / n
    yaw = math.atan2(-fx, -fz)
    pitch = math.asin(fy)
    cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    # q = q_yaw(about y) * q_pitch(about x)
    return (cy * sp, sy * cp, -sy * sp, cy * cp)


def point(page, target, hand: str = "right", origin=(0.25, 1.4, -0.2)) -> None:
    """Aim the emulated controller's ray at ``target`` (XR world) and let a few frames pass."""
    q = look_at(origin, target)
    page.evaluate(
        """([hand, o, q]) => { const c = window.__rig.xrDevice.controllers[hand];
        c.position.set(o[0], o[1], o[2]); c.quaternion.set(q[0], q[1], q[2], q[3]); }""",
        [hand, list(origin), list(q)],
    )
    frames(page, 4)


def frames(page, n: int) -> None:
    start = page.evaluate("() => window.__rig.frames()")
    page.wait_for_function(f"() => window.__rig.frames() >= {start + n}", timeout=10_000)


def button(page, name: str, value: float, hand: str = "right") -> None:
    page.evaluate(
        "([hand, name, v]) => window.__rig.xrDevice.controllers[hand].updateButtonValue(name, v)", [hand, name, value]
    )
    frames(page, 4)


def base_pose(page) -> tuple[list[float], list[float]]:
    o = page.evaluate("() => window.__rig.object('base_link')")
    return o["position"], o["quaternion"]


def quat_yaw_zup(yaw: float) -> tuple[float, float, float, float]:
    """q_yaw(about y) * q_zup (-90 degrees about x): base_link's orientation for a yaw."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cx, sx = math.cos(-math.pi / 4), math.sin(-math.pi / 4)
    return (cy * sx, sy * cx, -sy * sx, cy * cx)


def same_rotation(a, b, tol: float = 1e-3) -> bool:
    dot = abs(sum(x * y for x, y in zip(a, b)))
    return dot >= 1 - tol


def test_emulated_hololens_starts_additive_xr_and_registers_the_base(bridge, episode, browser, tmp_path):
    t0 = time.monotonic()
    context, page, errors = open_page(browser, bridge.web.url + "?emulate=hololens")
    try:
        assert page.evaluate("() => window.__rig.xrDevice !== null")
        page.wait_for_function("() => document.getElementById('XRButton')?.textContent === 'START XR'", timeout=10_000)
        page.click("#XRButton")
        page.wait_for_function("() => window.__rig.xr.presenting()", timeout=10_000)
        assert page.evaluate("() => window.__rig.xr.blendMode()") == "additive"
        assert page.evaluate("() => window.__rig.xr.mode()") == "immersive-ar"
        assert page.evaluate("() => window.__rig.xr.armColorWrite()") is False  # the real arm hides what is behind it
        reg = page.evaluate("() => window.__rig.registration()")
        assert reg["active"], "no saved registration: it starts by itself"
        frames(page, 3)
        # base_link is drawn at the registration's pose in the XR space
        pos, quat = base_pose(page)
        assert close(pos, (reg["x"], reg["y"], reg["z"])) and same_rotation(quat, quat_yaw_zup(reg["yaw"]))

        # move: select on the virtual base and drag it 0.4 m right, 0.3 m further away
        x0, z0, yaw0 = reg["x"], reg["z"], reg["yaw"]
        point(page, (x0 + 0.05, 0.0, z0))
        button(page, "trigger", 1.0)
        point(page, (x0 + 0.45, 0.0, z0 - 0.3))
        button(page, "trigger", 0.0)
        reg = page.evaluate("() => window.__rig.registration()")
        assert abs(reg["x"] - (x0 + 0.4)) < 0.01 and abs(reg["z"] - (z0 - 0.3)) < 0.01, reg
        assert abs(reg["yaw"] - yaw0) < 1e-6
        # turn: squeeze with the ray on the floor beside the base and sweep 30 degrees about it
        cx, cz = reg["x"], reg["z"]
        r = 0.6
        point(page, (cx + r, 0.0, cz))
        button(page, "squeeze", 1.0)
        turn = math.radians(30)
        point(page, (cx + r * math.cos(turn), 0.0, cz - r * math.sin(turn)))
        button(page, "squeeze", 0.0)
        reg = page.evaluate("() => window.__rig.registration()")
        assert abs(reg["yaw"] - (yaw0 + turn)) < 0.02, reg
        page.screenshot(path=str(tmp_path / "viz_registration.png"))
        print(f"\nscreenshot: {tmp_path / 'viz_registration.png'}")

        # confirm: select the panel
        panel = page.evaluate("() => window.__rig.object('confirm')")
        assert panel["visible"]
        point(page, panel["position"])
        button(page, "trigger", 1.0)
        button(page, "trigger", 0.0)
        reg = page.evaluate("() => window.__rig.registration()")
        assert not reg["active"]
        expected_pos, expected_q = reg["pose"]
        assert close(expected_pos, (x0 + 0.4, 0.0, z0 - 0.3), tol=0.01)
        assert same_rotation(expected_q, quat_yaw_zup(yaw0 + turn), tol=1e-3)

        # the bridge published it on viz/anchor, and kept it
        assert wait_for(lambda: any(close(a.pose.position, expected_pos, 1e-6) for a in episode.anchors), timeout=5.0)
        published = next(a for a in episode.anchors if close(a.pose.position, expected_pos, 1e-6))
        assert same_rotation(published.pose.orientation, expected_q, tol=1e-9)
        assert bridge.viz.anchor is not None and close(bridge.viz.anchor.position, expected_pos, 1e-6)
        saved = msgspec.json.decode((bridge.viz.anchor_file).read_bytes())
        assert close(saved["position"], expected_pos, 1e-6)
        # and the page draws base_link there
        pos, quat = base_pose(page)
        assert close(pos, expected_pos) and same_rotation(quat, expected_q)

        # a reload keeps the registration (localStorage): no registration step in the next session
        page.reload()
        page.wait_for_function("() => window.__rig && window.__rig.ready() && window.__rig.connected()", timeout=20_000)
        kept = page.evaluate("() => window.__rig.anchor()")
        assert kept is not None and close(kept[0], expected_pos, 1e-9) and same_rotation(kept[1], expected_q, 1e-9)
        page.wait_for_function("() => document.getElementById('XRButton')?.textContent === 'START XR'", timeout=10_000)
        page.click("#XRButton")
        page.wait_for_function("() => window.__rig.xr.presenting()", timeout=10_000)
        frames(page, 3)
        assert not page.evaluate("() => window.__rig.registration().active")
        pos, quat = base_pose(page)
        assert close(pos, expected_pos) and same_rotation(quat, expected_q)
        assert not [e for e in errors if "IWER" not in e], errors
    finally:
        context.close()
    print(f"XR test took {time.monotonic() - t0:.1f} s")


def test_a_slow_client_gets_the_newest_state_not_a_backlog(bridge):
    """The fan-out's bounds, without a browser: a client that reads nothing holds one state,
    one status and at most MAX_PENDING hologram messages."""
    from services.viz_bridge import web_view

    web = bridge.web
    fake = web_view._Client(ws=None)  # type: ignore[arg-type]
    done = threading.Event()

    def add() -> None:
        web._clients.add(fake)
        done.set()

    web._loop.call_soon_threadsafe(add)
    assert done.wait(2.0)
    try:
        core = bridge.viz.core
        for i in range(500):
            web.on_status({"trial_id": i})
            web.on_holograms(core.changes([]), keyframe=False)
        for tick in range(200):
            web.on_robot_state(RobotState(tick=tick))
        assert wait_for(lambda: fake.state is not None and '"tick":199' in fake.state, timeout=5.0)
        assert len(fake.pending) <= web_view.MAX_PENDING
        assert fake.status is not None and '"trial_id":499' in fake.status
    finally:
        web._loop.call_soon_threadsafe(web._clients.discard, fake)


def test_pad_snapshots_from_a_page_reach_on_pad_and_bad_ones_are_counted(tmp_path):
    """A page's pad snapshots over the wss (``{"type": "pad", ...}``) reach ``on_pad`` as
    PadStates; one out of PadState's ranges is counted as rejected and never delivered."""
    import asyncio
    import ssl

    import aiohttp

    from common.messages import PadState

    got: list[PadState] = []
    web = WebView("127.0.0.1", 0, tmp_path / "state", on_anchor=lambda pose: None, on_pad=got.append)
    try:
        good = {
            "type": "pad",
            "axes": [0.0, -1.0, 0.5, 0.0],
            "buttons": [1.0] + [0.0] * 16,
            "timestamp_ms": 12.5,
            "page": "participant",
        }
        bad = dict(good, axes=[0.0, -3.0, 0.0, 0.0])

        async def send() -> None:
            ctx = ssl.create_default_context(cafile=str(web.creds.ca))
            async with aiohttp.ClientSession() as session:
                async with session.ws_connect(f"wss://127.0.0.1:{web.port}/ws", ssl=ctx) as ws:
                    await ws.send_json(bad)
                    await ws.send_json(good)
                    await asyncio.sleep(0.3)

        asyncio.run(send())
        assert wait_for(lambda: len(got) == 1, timeout=5.0)
        assert got[0].axes == [0.0, -1.0, 0.5, 0.0] and got[0].buttons[0] == 1.0 and got[0].page == "participant"
        assert web.received_pads == 1 and web.rejected_messages == 1
    finally:
        web.close()


@contextmanager
def input_rig_page(rig: str, tmp_path: Path, init_script: str | None = None):
    """robot_sim, the viz bridge and ``input --source browser`` as processes, the headset page open
    in chromium (with ``init_script``) and connected: (procs, page, the UserCommands seen)."""
    from rig.launcher import RigProcesses

    got: list = []
    (tmp_path / "logs").mkdir()
    extra = {
        "viz_bridge": ["--foxglove-port", "-1", "--https-port", "0", "--state-dir", str(tmp_path / "state")],
        "input": ["--source", "browser"],
    }
    with (
        RigProcesses(
            rig=rig, services=("robot_sim", "viz_bridge", "input"), extra=extra, log_dir=tmp_path / "logs"
        ) as procs,
        Node("watcher", SessionOptions(rig=rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))) as watcher,
    ):
        watcher.subscribe(Topic.USER_COMMAND, got.append)
        urls = [u for u in procs.viz_urls(timeout=30.0) if u.startswith("https://")]
        assert urls, procs.tail("viz_bridge")
        with chromium_trusting(tmp_path / "state" / "tls" / "server.crt") as b:
            context = b.new_context(viewport={"width": 800, "height": 600})
            if init_script:
                context.add_init_script(init_script)
            page = context.new_page()
            page.goto(urls[0])
            page.wait_for_function("() => window.__rig && window.__rig.connected()", timeout=20_000)
            try:
                yield procs, page, got
            finally:
                context.close()


#: A pad in the standard mapping that the test moves (window.__pad), in place of the Gamepad API.
SCRIPTED_PAD = """
window.__pad = { axes: [0, 0, 0, 0], buttons: new Array(17).fill(0) };
navigator.getGamepads = () => [{
  id: 'scripted pad (STANDARD GAMEPAD)', index: 0, connected: true, mapping: 'standard',
  timestamp: performance.now(), axes: window.__pad.axes.slice(),
  buttons: window.__pad.buttons.map((v) => ({ value: v, pressed: v >= 0.5, touched: v > 0 })),
}];
"""


def test_a_scripted_pad_in_the_headset_page_drives_the_input_service(rig, tmp_path):
    """The headset page reads the pad (here a scripted navigator.getGamepads) and sends it over
    the bridge's wss; the viz bridge publishes it; ``input --source browser`` turns it into
    UserCommands: full up on the left stick is +x at the speed limit, Cross switches the mode,
    the stick let go is no input. Separate processes, a real browser."""
    from services.input.mapping import load_mapping

    speed = load_mapping("dualshock4").linear_speed
    with input_rig_page(rig, tmp_path, SCRIPTED_PAD) as (procs, page, got):
        page.evaluate("() => { window.__pad.axes[1] = -1; }")  # left stick full up
        assert wait_for(lambda: any(c.active and c.twist[0] == pytest.approx(speed) for c in got), timeout=15.0), (
            procs.tail("input"),
            page.evaluate("() => window.__rig.pad()"),
            len(got),
            sorted({(c.active, c.twist[0], c.source) for c in got}),
        )
        assert all(c.source == "browser" for c in got)
        page.evaluate("() => { window.__pad.buttons[0] = 1; }")  # Cross down: angular mode
        assert wait_for(lambda: got[-1].mode == "angular" and got[-1].twist[3] == pytest.approx(0.5), timeout=5.0)
        page.evaluate("() => { window.__pad.buttons[0] = 0; window.__pad.axes[1] = 0; }")
        assert wait_for(lambda: not got[-1].active and not any(got[-1].twist), timeout=5.0)
        assert got[-1].mode_switches == 1


def test_the_keyboard_on_the_headset_page_drives_the_input_service(rig, tmp_path):
    """With no pad, the page's keys (services/viz_bridge/web/keys.js) are the pad: 'w' held is
    +x at the speed limit, shift-w the slow fraction of it, released is no input; 'm' switches
    the mode ('w' is then +roll); the page losing focus lets go of a held key. Separate
    processes, a real browser, real key events."""
    from services.input.keyboard import KeyboardConfig
    from services.input.mapping import load_mapping

    ds4 = load_mapping("dualshock4")
    speed, slow = ds4.linear_speed, KeyboardConfig().slow_fraction
    with input_rig_page(rig, tmp_path) as (procs, page, got):
        assert page.evaluate("() => window.__rig.pad().sent") == 0  # no pad, no key yet: the page is silent
        kb = page.keyboard

        def after(action, predicate, timeout=10.0) -> bool:
            n = len(got)
            action()
            return wait_for(lambda: any(predicate(c) for c in got[n:]), timeout=timeout)

        def at_rest(c) -> bool:
            return not c.active and not any(c.twist)

        assert after(lambda: kb.down("w"), lambda c: c.active and c.twist[0] == pytest.approx(speed)), (
            procs.tail("input"),
            page.evaluate("() => window.__rig.pad()"),
            len(got),
        )
        assert all(c.source == "browser" for c in got)
        assert after(lambda: kb.up("w"), at_rest)
        kb.down("Shift")
        assert after(
            lambda: kb.down("w"), lambda c: c.active and c.twist[0] == pytest.approx(slow * speed, abs=speed / 128)
        )
        kb.up("w")
        assert after(lambda: kb.up("Shift"), at_rest)
        assert after(lambda: kb.press("m"), lambda c: c.mode == "angular" and c.mode_switches == 1)
        assert after(
            lambda: kb.down("w"), lambda c: c.twist[3] == pytest.approx(ds4.angular_speed) and not any(c.twist[:3])
        )
        assert after(lambda: page.evaluate("() => window.dispatchEvent(new Event('blur'))"), at_rest)
        assert page.evaluate("() => window.__rig.pad().keys") == []
        kb.up("w")  # its keyup after the blur changes nothing
        assert got[-1].mode == "angular" and got[-1].mode_switches == 1
