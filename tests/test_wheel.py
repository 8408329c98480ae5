"""The wheel as a user gets it: built from the checkout's files, installed with its dependencies
into a fresh virtualenv outside the checkout, run from a folder outside it.

Built with ``pip wheel --no-deps`` (build isolation: the build gets setuptools alone, as
[build-system] says) from a copy of the files git knows (tracked and not ignored; the checkout's
build/ folder, whose stale files setuptools would pack, stays out) beside the checkout's
node_modules, which the build copies the web client's three.js and iwer from. Installed with
plain ``pip install`` and no extra: the base install. Measured on the 2-core rig machine: the
build 3 s, the install of every dependency 50 s (pip's configured local indexes and find-links;
no download, so no cache to warm), the demo 9 s, the whole module 70 s. The wheel is 1.0 MB.
"""

from __future__ import annotations

import json
import os
import shutil
import ssl
import subprocess
import sys
import urllib.request
from pathlib import Path
from typing import Iterator

import pytest

from rig.launcher import opened_urls
from tests.conftest import wait_for

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(900)


def _copy_sources(dest: Path) -> None:
    """The files git knows, as they are in the working tree (changes not committed included)."""
    listed = (
        subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        .stdout.decode()
        .split("\0")
    )
    for rel in listed:
        src = ROOT / rel
        if not rel or rel.split("/")[0] == "node_modules" or src.is_symlink() or not src.is_file():
            continue
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest / rel)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Iterator[dict]:
    """A fresh virtualenv with the wheel installed, and a clean environment to run it in; removed
    afterwards (it holds 0.8 GB, pinocchio's libraries mostly, which pytest would keep 3 runs)."""
    assert (ROOT / "node_modules" / "three" / "package.json").is_file(), (
        f"{ROOT / 'node_modules'} lacks three: run `npm ci` in the repository root (the set-up does)"
    )
    base = tmp_path_factory.mktemp("wheel")
    src, dist, venv = base / "src", base / "dist", base / "venv"
    _copy_sources(src)
    (src / "node_modules").symlink_to(ROOT / "node_modules")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(dist), str(src)],
        cwd=base,
        env=env,
        check=True,
    )
    (wheel,) = dist.glob("shared_control_rig-*.whl")
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    # Compiled as pip does by default: else the demo's five processes compile the same modules at once.
    subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(wheel)], cwd=base, env=env, check=True
    )
    work = base / "work"  # outside the checkout: nothing of it on sys.path
    (work / "home").mkdir(parents=True)
    run_env = dict(env, HOME=str(work / "home"), PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    yield {"wheel": wheel, "venv": venv, "work": work, "env": run_env}
    shutil.rmtree(base, ignore_errors=True)


def _run(installed: dict, *cmd: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(installed["venv"] / "bin" / cmd[0]), *cmd[1:]],
        cwd=installed["work"],
        env=installed["env"],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def test_the_wheel_holds_the_web_client_and_the_data_files(installed):
    import zipfile

    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    for rel in (
        "common/scenes/default.toml",
        "services/input/mappings/dualshock4.toml",
        "services/robot_ros/msg/GripperCommand.action",
        "services/viz_bridge/web/index.html",
        "services/viz_bridge/web/console/console.js",
        "services/viz_bridge/vendor/three/build/three.module.js",
        "services/viz_bridge/vendor/three/build/three.core.js",
        "services/viz_bridge/vendor/three/examples/jsm/controls/OrbitControls.js",
        "services/viz_bridge/vendor/iwer/build/iwer.module.js",
        "services/viz_bridge/vendor/three/LICENSE",
    ):
        assert rel in names, rel
    assert not [n for n in names if n.startswith(("tests/", "bench/"))]
    # The installed copy runs from the venv, and serves /vendor/ from the package, not a checkout.
    where = _run(
        installed,
        "python",
        "-c",
        "import rig, services.viz_bridge.web_view as w; print(rig.__file__); print(w.NODE_MODULES)",
    )
    assert where.returncode == 0, where.stderr
    rig_file, vendor = where.stdout.split()
    assert Path(rig_file).is_relative_to(installed["venv"]) and Path(vendor).is_relative_to(installed["venv"])
    assert Path(vendor).name == "vendor"


def test_sc_rig_demo_completes_a_trial_from_the_installed_wheel(installed, tmp_path):
    # --ready-timeout: a bound on the services' start, generous for a machine shared by many.
    demo = _run(
        installed,
        "sc-rig",
        "demo",
        "--lockstep",
        "--alphas",
        "0",
        "--objects",
        "A",
        "--rig",
        f"wheel{os.getpid()}",
        "--https-port",
        "0",
        "--foxglove-port",
        "0",
        "--viz-state-dir",
        str(tmp_path / "viz"),
        "--ready-timeout",
        "300",
        timeout=600,
    )
    assert demo.returncode == 0, demo.stderr[-3000:]
    assert "A at alpha 0.00: grasped in" in demo.stdout, demo.stdout
    row = next(line.split() for line in demo.stdout.splitlines() if line.split()[:2] == ["A", "0.00"])
    assert row[2] == "True"  # the table's "ok" column: the grasp succeeded
    assert "open https://127.0.0.1:" in demo.stderr  # the headset page of the demo's viz bridge


def test_the_installed_viz_bridge_serves_the_headset_page_and_three(installed, tmp_path):
    log = tmp_path / "viz_bridge.log"
    state = tmp_path / "viz"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                str(installed["venv"] / "bin" / "sc-rig-viz-bridge"),
                "--rig",
                f"wheelviz{os.getpid()}",
                "--https-port",
                "0",
                "--foxglove-port",
                "-1",
                "--state-dir",
                str(state),
                "--listen",
                "tcp/127.0.0.1:0",
            ],
            cwd=installed["work"],
            env=installed["env"],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
    try:
        assert wait_for(lambda: opened_urls(log.read_text()) or proc.poll() is not None, timeout=60)
        urls = opened_urls(log.read_text())
        assert urls, log.read_text()[-3000:]
        page = urls[0].rstrip("/")
        assert page.startswith("https://127.0.0.1:")
        tls = ssl.create_default_context(cafile=str(state / "tls" / "ca.crt"))  # the bridge's own local CA

        def get(path: str) -> tuple[str, str]:
            with urllib.request.urlopen(page + path, context=tls, timeout=30) as r:
                return r.headers["Content-Type"], r.read().decode("utf-8")

        kind, index = get("/")
        assert kind.startswith("text/html") and '"three": "/vendor/three/build/three.module.js"' in index
        kind, three = get("/vendor/three/build/three.module.js")
        assert kind.startswith("text/javascript") and "from './three.core.js'" in three
        assert "REVISION" in get("/vendor/three/build/three.core.js")[1]
        assert "OrbitControls" in get("/vendor/three/examples/jsm/controls/OrbitControls.js")[1]
        assert "XRDevice" in get("/vendor/iwer/build/iwer.module.js")[1]
        assert "import * as THREE from 'three'" in get("/client.js")[1]
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_a_base_install_imports_every_module_of_the_rig_without_an_extra(installed):
    """Every module of common/, services/ and rig/ (each service's __main__ included) imports in a
    base install without pulling in a package of an extra, but the pad sources, which are the
    gamepad extra's own (the input service imports them late, for --source gamepad and browser)."""
    probe = (
        "import importlib, json, pkgutil, sys\n"
        "from common.extras import EXTRAS\n"
        "import common, services, rig\n"
        "names = [m.name for p in (common, services, rig)\n"
        "         for m in pkgutil.walk_packages(p.__path__, p.__name__ + '.')]\n"
        "failed = {}\n"
        "for name in names:\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except ModuleNotFoundError as exc:\n"
        "        failed[name] = exc.name\n"
        "extras = sorted({m for ms in EXTRAS.values() for m in ms} & set(sys.modules))\n"
        "print(json.dumps({'count': len(names), 'failed': failed, 'extras': extras}))\n"
    )
    done = _run(installed, "python", "-c", probe)
    assert done.returncode == 0, done.stderr[-3000:]
    found = json.loads(done.stdout)
    assert found["count"] > 100
    assert found["failed"] == {"services.input.browser": "evdev", "services.input.gamepad": "evdev"}
    assert found["extras"] == []


def test_a_base_install_names_the_extra_a_command_needs(installed, tmp_path):
    """No pandas in a base install: the analysis says which extra brings it, as does the gamepad."""
    analysis = _run(installed, "sc-rig-analysis", str(tmp_path / "trials.csv"), str(tmp_path / "surveys.csv"))
    assert analysis.returncode == 2
    assert "pip install 'shared-control-rig[analysis]'" in analysis.stderr, analysis.stderr
    pad = _run(
        installed,
        "sc-rig-input",
        "--source",
        "gamepad",
        "--rig",
        f"wheelpad{os.getpid()}",
        "--listen",
        "tcp/127.0.0.1:0",
    )
    assert pad.returncode == 2  # a configuration refused: the launcher would not restart it
    assert "pip install 'shared-control-rig[gamepad]'" in pad.stderr, pad.stderr
    helped = _run(installed, "sc-rig", "--help")
    assert helped.returncode == 0 and helped.stdout.startswith("usage: sc-rig")
