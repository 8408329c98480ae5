"""Latency from a Belief crossing 0.5 to the goal sphere: on zenoh (the HologramScene that adds it)
and on a headset's WebSocket (the frame the wss client receives), beside the raw zenoh one-way
latency of the same run. Target: p99 under one headset frame (16.7 ms) on loopback.

Every node runs in this process on its own zenoh session through a loopback router, so one
clock times every hop: a stand-in robot_sim publishes states at 100 Hz and a stand-in inference
publishes the Beliefs; the real arbiter (real time) turns a Belief above 0.5 into an AssistPlan
with a target, and the real viz bridge (with its HTTPS/wss viewer) into the sphere. The arbiter
publishes a plan when a state or user command arrives, so the path includes waiting for the next
100 Hz state (0-10 ms): that is the rig's real behaviour, not overhead of this script.

    .venv/bin/python bench/viz_latency.py [--samples 300]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import ssl
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.table import Row, number  # noqa: E402
from common.keys import Topic  # noqa: E402
from common.messages import Belief, HologramScene, RobotState, UserCommand  # noqa: E402
from common.scene import grasp_ids, load_scene  # noqa: E402
from common.service import Node  # noqa: E402
from common.session import SessionOptions  # noqa: E402
from rig.launcher import free_port  # noqa: E402
from services.arbiter.arbiter import Arbiter  # noqa: E402
from services.arbiter.node import ArbiterNode  # noqa: E402
from services.viz_bridge.config import VizConfig  # noqa: E402
from services.viz_bridge.holograms import IntentHolograms  # noqa: E402
from services.viz_bridge.node import VizNode  # noqa: E402
from services.viz_bridge.web_view import WebView  # noqa: E402

SCENE = load_scene()
GRASPS = grasp_ids(SCENE)
GOALS = [o.id for o in SCENE.objects]


def belief(p_b: float) -> Belief:
    """A belief with goal B at ``p_b`` and the rest spread evenly."""
    rest = (1.0 - p_b) / (len(GOALS) - 1)
    goal_p = [p_b if g == "B" else rest for g in GOALS]
    grasp_p = [
        goal_p[GOALS.index(gid.split("/")[0])] / sum(1 for x in GRASPS if x.split("/")[0] == gid.split("/")[0])
        for gid in GRASPS
    ]
    return Belief(
        grasp_ids=GRASPS,
        grasp_probabilities=grasp_p,
        goal_ids=GOALS,
        goal_probabilities=goal_p,
        most_likely_goal="B" if p_b >= rest else "A",
        inferred_goal="B" if p_b > 0.5 else None,
    )


def pct(a: list[float]) -> str:
    x = np.array(a) * 1e3
    return (
        f"p50 {np.percentile(x, 50):6.2f} ms   p99 {np.percentile(x, 99):6.2f} ms   "
        f"max {x.max():6.2f} ms   (n={x.size})"
    )


class WssClient:
    """A headset's WebSocket, in its own thread: records when a frame adding the sphere arrives."""

    def __init__(self, url: str, ca: Path) -> None:
        self.url, self.ca = url.replace("https://", "wss://") + "ws", ca
        self.sphere_at: list[float] = []
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError(f"no WebSocket connection to {self.url}")

    async def _run(self) -> None:
        import aiohttp

        ctx = ssl.create_default_context(cafile=str(self.ca))
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(self.url, ssl=ctx) as ws:
                self._ready.set()
                while not self._stop.is_set():
                    try:
                        msg = await ws.receive(timeout=0.2)
                    except asyncio.TimeoutError:
                        continue
                    if msg.type != aiohttp.WSMsgType.TEXT:
                        break
                    if '"goal"' not in msg.data:
                        continue
                    data = json.loads(msg.data)
                    if (
                        data.get("type") == "holograms"
                        and not data.get("keyframe")
                        and any(h["ns"] == "goal" and h.get("action", "add") == "add" for h in data["scene"]["items"])
                    ):
                        self.sphere_at.append(time.perf_counter())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def measure(samples: int) -> dict[str, list[float]]:
    """Seconds from each Belief crossing to the sphere on zenoh ("zenoh") and on the headset's
    wss frame ("wss"), and the raw zenoh one-way latency of the same run ("raw")."""
    rig = f"vizbench{free_port()}"
    hub = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    nodes: list[Node] = []

    def node(name: str, **kw) -> Node:
        n = Node(name, SessionOptions(rig=rig, connect=(hub,), **kw))
        nodes.append(n)
        return n

    with Node("router", SessionOptions(rig=rig, mode="router", listen=(hub,))), tempfile.TemporaryDirectory() as tmp:
        arbiter = ArbiterNode(node("arbiter"), Arbiter(SCENE))
        viewer = WebView("127.0.0.1", 0, Path(tmp), lambda pose: None)
        viz = VizNode(node("viz_bridge"), IntentHolograms(SCENE, VizConfig(condition="goal")), [viewer])
        inference = node("inference")
        inference.announce()  # the arbiter assists only while inference is alive
        sim = node("robot_sim")
        threads = [
            threading.Thread(target=arbiter.serve, args=(stop,), daemon=True),
            threading.Thread(target=viz.run, args=(stop,), daemon=True),
        ]

        def states() -> None:
            pub, k = sim.publisher(Topic.ROBOT_STATE), 1
            while not stop.is_set():
                pub.put(RobotState(stamp_ns=k * 10_000_000, tick=k, gripper_pose=SCENE.start_pose))
                k += 1
                stop.wait(0.01)

        threads.append(threading.Thread(target=states, daemon=True))
        for t in threads:
            t.start()

        holograms = node("headset")
        zenoh_at: list[float] = []

        def on_holograms(msg: HologramScene) -> None:
            if any(h.ns == "goal" and h.action == "add" for h in msg.items) and not any(
                h.action == "deleteall" for h in msg.items
            ):
                zenoh_at.append(time.perf_counter())

        holograms.subscribe(Topic.HOLOGRAMS, on_holograms)
        wss = WssClient(viewer.url, Path(tmp) / "tls" / "ca.crt")
        beliefs = inference.publisher(Topic.BELIEF)
        assert beliefs.wait_matched()
        time.sleep(0.5)
        to_zenoh, to_wss = [], []
        for i in range(samples + 10):
            beliefs.put(belief(0.3))  # below 0.5: no target, the sphere goes
            time.sleep(0.05)
            nz, nw = len(zenoh_at), len(wss.sphere_at)
            t0 = time.perf_counter()
            beliefs.put(belief(0.9))  # the crossing
            end = t0 + 1.0
            while (len(zenoh_at) == nz or len(wss.sphere_at) == nw) and time.perf_counter() < end:
                time.sleep(0.0002)
            if i >= 10 and len(zenoh_at) > nz and len(wss.sphere_at) > nw:  # the first 10 warm up
                to_zenoh.append(zenoh_at[nz] - t0)
                to_wss.append(wss.sphere_at[nw] - t0)
            time.sleep(0.03)

        # The raw zenoh one-way latency between two of this run's sessions, through the same router.
        ping, pong = node("ping"), node("pong")
        got: list[float] = []
        pong.subscribe(Topic.BENCH_PING, lambda _m: got.append(time.perf_counter()))
        pub = ping.publisher(Topic.BENCH_PING)
        assert pub.wait_matched()
        raw = []
        for i in range(samples + 10):
            n = len(got)
            t0 = time.perf_counter()
            pub.put(UserCommand(source="bench"))
            while len(got) == n and time.perf_counter() < t0 + 1.0:
                time.sleep(0.0001)
            if i >= 10 and len(got) > n:
                raw.append(got[n] - t0)
            time.sleep(0.005)

        stop.set()
        wss.close()
        for t in threads:
            t.join(5.0)
        for peer in reversed(nodes):
            peer.close()

    if not to_zenoh or not to_wss or not raw:
        raise RuntimeError(f"too few samples: {len(to_zenoh)} on zenoh, {len(to_wss)} on wss, {len(raw)} raw")
    return {"zenoh": to_zenoh, "wss": to_wss, "raw": raw}


#: One headset frame at 60 Hz (ms): the sphere should show in the frame after the belief crossed.
TARGET_MS = 16.7


def run(quick: bool) -> list[Row]:
    """The suite's rows: belief -> sphere on zenoh and on the headset's wss frame, p50 and p99,
    beside the raw zenoh one-way latency of the same run."""
    m = {k: np.array(v) * 1e3 for k, v in measure(60 if quick else 300).items()}
    rows = []
    for key, where in (("zenoh", "HologramScene on zenoh"), ("wss", "the headset's wss frame")):
        for q in (50, 99):
            v, z = float(np.percentile(m[key], q)), float(np.percentile(m["raw"], q))
            rows.append(
                Row(
                    f"Belief crossing 0.5 -> goal sphere, {where}, p{q}",
                    v,
                    "ms",
                    target=TARGET_MS if key == "wss" else None,
                    baseline=f"raw zenoh one-way p{q} {number(z)} ms; x{number(v / z)}",
                    note=f"real arbiter + viz bridge, 100 Hz states, one process; n = {len(m[key])}",
                )
            )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=300, help="crossings to time (default 300)")
    args = ap.parse_args()
    m = measure(args.samples)
    to_zenoh, to_wss, raw = m["zenoh"], m["wss"], m["raw"]
    print(f"Belief crossing 0.5 -> goal sphere, {args.samples} crossings, 100 Hz states, loopback")
    print(f"  on zenoh (viz/holograms):   {pct(to_zenoh)}")
    print(f"  on the headset's wss frame: {pct(to_wss)}")
    print(f"  raw zenoh one-way (same run): {pct(raw)}")
    print(
        f"  ratio wss / raw at p50: {np.percentile(to_wss, 50) / np.percentile(raw, 50):.1f}x; "
        f"target p99 < 16.7 ms: {'met' if np.percentile(to_wss, 99) < 16.7e-3 else 'NOT met'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
