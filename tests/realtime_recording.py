"""A participant recorded in real time, as ``rig session`` records a person: the rig's services in
real time (no --lockstep; robot_sim at its own tick, the input service's browser source publishing
a command per pad snapshot), the viz bridge showing the holograms, the real recorder writing the
participant's MCAP, and an orchestrator running the trials. The participant is a ``Pilot``
(tests/pilot.py) of known parameters wearing the headset (the bridge's holograms applied to its
view) and pushing the pad through the bridge's WebSocket in the page's own message format, every
``PAD_PERIOD_S``. The recording's commands name no state: ``rig fit`` takes its real-time path."""

from __future__ import annotations

import asyncio
import json
import ssl
import threading
import time
import uuid
from pathlib import Path

import aiohttp

from common.keys import Topic
from common.messages import Condition, ParticipantInfo
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions
from rig.launcher import RigProcesses, free_port
from rig.study_recorder import Recorder, recorder_ready
from services.input.operator_config import OperatorConfig
from services.input.simulated import SimulatedOperator
from services.study.orchestrator import Orchestrator
from tests.pilot import Pilot

__all__ = ["PAD_PERIOD_S", "record_realtime"]

#: The page's Gamepad API loop sends a snapshot about this often.
PAD_PERIOD_S = 0.016


def _pad_loop(url: str, ca: Path, pilot: Pilot, stop: threading.Event, connected: threading.Event) -> None:
    async def run() -> None:
        async with aiohttp.ClientSession() as http:
            while not stop.is_set():  # the bridge makes its certificates, then listens: until then, again
                try:
                    ws = await http.ws_connect(url, ssl=ssl.create_default_context(cafile=str(ca)))
                    break
                except (aiohttp.ClientError, OSError, ssl.SSLError):
                    await asyncio.sleep(0.1)
            else:
                return
            async with ws:
                connected.set()
                while not stop.is_set():
                    axes, buttons = pilot.pad()
                    await ws.send_str(
                        json.dumps(
                            {"type": "pad", "axes": axes, "buttons": buttons, "timestamp_ms": time.monotonic() * 1e3}
                        )
                    )
                    await asyncio.sleep(PAD_PERIOD_S)

    asyncio.run(run())


def record_realtime(
    out: Path,
    config: OperatorConfig,
    objects: list[str],
    alpha: float,
    condition: Condition,
    seed: int = 1,
    participant: str = "P01",
) -> Path:
    """Run ``objects`` at ``alpha`` under ``condition`` with a Pilot of ``config``; the recordings' folder."""
    scene = load_scene()
    pilot = Pilot(scene, seed=seed)
    pilot.operator = SimulatedOperator(scene, config, seed=seed)
    https, state_dir, recordings = free_port(), out / "viz", out / "recordings"
    extra = {
        "input": ["--source", "browser"],
        "viz_bridge": [
            "--foxglove-port",
            "-1",
            "--https-port",
            str(https),
            "--host",
            "127.0.0.1",
            "--state-dir",
            str(state_dir),
        ],
    }
    stop, connected = threading.Event(), threading.Event()
    with RigProcesses(
        rig=f"fitrt{uuid.uuid4().hex[:8]}",
        services=("robot_sim", "inference", "arbiter", "input", "viz_bridge"),
        extra=extra,
    ) as procs:
        opts = SessionOptions(rig=procs.rig, connect=(procs.endpoint,), listen=("tcp/127.0.0.1:0",))
        with Node("study", opts) as node, Node("observer", opts) as observer:
            orch = Orchestrator(node, scene, condition=condition, max_attempt_s=30.0)
            orch.wait_ready(60.0)

            def holograms(scene_msg) -> None:
                with pilot._lock:
                    pilot.operator.see(scene_msg)

            observer.subscribe(Topic.ROBOT_STATE, pilot.on_state)
            observer.subscribe(Topic.TRIAL_EVENT, pilot.on_event)
            observer.subscribe(Topic.HOLOGRAMS, holograms)
            pad = threading.Thread(
                target=_pad_loop,
                args=(f"wss://127.0.0.1:{https}/ws", state_dir / "tls" / "ca.crt", pilot, stop, connected),
                daemon=True,
            )
            info = ParticipantInfo(participant=participant, condition=condition, alphas=[alpha], seed=seed)
            pub = node.publisher(Topic.PARTICIPANT)
            recorder = Recorder(procs, recordings, participant)

            def announce() -> None:
                pub.put(info)

            try:
                recorder_ready(orch, recorder, 60.0, stop, announce)
                pad.start()
                if not connected.wait(60.0):
                    raise RuntimeError("the pad's WebSocket never connected to the viz bridge")
                for k, obj in enumerate(objects):
                    orch.run_trial(obj, alpha, seed=seed * 100 + k)
            finally:
                stop.set()
                if pad.is_alive():
                    pad.join(10.0)
                recorder.stop()
    return recordings
