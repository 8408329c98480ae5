"""The rig in containers, for real: build the images, bring the compose rig up, run a study.

``test_ros_bridge_image_builds_offline`` (engine needed) builds the ROS bridge's image the same
way (``build-images.sh --ros``) and checks rospy and the generated gripper action in it.

``test_compose_files_validate`` runs wherever docker-compose (or ``docker compose``) is
installed, engine or not: every combination of the compose files the README names must pass
``config``, and the router image must be the eclipse/zenoh release of the installed
eclipse-zenoh package.

``test_compose_rig_runs_a_study`` needs a docker engine: it uses the running one, or starts
``dockerd --bridge=none --iptables=false`` itself (root only) and stops it at the end. It
skips, saying why, only when no engine can start. It builds the base image and the project
image with deploy/build-images.sh (cached between runs: the base image, the root filesystem
tarball in ~/.cache/sc-rig-docker, deploy/wheels, docker's layer cache), brings the rig up with
host networking and the embedded router on free loopback ports, lets the study runner run a
small participant (4 rounds of one object, simulated operator, lockstep) to the end, checks
every service's health (docker's health status and one health check from the host), stops the
rig (every service exits 0 on SIGTERM) and takes it down: no container, volume or network of
it is left. Its timings are printed (pytest -s) and recorded as properties.

Nothing here installs packages: the set-up does (apt-get install docker.io docker-compose
debootstrap).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SERVICES = ("router", "robot_sim", "inference", "arbiter", "input", "viz_bridge", "recorder")
OBJECTS = "A"  # one object per round: 4 trials (alpha 0, 0.25, 0.5, 0.99)
HOST_FILES = ("docker-compose.yml", "docker-compose.host.yml", "docker-compose.embedded-router.yml")


def _compose() -> list[str] | None:
    """The compose command: docker-compose (v1, Debian's) or the docker CLI's compose plugin."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(
    cmd: list[str], timeout: float = 120, env: dict | None = None, check: bool = True
) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited {out.returncode}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
    return out


# --- compose files, no engine needed ---------------------------------------------------------

COMBINATIONS = [
    ("docker-compose.yml",),
    ("docker-compose.yml", "docker-compose.override.yml"),
    ("docker-compose.yml", "docker-compose.override.yml", "docker-compose.embedded-router.yml"),
    ("docker-compose.yml", "docker-compose.host.yml"),
    HOST_FILES,
    ("docker-compose.yml", "docker-compose.override.yml", "docker-compose.gamepad.yml"),
    ("docker-compose.yml", "docker-compose.override.yml", "docker-compose.session.yml"),
    ("docker-compose.yml", "docker-compose.override.yml", "docker-compose.session.yml", "docker-compose.gamepad.yml"),
    ("docker-compose.yml", "docker-compose.override.yml", "docker-compose.ros.yml"),
    HOST_FILES + ("docker-compose.ros.yml",),
]


@pytest.mark.parametrize(
    "files",
    COMBINATIONS,
    ids=["+".join(f.split(".")[1] if f.count(".") > 1 else "base" for f in c) for c in COMBINATIONS],
)
def test_compose_files_validate(files):
    compose = _compose()
    if compose is None:
        pytest.skip(
            "neither docker-compose nor the docker compose plugin is installed (apt-get install docker-compose)"
        )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SC_", "COMPOSE_"))}
    env["SC_INPUT_GID"] = "104"  # the gamepad file refuses to run without it
    cmd = compose + [a for f in files for a in ("-f", f)]
    text = _run(cmd + ["config"], env=env).stdout  # validates, then prints the merged file
    block = re.search(r"^services:\n(.*?)(?=^\S|\Z)", text, re.M | re.S).group(1)
    services = set(re.findall(r"^  ([a-z_]+):$", block, re.M))
    assert services == set(SERVICES) | {"study"}
    if "docker-compose.embedded-router.yml" in files:
        assert "sc-service" in text and "eclipse/zenoh" not in text  # entrypoint: sc-service router
    else:
        version = importlib.metadata.version("eclipse-zenoh")
        assert f"image: eclipse/zenoh:{version}" in text, f"the router image is not eclipse/zenoh:{version}"
    if "docker-compose.host.yml" in files:
        assert text.count("network_mode: host") == len(SERVICES) + 1
        assert "0.0.0.0" not in text, "host networking must keep the rig on 127.0.0.1"
    if "docker-compose.session.yml" in files:
        assert "- --console" in text and "- web" in text
        assert ("- browser" in text) != ("docker-compose.gamepad.yml" in files)  # the pad file, last, wins
    if "docker-compose.ros.yml" in files:  # the bridge in robot_sim's place, on the host's network
        sim = re.search(r"^  robot_sim:\n(.*?)(?=^  \S)", block, re.M | re.S).group(1)
        assert "- robot_ros" in sim and "ROS_MASTER_URI" in sim and "ROS_IP" in sim and "network_mode: host" in sim
        assert "shared-control-rig-ros" in sim
    if "docker-compose.gamepad.yml" in files:
        assert "- gamepad" in text and "c 13:* rmw" in text and "/dev/input:/dev/input" in text


def test_gamepad_file_asks_for_the_input_group():
    compose = _compose()
    if compose is None:
        pytest.skip("neither docker-compose nor the docker compose plugin is installed")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SC_", "COMPOSE_"))}
    out = _run(
        compose + ["-f", "docker-compose.yml", "-f", "docker-compose.gamepad.yml", "config", "-q"], env=env, check=False
    )
    assert out.returncode != 0 and "SC_INPUT_GID" in out.stderr


# --- the rig in containers --------------------------------------------------------------------


class Engine:
    """A docker engine for the test: the running one, or a dockerd this test started."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.log: Path | None = None

    @staticmethod
    def up() -> bool:
        return subprocess.run(["docker", "info"], capture_output=True, timeout=30).returncode == 0

    def start(self) -> None:
        if shutil.which("docker") is None:
            pytest.skip("no docker CLI (apt-get install docker.io)")
        if self.up():
            return
        if os.geteuid() != 0:
            pytest.skip("no docker engine is running and this user is not root, so dockerd cannot be started")
        if shutil.which("dockerd") is None:
            pytest.skip("no docker engine is running and dockerd is not installed (apt-get install docker.io)")
        fd, name = tempfile.mkstemp(prefix="sc-dockerd-", suffix=".log")
        self.log = Path(name)
        self.proc = subprocess.Popen(
            ["dockerd", "--bridge=none", "--iptables=false"],
            stdout=fd,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        os.close(fd)
        end = time.monotonic() + 60
        while not self.up():
            if self.proc.poll() is not None or time.monotonic() > end:
                tail = self.log.read_text()[-2000:]
                self.stop()
                pytest.skip(f"dockerd could not start (exit {self.proc.returncode}):\n{tail}")
            time.sleep(0.5)

    def stop(self) -> None:
        """Stop the dockerd this test started (and the containerd it runs); never another one."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        try:  # its containerd is in its process group; anything left of it goes too
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        if self.log is not None:
            self.log.unlink(missing_ok=True)


@pytest.fixture
def engine():
    e = Engine()
    e.start()
    try:
        yield e
    finally:
        e.stop()
    assert e.proc is None or e.proc.poll() is not None, "the dockerd this test started is still running"


def _state(container: str) -> dict:
    return json.loads(_run(["docker", "inspect", "--format", "{{json .State}}", container]).stdout)


def _container(project: str, service: str) -> str:
    ids = _run(
        [
            "docker",
            "ps",
            "-aq",
            "--filter",
            f"label=com.docker.compose.project={project}",
            "--filter",
            f"label=com.docker.compose.service={service}",
        ]
    ).stdout.split()
    assert len(ids) == 1, f"{service}: containers {ids}"
    return ids[0]


def _logs(container: str, lines: int = 40) -> str:
    out = _run(["docker", "logs", "-t", "--tail", str(lines), container], check=False)
    return out.stdout + out.stderr


def _leftovers(project: str) -> dict[str, list[str]]:
    label = f"label=com.docker.compose.project={project}"
    return {
        kind: _run(["docker", *cmd, "--filter", label]).stdout.split()
        for kind, cmd in (
            ("containers", ["ps", "-aq"]),
            ("volumes", ["volume", "ls", "-q"]),
            ("networks", ["network", "ls", "-q"]),
        )
    }


@pytest.mark.timeout(2400)
def test_compose_rig_runs_a_study(engine, record_property):
    compose = _compose()
    if compose is None:
        pytest.skip("docker-compose is not installed (apt-get install docker-compose)")
    times: dict[str, float] = {}

    t0 = time.monotonic()
    build = _run([str(ROOT / "deploy" / "build-images.sh")], timeout=1800)
    times["build_s"] = time.monotonic() - t0
    for line in build.stdout.splitlines():  # "time base_image_s=126.8 (cached image)"
        if line.startswith("time "):
            name, _, rest = line[5:].partition("=")
            times[name] = float(rest.split()[0])

    project = f"sctest{uuid.uuid4().hex[:8]}"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SC_", "COMPOSE_"))}
    env.update(
        SC_RIG=project,
        SC_ROUTER_PORT=str(_free_port()),
        SC_FOXGLOVE_PORT=str(_free_port()),
        SC_HTTPS_PORT=str(_free_port()),
        SC_LOCKSTEP="1",
        SC_OBJECTS=OBJECTS,
        SC_PARTICIPANT="1",
    )
    cmd = compose + ["-p", project] + [a for f in HOST_FILES for a in ("-f", f)]
    t1 = time.monotonic()
    try:
        _run(cmd + ["up", "-d", "--no-build"], env=env, timeout=300)
        study = _container(project, "study")
        end = time.monotonic() + 600
        while (state := _state(study))["Status"] != "exited" or state.get("Restarting"):
            assert time.monotonic() < end, "the study runner did not finish within 600 s"
            time.sleep(1)
        times["study_s"] = time.monotonic() - t1
        logs = _run(["docker", "logs", study], check=False)
        study_log = logs.stdout + logs.stderr
        assert state["ExitCode"] == 0, f"study exited {state['ExitCode']}:\n{study_log[-3000:]}"
        restarts = int(_run(["docker", "inspect", "--format", "{{.RestartCount}}", study]).stdout)
        assert restarts == 0, f"the study runner was restarted {restarts} times:\n{study_log[-3000:]}"
        assert "P01: complete" in study_log, study_log[-3000:]

        # Every service is healthy: docker's own health status, and one check from the host
        # through the router (a process outside the containers joins the rig).
        for service in SERVICES:
            health = _state(_container(project, service)).get("Health", {})
            assert health.get("Status") == "healthy", f"{service}: {health}"
        check = _run(
            [
                sys.executable,
                "-m",
                "common.health",
                *SERVICES,
                "--rig",
                project,
                "--connect",
                f"tcp/127.0.0.1:{env['SC_ROUTER_PORT']}",
            ],
            env=dict(env, PYTHONPATH=str(ROOT)),
        )
        assert "healthy" in check.stdout

        # What the study wrote, in the rig-data volume: 4 trials, surveys, one recording.
        summary = _run(
            cmd
            + [
                "exec",
                "-T",
                "recorder",
                "python",
                "-c",
                "import json, pathlib; d = pathlib.Path('/data');"
                "rows = [json.loads(l) for l in (d / 'study/P01.progress.jsonl').read_text().splitlines()];"
                "print(json.dumps({'trials': sum(r['kind'] == 'trial' for r in rows),"
                " 'surveys': sum(r['kind'] == 'survey' for r in rows),"
                " 'recordings': sorted(p.name for p in (d / 'recordings').glob('*.mcap')),"
                " 'bytes': sum(p.stat().st_size for p in (d / 'recordings').glob('*.mcap'))}))",
            ],
            env=env,
        ).stdout
        summary = json.loads(summary)
        assert summary["trials"] == 4 * len(OBJECTS.split(",")) and summary["surveys"] == 4, summary
        assert summary["recordings"] == ["participant-P01.mcap"] and summary["bytes"] > 10_000, summary

        # A clean stop: every service exits 0 on SIGTERM within the grace period.
        t2 = time.monotonic()
        stop_at = time.strftime("%H:%M:%S", time.gmtime())
        _run(cmd + ["stop", "-t", "10"], env=env, timeout=120)
        times["stop_s"] = time.monotonic() - t2
        codes = {s: _state(_container(project, s))["ExitCode"] for s in SERVICES}
        stuck = {s: c for s, c in codes.items() if c != 0}
        assert not stuck, f"exit codes on stop: {stuck}\n" + "\n".join(
            f"--- {s} (stop requested at {stop_at})\n{_logs(_container(project, s))}" for s in stuck
        )
    finally:
        down = _run(cmd + ["down", "-v", "--remove-orphans", "-t", "5"], env=env, timeout=180, check=False)
        times["compose_s"] = time.monotonic() - t1
        for name, value in times.items():
            record_property(name, round(value, 1))
        print("docker timings: " + ", ".join(f"{k} {v:.1f}" for k, v in times.items()))
    assert down.returncode == 0, down.stderr
    assert _leftovers(project) == {"containers": [], "volumes": [], "networks": []}


@pytest.mark.timeout(1800)
def test_ros_bridge_image_builds_offline(engine):
    """deploy/build-images.sh --ros: a debootstrap base with Debian's rospy and the project image
    on it, no registry and no package index in the build; in it the bridge imports rospy and
    generates control_msgs' GripperCommandAction and FollowJointTrajectoryAction with their real
    md5sums, and refuses lockstep."""
    build = _run([str(ROOT / "deploy" / "build-images.sh"), "--ros"], timeout=1700)
    print("ros image timings: " + ", ".join(line[5:] for line in build.stdout.splitlines() if line.startswith("time ")))
    image = "shared-control-rig-ros:latest"
    probe = (
        "from services.robot_ros.ros_import import import_ros; import_ros(); import rospy; "
        "from services.robot_ros.control_msgs import classes; print(classes()['GripperCommandAction']._md5sum, "
        "classes('FollowJointTrajectory')['FollowJointTrajectoryAction']._md5sum)"
    )
    out = _run(["docker", "run", "--rm", "--network", "host", image, "python", "-c", probe], timeout=120)
    assert out.stdout.split()[-2:] == ["950b2a6ebe831f5d4f4ceaba3d8be01e", "bc4f9b743838566551c0390c65f1a248"], (
        out.stdout + out.stderr
    )
    refused = _run(
        ["docker", "run", "--rm", "--network", "host", "-e", "SC_LOCKSTEP=1", image, "sc-service", "robot_ros"],
        timeout=120,
        check=False,
    )
    assert refused.returncode == 2 and "lockstep: robot_ros drives a real arm in real time only" in refused.stderr
