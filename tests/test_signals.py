"""A burst of SIGTERMs (a parent's death signal right after a kill, Ctrl-C twice) stops a service
cleanly: the signal handler takes no lock (common.runtime.stop_on_signals). With Event.set in the
handler, a second signal landing inside the first handler's lock hung the main thread for good
(a robot_sim found running, its main thread in Event.set inside Event.set, after a session test
killed its parent). That window is a few microseconds, so the burst below seldom hits it: the
first test checks the structure that rules it out, the second that a burst still stops a service."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from tests.conftest import ROOT, free_port


def test_the_signal_handler_only_wakes_a_thread():
    """The Python-level handler is the no-op; the events are set by the thread reading the wakeup
    pipe. (Run in a child: set_wakeup_fd and the handlers are process-wide.)"""
    code = (
        "import signal, threading, os, time; from common import runtime as r; e = threading.Event(); "
        "r.stop_on_signals(e); assert signal.getsignal(signal.SIGTERM) is r._no_op; "
        "os.kill(os.getpid(), signal.SIGTERM); assert e.wait(5); print('ok')"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


@pytest.mark.timeout(120)
@pytest.mark.parametrize("service", ["robot_sim", "router"])
def test_a_burst_of_sigterms_stops_a_service(service, rig):
    from rig.launcher import wait_listening

    for _ in range(3):
        port = free_port()
        args = ["--listen", f"tcp/127.0.0.1:{port}"]
        proc = subprocess.Popen(
            [sys.executable, "-m", f"services.{service}", "--rig", rig, *args],
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
        )
        try:
            # running (listening): its main thread is in its loop or waiting, where a signal lands
            assert wait_listening(port, proc)
            for _ in range(300):
                if proc.poll() is not None:
                    break
                proc.send_signal(signal.SIGTERM)
            # 0, or killed by a SIGTERM of the burst that came during the interpreter's finalization
            # (Python puts the default handlers back then): what must not happen is a hang
            assert proc.wait(timeout=30.0) in (0, -signal.SIGTERM)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
