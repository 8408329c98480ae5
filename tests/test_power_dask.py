"""rig power on a real Dask cluster: a scheduler and two worker processes on loopback, one worker
SIGKILLed mid-run; the run completes with the same numbers as a local run with the same seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT, free_port, wait_for

DASK = Path(sys.executable).with_name("dask")
ARGS = ["--participants", "6,9", "--studies", "12", "--pool", "3", "--objects", "A", "--seed", "4"]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _start(*cmd: str) -> subprocess.Popen:
    # Its own session: the cleanup kills whatever it started too.
    return subprocess.Popen(
        list(cmd),
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()


def _power(out: Path, *extra: str) -> subprocess.Popen:
    return _start(sys.executable, "-m", "rig", "power", *ARGS, "--out", str(out), *extra)


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _numbers(out: Path) -> dict:
    summary = json.loads((out / "power.json").read_text())
    studies = sorted(
        (json.loads(line) for line in (out / "studies.jsonl").read_text().splitlines()),
        key=lambda d: (d["participants"], d["study"]),
    )
    return {"tests": summary["tests"], "analytic": summary["analytic"], "pool": summary["pool"], "studies": studies}


@pytest.mark.timeout(420)
def test_a_worker_killed_mid_run_loses_only_its_task_and_the_numbers_equal_the_local_run(tmp_path):
    assert DASK.exists(), f"{DASK}: the dask command comes with the power extra (distributed)"
    local = _power(tmp_path / "local", "--workers", "2")
    try:
        assert local.wait(timeout=300) == 0, local.stderr.read().decode()[-3000:]
    finally:
        _stop(local)

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [_start(str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")]
    try:
        procs += [
            _start(
                str(DASK),
                "worker",
                address,
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
                "--name",
                f"w{i}",
            )
            for i in range(2)
        ]
        out = tmp_path / "cluster"
        run = _power(out, "--scheduler", address)
        procs.append(run)
        # Mid-run: two pool participants are done, seven to go, both workers busy.
        assert wait_for(lambda: _lines(out / "pool.jsonl") >= 2 or run.poll() is not None, timeout=240)
        assert run.poll() is None, run.stderr.read().decode()[-3000:]
        victim = procs[1]
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait()
        assert run.wait(timeout=300) == 0, run.stderr.read().decode()[-3000:]
        assert _lines(out / "pool.jsonl") == 9 and _lines(out / "studies.jsonl") == 24
        assert _numbers(out) == _numbers(tmp_path / "local")
    finally:
        for proc in reversed(procs):
            _stop(proc)
