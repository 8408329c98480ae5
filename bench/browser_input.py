"""Latency from an axis change on the page to the first UserCommand on input/user_command that
reflects it, beside the PadState on input/pad_state of the same change (the page's loop, its wss
and the viz bridge: everything before the input service) measured by the same subscriber in the
same run. Target (issue 21): p99 under 20 ms.

Real processes (robot_sim, viz_bridge, ``input --source browser``) and Debian's chromium with a
scripted standard-mapping pad on the headset page (the Gamepad API replaced, as in
tests/test_viz_web.py): the left stick flips between full up (+x at the speed limit) and rest,
``--changes`` times at random gaps, so the change falls at every phase of the page's 16 ms loop
and of the input service's timer.

Clocks: the change is stamped in the page (``performance.timeOrigin + performance.now()``, epoch
ms, in the same task that moves the stick) and the arrivals here with ``time.time_ns()``: both
are this machine's wall clock, so no CDP round trip is counted. The page's stamp is checked to
fall between this script's stamps before and after the ``page.evaluate`` that moved the stick
(the bracket); a stamp outside it would mean the clocks disagree and is reported.

    .venv/bin/python bench/browser_input.py [--changes 200]
"""

from __future__ import annotations

import argparse
import random
import shutil
import sys
import tempfile
import time
from typing import Any
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.table import Row, number  # noqa: E402
from common.keys import Topic  # noqa: E402
from common.service import Node  # noqa: E402
from common.session import SessionOptions  # noqa: E402
from rig.launcher import RigProcesses, free_port  # noqa: E402
from services.input.mapping import load_mapping  # noqa: E402
from services.viz_bridge.certs import spki_sha256  # noqa: E402
from tests.test_viz_web import SCRIPTED_PAD  # noqa: E402  (a standard-mapping pad the script moves)

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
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
#: Moves the stick and returns when, on the wall clock (epoch ms), in the same task.
FLIP = "(v) => { window.__pad.axes[1] = v; return performance.timeOrigin + performance.now(); }"
#: The pad loop alone in a page of the bridge's origin (its 404 page), on the bridge's wss: the
#: participant page's case, with no three.js scene rendering on the thread that reads the pad.
BARE = """async (url) => {
  const { startPadLoop } = await import('/pad.js');
  const ws = new WebSocket(url);
  await new Promise((ok, bad) => { ws.onopen = ok; ws.onerror = bad; });
  window.__loop = startPadLoop((m) => ws.readyState === 1 && (ws.send(JSON.stringify(m)), true), 'participant');
}"""
#: Which page, in the table's words.
PAGES = {"headset": "the headset page (three.js on swiftshader)", "bare": "a page with the pad loop only"}
#: Records the gaps between the firings of a 16 ms interval, as the pad loop's own timer sees them.
GAPS = """() => { window.__gaps = []; let last = performance.now();
  setInterval(() => { const t = performance.now(); window.__gaps.push(t - last); last = t; }, 16); }"""
TARGET_MS = 20.0
VIEW = (640, 480)


class Watch:
    """input/user_command and input/pad_state as this process sees them, on its wall clock."""

    def __init__(self, node: Node) -> None:
        self.commands: list[tuple[int, float]] = []  # (arrival ns, twist x)
        self.pads: list[tuple[int, float, float]] = []  # (arrival ns, axis 1, the page's read time ms)
        node.subscribe(
            Topic.USER_COMMAND, lambda c: self.commands.append((time.time_ns(), c.twist[0])), only_from="input"
        )
        node.subscribe(
            Topic.PAD_STATE,
            lambda p: self.pads.append((time.time_ns(), p.axes[1], p.timestamp_ms)),
            only_from="viz_bridge",
        )


def flips(page, watch: Watch, changes: int, speed: float, rng: random.Random) -> dict[str, object]:
    """Flip the scripted stick ``changes`` times (after 10 to warm up); ms from each flip to its
    UserCommand ("command"), its PadState ("pad_state") and the page's loop reading it ("read");
    page stamps outside this script's bracket ("outside"), flips that reached nothing ("missed");
    the gaps between a 16 ms interval's firings in the page meanwhile ("gaps")."""
    out: dict[str, Any] = {"command": [], "pad_state": [], "read": [], "outside": 0, "missed": 0}
    origin_ms = page.evaluate("() => performance.timeOrigin")  # the scripted pad's timestamps are performance.now()
    end = time.monotonic() + 30
    while not any(x == 0.0 for _, x in watch.commands[-5:]) and time.monotonic() < end:
        time.sleep(0.05)  # the input service hears the page: commands at rest
    value = 0.0
    page.evaluate(GAPS)
    for i in range(changes + 10):
        value = -1.0 if value == 0.0 else 0.0
        want = speed if value == -1.0 else 0.0
        nc, npd = len(watch.commands), len(watch.pads)
        before = time.time_ns()
        stamp = int(page.evaluate(FLIP, value) * 1e6)
        after = time.time_ns()
        deadline = time.monotonic() + 1.0
        cmd = pad = None
        while (cmd is None or pad is None) and time.monotonic() < deadline:
            time.sleep(0.0005)
            cmd = next((t for t, x in watch.commands[nc:] if t >= stamp and abs(x - want) < 1e-9), None)
            pad = next(((t, r) for t, x, r in watch.pads[npd:] if t >= stamp and x == value), None)
        if i >= 10:
            if cmd is None or pad is None:
                out["missed"] += 1
            else:
                out["command"].append((cmd - stamp) / 1e6)
                out["pad_state"].append((pad[0] - stamp) / 1e6)
                out["read"].append(origin_ms + pad[1] - stamp / 1e6)
                out["outside"] += not before - 1_000_000 <= stamp <= after + 1_000_000
        time.sleep(rng.uniform(0.06, 0.12))  # spaced, at a random phase of the page's and input's loops
    out["gaps"] = page.evaluate("() => window.__gaps")
    if not out["command"]:
        raise RuntimeError(f"no change reached input/user_command ({out['missed']} missed)")
    return out


def measure(changes: int, rate_hz: float = 50.0) -> dict[str, dict[str, Any]]:
    """``flips`` on each page of PAGES, one after the other, on one rig and one browser; the
    headset page's frame rate meanwhile as its "fps"."""
    from playwright.sync_api import sync_playwright

    speed = load_mapping("dualshock4").linear_speed
    rng = random.Random(21)
    results: dict[str, dict[str, object]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        extra = {
            "viz_bridge": ["--foxglove-port", "-1", "--https-port", "0", "--state-dir", f"{tmp}/state"],
            "input": ["--source", "browser", "--rate", str(rate_hz)],
        }
        with (
            RigProcesses(
                rig=f"padbench{free_port()}",
                services=("robot_sim", "viz_bridge", "input"),
                extra=extra,
                log_dir=Path(tmp),
            ) as procs,
            Node(
                "bench", SessionOptions(rig=procs.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
            ) as node,
        ):
            watch = Watch(node)
            urls = [u for u in procs.viz_urls(timeout=30.0) if u.startswith("https://")]
            if not urls:
                raise RuntimeError(f"the viz bridge gave no https URL:\n{procs.tail('viz_bridge')}")
            cert = Path(tmp) / "state" / "tls" / "server.crt"
            with sync_playwright() as pw:
                browser = pw.chromium.launch(
                    executable_path=CHROMIUM,
                    headless=True,
                    args=CHROMIUM_ARGS + [f"--ignore-certificate-errors-spki-list={spki_sha256(cert)}"],
                )
                try:
                    for kind in PAGES:
                        context = browser.new_context(viewport={"width": VIEW[0], "height": VIEW[1]})
                        context.add_init_script(SCRIPTED_PAD)
                        page = context.new_page()
                        if kind == "headset":
                            page.goto(urls[0])
                            page.wait_for_function("() => window.__rig && window.__rig.connected()", timeout=30_000)
                            frames0, t0 = page.evaluate("() => window.__rig.frames()"), time.monotonic()
                        else:
                            page.goto(urls[0] + "no-such-page")
                            page.evaluate(BARE, urls[0].replace("https://", "wss://") + "ws")
                        results[kind] = flips(page, watch, changes, speed, rng)
                        if kind == "headset":
                            results[kind]["fps"] = (page.evaluate("() => window.__rig.frames()") - frames0) / (
                                time.monotonic() - t0
                            )
                        context.close()
                finally:
                    browser.close()
    return results


def _pct(x: list[float]) -> dict[str, float]:
    a = np.array(x)
    return {
        "p50": float(np.percentile(a, 50)),
        "p95": float(np.percentile(a, 95)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def missing() -> str | None:
    """What this part needs and the machine lacks (bench/suite.py then skips it)."""
    return None if Path(CHROMIUM).exists() else f"no chromium at {CHROMIUM} (apt-get install -y chromium)"


def run(quick: bool) -> list[Row]:
    """The suite's rows: page axis change -> UserCommand, p50 and p99, on each page, beside the
    PadState of the same changes."""
    results = measure(40 if quick else 200)
    rows = []
    for kind, where in PAGES.items():
        m = results[kind]
        cmd, pad = _pct(m["command"]), _pct(m["pad_state"])
        for q in ("p50", "p99"):
            rows.append(
                Row(
                    f"page axis change -> UserCommand, {where}, {q}",
                    cmd[q],
                    "ms",
                    target=TARGET_MS if q == "p99" else None,
                    baseline=f"PadState on input/pad_state {q} {number(pad[q])} ms; x{number(cmd[q] / pad[q])}",
                    note=f"chromium, scripted pad -> wss -> viz_bridge -> input --source browser, processes; "
                    f"n = {len(m['command'])}",
                )
            )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--changes", type=int, default=200, help="axis changes to time on each page (default 200)")
    ap.add_argument("--rate", type=float, default=50.0, help="input's --rate, Hz (default 50)")
    args = ap.parse_args()
    results = measure(args.changes, args.rate)
    line = lambda d: "   ".join(f"{k} {v:6.2f} ms" for k, v in d.items())  # noqa: E731
    print(
        f"page axis change -> first UserCommand reflecting it, {args.changes} changes a page, "
        f"input --rate {args.rate:g} Hz, loopback"
    )
    for kind, where in PAGES.items():
        m = results[kind]
        cmd, pad, read = _pct(m["command"]), _pct(m["pad_state"]), _pct(m["read"])
        print(
            f"{where} ({len(m['command'])} timed, {m['missed']} missed"
            + (f"; it rendered {m['fps']:.0f} frames a second meanwhile" if "fps" in m else "")
            + "):"
        )
        print(f"  UserCommand on input/user_command: {line(cmd)}")
        print(f"  PadState on input/pad_state:       {line(pad)}")
        print(f"    the page's loop reading the pad: {line(read)}")
        print(f"  a 16 ms interval in the page fired every {line(_pct(m['gaps']))}")
        print(
            f"  input's own share at p50 {cmd['p50'] - pad['p50']:.2f} ms; command / pad_state "
            f"p50 x{cmd['p50'] / pad['p50']:.2f}, p99 x{cmd['p99'] / pad['p99']:.2f}; "
            f"page stamps outside this script's bracket (+-1 ms): {m['outside']}"
        )
        print(f"  target p99 < {TARGET_MS:g} ms: {'met' if cmd['p99'] < TARGET_MS else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
