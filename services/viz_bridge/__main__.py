"""python -m services.viz_bridge: the assistant's intent as holograms, for a headset and a desktop.

Publishes the goal sphere, ghost grippers and instruction letter of the participant's condition
on sc/<rig>/viz/holograms (changes, plus a keyframe every second) and the headset registration
on sc/<rig>/viz/anchor; serves the rig in 3-D to the Foxglove app (WebSocket) and to a browser or
a HoloLens 2 (HTTPS + WebXR reference client); shows the study's post-round surveys on its
/survey page (python -m services.study --survey web), the participant's tutorial on /tutorial and
the experimenter's console on /experimenter (its URL, with the token kept in --state-dir, is
printed at start). See services/viz_bridge/node.py.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from common.keys import Topic
from common.runtime import service_main
from common.scene import resolve_scene
from common.service import Node
from common.session import SessionOptions

NAME = "viz_bridge"
#: Without --scene, how long to ask the rig for its scene before taking the default (s).
SCENE_TIMEOUT_S = 1.0
DEFAULT_STATE_DIR = Path.home() / ".local" / "state" / "sc-rig" / NAME

log = logging.getLogger(f"sc.{NAME}")


def add_args(p: argparse.ArgumentParser) -> None:
    from services.viz_bridge.config import CONDITIONS, VizConfig

    d = VizConfig()
    g = p.add_argument_group("viz bridge")
    g.add_argument(
        "--condition",
        choices=CONDITIONS,
        default=d.condition,
        help=f"visualization condition until a trial says otherwise (default {d.condition})",
    )
    g.add_argument(
        "--scene", metavar="FILE", help="scene TOML (default: ask the rig, else the project's default scene)"
    )
    g.add_argument(
        "--keyframe-hz",
        type=float,
        default=d.keyframe_hz,
        help=f"full hologram keyframes per second, for late joiners (default {d.keyframe_hz:g})",
    )
    g.add_argument(
        "--lockstep",
        action="store_true",
        help="lockstep rig: publish the changes of every plan (empty when nothing changed) marked with "
        "the state it answers, for the simulated operator to wait on; no wall-clock plan timeout",
    )
    g.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the viewers' servers listen on; 0.0.0.0 (or the machine's LAN address) for a "
        "headset (default 127.0.0.1)",
    )
    g.add_argument(
        "--foxglove-port",
        type=int,
        default=8765,
        help="Foxglove WebSocket port; 0 picks a free one, -1 turns it off (default 8765)",
    )
    g.add_argument(
        "--https-port",
        type=int,
        default=8443,
        help="HTTPS port of the headset and browser client; 0 picks a free one, -1 turns it off (default 8443)",
    )
    g.add_argument("--cert", metavar="PEM", help="server certificate (default: made by the bridge's own local CA)")
    g.add_argument("--key", metavar="PEM", help="private key of --cert")
    g.add_argument(
        "--state-dir",
        metavar="DIR",
        default=str(DEFAULT_STATE_DIR),
        help="where the local CA, the server certificate and the headset registration are kept "
        "(default ~/.local/state/sc-rig/viz_bridge)",
    )


@contextmanager
def _listening(flag: str, host: str, port: int) -> Iterator[None]:
    """A viewer that cannot listen is a bad setting: name the flag (exit 2), no traceback."""
    try:
        yield
    except OSError as exc:
        raise ValueError(
            f"{flag}: cannot listen on {host}:{port} ({exc.strerror or exc}); "
            "allowed: a free port, 0 for any free one, -1 to turn this viewer off"
        ) from exc


def run(args: argparse.Namespace, opts: SessionOptions, stop: threading.Event) -> None:
    from services.viz_bridge.config import VizConfig
    from services.viz_bridge.holograms import IntentHolograms
    from services.viz_bridge.node import VizNode

    config = VizConfig(condition=args.condition, keyframe_hz=args.keyframe_hz)
    for name in ("foxglove_port", "https_port"):
        if not -1 <= getattr(args, name) <= 65535:
            raise ValueError(f"{name.replace('_', '-')}: {getattr(args, name)} is outside [-1, 65535]")
    if bool(args.cert) != bool(args.key):
        raise ValueError("cert: --cert and --key go together")
    state_dir = Path(args.state_dir).expanduser()
    with Node(NAME, opts) as node:
        scene = resolve_scene(node, args.scene, SCENE_TIMEOUT_S, stop)
        viewers: list = []
        holder: dict = {}
        web = None
        try:
            if args.foxglove_port >= 0:
                from services.viz_bridge.foxglove_view import FoxgloveView

                with _listening("foxglove-port", args.host, args.foxglove_port):
                    viewers.append(FoxgloveView(args.host, args.foxglove_port))
            if args.https_port >= 0:
                from services.viz_bridge.web_view import WebView

                pads = node.publisher(Topic.PAD_STATE)  # the participant's pad, for input --source browser
                with _listening("https-port", args.host, args.https_port):
                    web = WebView(
                        args.host,
                        args.https_port,
                        state_dir,
                        lambda pose: holder["viz"].set_anchor(pose),
                        cert=Path(args.cert) if args.cert else None,
                        key=Path(args.key) if args.key else None,
                        on_pad=pads.put,
                    )
                    viewers.append(web)
            viz = holder["viz"] = VizNode(
                node,
                IntentHolograms(scene, config),
                viewers,
                anchor_file=state_dir / "anchor.json",
                survey=web.survey if web is not None else None,
                lockstep=args.lockstep,
                session=web.session if web is not None else None,
                console=web.console if web is not None else None,
            )
        except BaseException:  # e.g. a port in use: release whatever viewer did start
            for viewer in viewers:
                viewer.close()
            raise
        for viewer in viewers:
            # One line each, on its own: what to open (rig demo relays these lines).
            print(f"viz_bridge: open {viewer.url}", flush=True)
        if web is not None:
            print(f"viz_bridge: experimenter console {web.console_url}", flush=True)
            log.info("study surveys (python -m services.study --survey web) at %ssurvey", web.url)
        log.info("holograms for condition %s on scene %r", config.condition, scene.name)
        viz.run(stop)


if __name__ == "__main__":
    sys.exit(service_main(NAME, __doc__.split("\n\n")[0], add_args, run))
