"""The secured lab network (issue 12): ``python -m services.router.secure`` writes a rig's TLS
certificates, the router's config (TLS only, user/password authentication, access control) and
one client config per service and for a viewer. Tested with real zenoh: the embedded router as
its own process with the generated config, every account a real client session on loopback.

- a wrong password (or user, or none, or plain TCP) cannot connect;
- a whole rig, every service on its own account, runs a trial (the list allows what the rig needs);
- no account but the arbiter's moves the arm: robot_sim's node runs, every other account (the
  viewer's too) answers its states with fast RobotCommands on robot/command and on wildcard keys,
  and the arm's pose does not change and no command is applied; the arbiter's then moves it;
- only the study runner resets robot_sim or sets the arbiter's alpha; nobody else answers as
  robot_sim or publishes its states, or poses as another service's liveliness token;
- the viewer receives the holograms of a running trial and nothing else (no robot state, no user
  command), and may not publish, query or announce anything.
"""

from __future__ import annotations

import json
import os
import signal
import stat
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from cryptography import x509

from common import keys
from common.codec import decode, encode
from common.keys import Topic
from common.messages import ControlReply, ControlRequest, HologramScene, RobotCommand, RobotState
from common.scene import load_scene
from common.service import Node
from common.session import SessionOptions, zenoh_config
from services.arbiter.arbiter import Arbiter
from services.arbiter.config import ArbiterConfig
from services.arbiter.node import ArbiterNode
from services.inference.estimator import GoalEstimator
from services.inference.node import InferenceNode
from services.input.node import OperatorNode
from services.input.simulated import SimulatedOperator
from services.robot_sim.config import SimConfig
from services.robot_sim.node import SimNode
from services.robot_sim.sim import ArmSim
from services.router.router import RouterError
from services.router.secure import SERVICES, VIEWER, generate
from services.study.orchestrator import Orchestrator
from services.viz_bridge.holograms import IntentHolograms
from services.viz_bridge.node import VizNode
from tests.conftest import free_port, spawned, wait_for
from tests.test_router import router_process

SCENE = load_scene()
ACCOUNTS = SERVICES + (VIEWER,)


@dataclass
class Secured:
    rig: str
    out: Path
    port: int
    layout: object

    def opts(self, account: str, config: Path | None = None) -> SessionOptions:
        return SessionOptions(rig=self.rig, config_file=str(config or self.layout.clients[account]))

    def node(self, stack: ExitStack, account: str) -> Node:
        return stack.enter_context(Node(account, self.opts(account)))


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    out = tmp_path_factory.mktemp("secure")
    rig = f"sec{os.getpid()}"
    port = free_port()
    layout = generate(rig, out, hosts=["127.0.0.1"], port=port, listen=[f"tls/127.0.0.1:{port}"])
    with router_process("--config", str(layout.router)):
        yield Secured(rig, out, port, layout)


def _variant(secured: Secured, tmp_path: Path, account: str, change) -> Path:
    """A copy of ``account``'s client config changed by ``change(conf)``."""
    text = secured.layout.clients[account].read_text()
    conf = json.loads("".join(line for line in text.splitlines(True) if not line.startswith("//")))
    change(conf)
    path = tmp_path / f"{account}-variant.json5"
    path.write_text(json.dumps(conf))
    return path


def _opens(secured: Secured, config: Path) -> bool:
    try:
        session = zenoh.open(zenoh_config(SessionOptions(rig=secured.rig, config_file=str(config))))
    except zenoh.ZError:
        return False
    session.close()
    return True


# --- the files ---------------------------------------------------------------------------------


def test_the_command_writes_the_certificates_configs_and_passwords_owner_only(secured, tmp_path):
    out, layout = secured.out, secured.layout
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    assert mode(layout.passwords) == 0o600
    lines = layout.passwords.read_text().splitlines()
    assert [line.split(":", 1)[0] for line in lines] == list(ACCOUNTS)
    assert len({line.split(":", 1)[1] for line in lines}) == len(ACCOUNTS)  # one password each
    for account in ACCOUNTS:
        assert mode(layout.clients[account]) == 0o600  # each holds its password
        conf = zenoh.Config.from_file(str(layout.clients[account]))
        assert json.loads(conf.get_json("mode")) == "client"
        assert json.loads(conf.get_json("transport/auth/usrpwd/user")) == account
        assert json.loads(conf.get_json("connect/endpoints")) == [f"tls/127.0.0.1:{secured.port}"]
    for key in ("ca.key", "server.key"):
        assert mode(out / "tls" / key) == 0o600
    router = zenoh.Config.from_file(str(layout.router))
    assert json.loads(router.get_json("mode")) == "router"
    assert json.loads(router.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(router.get_json("access_control/default_permission")) == "deny"
    ca = x509.load_pem_x509_certificate((out / "tls" / "ca.crt").read_bytes())
    server = x509.load_pem_x509_certificate((out / "tls" / "server.crt").read_bytes())
    assert server.issuer == ca.subject
    # A second run keeps the passwords of a running rig unless told otherwise.
    with pytest.raises(RouterError, match="--force"):
        generate(secured.rig, out, hosts=["127.0.0.1"], port=secured.port)
    # Session flags still apply on top of a generated file; without --mode the file's client mode holds.
    assert json.loads(zenoh_config(secured.opts("arbiter")).get_json("mode")) == "client"
    peer = SessionOptions(rig=secured.rig, mode="peer", config_file=str(layout.clients["arbiter"]))
    assert json.loads(zenoh_config(peer).get_json("mode")) == "peer"


def test_the_cli_writes_a_network_and_exits_2_naming_bad_flags(tmp_path):
    with spawned(
        "services.router.secure", "--rig", "lab", "--out", str(tmp_path / "net"), "--host", "10.0.0.2", "--port", "7450"
    ) as proc:
        out, err = (b.decode() for b in proc.communicate(timeout=60))
    assert proc.returncode == 0, err
    assert "python -m services.arbiter --rig lab --config" in out and "tls/10.0.0.2:7450" in out
    server = x509.load_pem_x509_certificate((tmp_path / "net" / "tls" / "server.crt").read_bytes())
    san = server.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "10.0.0.2" in {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}
    for argv, expected in (
        (["--rig", "a/b"], "rig: 'a/b'"),
        (["--rig", "lab", "--port", "0"], "--port: 0"),
        (["--rig", "lab", "--listen", "tcp/0.0.0.0:7447"], "--listen: 'tcp/0.0.0.0:7447' must be a tls/"),
        (["--rig", "lab", "--host", "h:7447"], "--host: 'h:7447'"),
        (["--rig", "lab"], "--out: "),
    ):  # the folder just written: --force needed
        with spawned("services.router.secure", "--out", str(tmp_path / "net"), *argv) as proc:
            _, err = proc.communicate(timeout=60)
        assert proc.returncode == 2 and expected.encode() in err and b"Traceback" not in err, (argv, err)


# --- authentication ----------------------------------------------------------------------------


def test_a_wrong_password_unknown_user_no_credentials_or_plain_tcp_cannot_connect(secured, tmp_path):
    assert _opens(secured, secured.layout.clients[VIEWER])
    assert _opens(secured, secured.layout.clients["arbiter"])

    def password(conf):
        conf["transport"]["auth"]["usrpwd"]["password"] += "x"

    def user(conf):
        conf["transport"]["auth"]["usrpwd"]["user"] = "intruder"

    def other_accounts_password(conf):  # the viewer's own name with the arbiter's password
        arbiter = json.loads(
            zenoh.Config.from_file(str(secured.layout.clients["arbiter"])).get_json("transport/auth/usrpwd/password")
        )
        conf["transport"]["auth"]["usrpwd"]["password"] = arbiter

    def anonymous(conf):
        del conf["transport"]["auth"]

    def plain_tcp(conf):
        conf["connect"]["endpoints"] = [f"tcp/127.0.0.1:{secured.port}"]
        conf["transport"]["link"]["protocols"] = ["tcp"]

    for change in (password, user, other_accounts_password, anonymous, plain_tcp):
        assert not _opens(secured, _variant(secured, tmp_path, VIEWER, change)), change.__name__


def test_a_service_with_a_wrong_password_exits_2_and_with_its_own_file_joins(secured, tmp_path):
    bad = _variant(secured, tmp_path, "inference", lambda c: c["transport"]["auth"]["usrpwd"].update(password="no"))
    with ExitStack() as stack:
        study = secured.node(stack, "study")
        alive = study.watch_alive()
        with spawned("services.inference", "--rig", secured.rig, "--config", str(bad)) as proc:
            _, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, err
        assert b"connect: no zenoh session with ['tls/127.0.0.1:" in err and b"Traceback" not in err, err
        assert "inference" not in alive
        # The generated file as it is: the service joins (client mode from the file, no other flag).
        with spawned(
            "services.inference", "--rig", secured.rig, "--config", str(secured.layout.clients["inference"])
        ) as proc:
            assert wait_for(lambda: "inference" in alive or proc.poll() is not None, timeout=30.0)
            assert proc.poll() is None, proc.stderr.read().decode()
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=5.0) == 0


# --- the access-control list -------------------------------------------------------------------


class Intruder:
    """An account that answers every RobotState with a fast RobotCommand (and a close) on
    robot/command and on wildcard keys that include it, as fast as states come."""

    def __init__(self, node: Node, rig: str) -> None:
        self.node, self.sent = node, 0
        self.keys = [keys.key(rig, Topic.ROBOT_COMMAND), f"sc/{rig}/robot/*", f"sc/{rig}/**"]
        self.on = threading.Event()
        node.subscribe(Topic.ROBOT_STATE, self._answer) if node.name != VIEWER else None

    def _answer(self, state: RobotState) -> None:
        if self.on.is_set():
            self.put(state)

    def put(self, state: RobotState) -> None:
        self.sent += 1
        command = RobotCommand(
            twist=(0.0, 0.15, -0.15, 0.0, 0.0, 0.8),
            gripper="close",
            seq=self.sent,
            stamp_ns=state.stamp_ns,
            state_seq=state.seq,
        )
        for key in self.keys:
            self.node.session.put(key, encode(command))


def _moved(a: RobotState, b: RobotState) -> float:
    return max(abs(x - y) for x, y in zip(a.gripper_pose.position, b.gripper_pose.position))


@pytest.mark.timeout(120)
def test_no_account_but_the_arbiters_moves_the_arm(secured):
    with ExitStack() as stack:
        sim_node = SimNode(secured.node(stack, "robot_sim"), ArmSim(SCENE))
        stop = threading.Event()
        loop = threading.Thread(target=sim_node.run, args=(stop,), daemon=True)
        loop.start()
        stack.callback(loop.join, 5.0)
        stack.callback(stop.set)
        observer = secured.node(stack, "recorder")  # the recorder may read everything of the rig
        newest: list[RobotState] = []
        observer.subscribe(Topic.ROBOT_STATE, newest.append)
        assert wait_for(lambda: len(newest) > 5, timeout=10.0)
        # Everyone else: every service's account (robot_sim's own, from a second session) and the viewer.
        intruders = [
            Intruder(stack.enter_context(Node(a, secured.opts(a))), secured.rig) for a in ACCOUNTS if a != "arbiter"
        ]
        viewer = next(i for i in intruders if i.node.name == VIEWER)
        before = newest[-1]
        for i in intruders:
            i.on.set()
        end = time.monotonic() + 1.5
        while time.monotonic() < end:  # the viewer gets no states to answer: it sends on the newest seen
            viewer.put(newest[-1])
            time.sleep(0.01)
        for i in intruders:
            i.on.clear()
        after = newest[-1]
        assert all(i.sent > 20 for i in intruders if i is not viewer), [(i.node.name, i.sent) for i in intruders]
        assert after.tick > before.tick + 50
        assert _moved(before, after) < 1e-9, "a non-arbiter account moved the arm"
        assert after.q == before.q and after.gripper_aperture == before.gripper_aperture
        assert all(s.command_seq == 0 for s in newest), "robot_sim applied a command of a non-arbiter account"
        # The arbiter's account, answering the same way, does move it: the test can see a move.
        arbiter = Intruder(secured.node(stack, "arbiter"), secured.rig)
        arbiter.keys = arbiter.keys[:1]
        arbiter.on.set()
        assert wait_for(lambda: _moved(after, newest[-1]) > 0.01, timeout=10.0)
        arbiter.on.clear()
        assert any(s.command_seq > 0 for s in newest)


@pytest.mark.timeout(120)
def test_only_the_study_runner_resets_or_sets_alpha_and_nobody_poses_as_robot_sim(secured):
    with ExitStack() as stack:
        sim = ArmSim(SCENE)
        sim_node = SimNode(secured.node(stack, "robot_sim"), sim)
        arbiter_node = ArbiterNode(secured.node(stack, "arbiter"), Arbiter(SCENE))
        stop = threading.Event()
        loops = [
            threading.Thread(target=sim_node.run, args=(stop,), daemon=True),
            threading.Thread(target=arbiter_node.serve, args=(stop,), daemon=True),
        ]
        for t in loops:
            t.start()
            stack.callback(t.join, 5.0)
        stack.callback(stop.set)
        study = secured.node(stack, "study")
        alive = study.watch_alive()
        assert wait_for(lambda: {"robot_sim", "arbiter"} <= alive.snapshot(), timeout=10.0)
        others = {a: stack.enter_context(Node(a, secured.opts(a))) for a in ACCOUNTS if a != "study"}
        for account, node in others.items():
            assert (
                node.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="reset", trial_id=77), timeout=0.5)
                == []
            ), account
            assert (
                node.get(
                    Topic.ARBITER_CONTROL, ControlReply, ControlRequest(command="set_alpha", alpha=0.9), timeout=0.5
                )
                == []
            ), account
        assert arbiter_node.arbiter.alpha == 0.0 and sim_node.sim.trial_id == 0
        [reply] = study.get(Topic.ARBITER_CONTROL, ControlReply, ControlRequest(command="set_alpha", alpha=0.5))
        assert reply.ok and arbiter_node.arbiter.alpha == 0.5
        [reply] = study.get(Topic.SIM_CONTROL, ControlReply, ControlRequest(command="reset", trial_id=5))
        assert reply.ok and wait_for(lambda: sim_node.sim.trial_id == 5, timeout=5.0)
        # Posing as robot_sim: its queryable, its states, its liveliness token, from another account.
        impostor = others["input"]
        impostor.queryable(Topic.SIM_CONTROL, lambda _r: ControlReply(ok=True, detail="impostor"))
        impostor.queryable(Topic.ARBITER_CONTROL, lambda _r: ControlReply(ok=True, detail="impostor"))
        fake = impostor.publisher(Topic.ROBOT_STATE)
        token = impostor.session.liveliness().declare_token(keys.alive_key(secured.rig, "impostor"))
        stack.callback(token.undeclare)
        impostor.announce()  # its own token is allowed
        states: list[RobotState] = []
        study.subscribe(Topic.ROBOT_STATE, states.append)
        for _ in range(20):
            fake.put(RobotState(trial_id=999))
            time.sleep(0.01)
        assert wait_for(lambda: "input" in alive, timeout=5.0)
        time.sleep(0.3)
        assert "impostor" not in alive
        assert states and all(s.trial_id != 999 for s in states)
        for topic in (Topic.SIM_CONTROL, Topic.ARBITER_CONTROL):
            replies = study.get(topic, ControlReply, ControlRequest(command="get"))
            assert len(replies) == 1 and replies[0].detail != "impostor", (topic, replies)


def test_each_account_registers_its_own_sessions_and_none_registers_as_another(secured):
    """The sender checks (common/senders.py) work on a secured rig: a service's registration
    token alive/<service>/<zid> passes the ACL, another account's for that service does not."""
    from common.senders import Senders

    with ExitStack() as stack:
        study = secured.node(stack, "study")
        senders = Senders(study.session, secured.rig)
        stack.callback(senders.undeclare)
        user = secured.node(stack, "input")
        user.announce()
        assert wait_for(lambda: senders.registered("input") == {str(user.session.zid())}, timeout=5.0)
        impostor = secured.node(stack, "arbiter")
        token = impostor.session.liveliness().declare_token(
            keys.sender_key(secured.rig, "input", str(impostor.session.zid()))
        )
        stack.callback(token.undeclare)
        impostor.announce()
        assert wait_for(lambda: senders.registered("arbiter") == {str(impostor.session.zid())}, timeout=5.0)
        time.sleep(0.3)
        assert senders.registered("input") == {str(user.session.zid())}


@pytest.mark.timeout(240)
def test_a_secured_rig_runs_a_trial_and_the_viewer_gets_the_holograms_and_nothing_else(secured):
    """Every service on its own account (lockstep, in this process): the trial completes, so the
    list allows all the rig does; the viewer, subscribed to sc/<rig>/** and to robot state and
    user commands by name, receives hologram scenes and nothing else."""
    rig = secured.rig
    with ExitStack() as stack:
        stop = threading.Event()
        sim_node = SimNode(secured.node(stack, "robot_sim"), ArmSim(SCENE, SimConfig(lockstep=True)))
        InferenceNode(secured.node(stack, "inference"), GoalEstimator(SCENE))
        arbiter = ArbiterNode(secured.node(stack, "arbiter"), Arbiter(SCENE, ArbiterConfig(lockstep=True)))
        OperatorNode(secured.node(stack, "input"), SimulatedOperator(SCENE, seed=3))
        viz = VizNode(secured.node(stack, "viz_bridge"), IntentHolograms(SCENE))
        loops = [threading.Thread(target=f, args=(stop,), daemon=True) for f in (sim_node.run, arbiter.serve, viz.run)]
        for t in loops:
            t.start()
            stack.callback(t.join, 5.0)
        stack.callback(stop.set)

        lock = threading.Lock()
        seen: dict[str, list[str]] = {"viewer": [], "recorder": []}

        def collect(who: str):
            def on_sample(sample: zenoh.Sample) -> None:
                with lock:
                    seen[who].append(str(sample.key_expr))

            return on_sample

        viewer = stack.enter_context(zenoh.open(zenoh_config(secured.opts(VIEWER))))
        for key in (
            keys.rig_wildcard(rig),
            keys.key(rig, Topic.ROBOT_STATE),
            keys.key(rig, Topic.USER_COMMAND),
            f"sc/{rig}/viz/**",
        ):
            stack.callback(viewer.declare_subscriber(key, collect("viewer")).undeclare)
        holograms: list[HologramScene] = []
        stack.callback(
            viewer.declare_subscriber(
                keys.key(rig, Topic.HOLOGRAMS), lambda s: holograms.append(decode(s.payload.to_bytes(), HologramScene))
            ).undeclare
        )
        recorder = secured.node(stack, "recorder")
        recorder.session.declare_subscriber(keys.rig_wildcard(rig), collect("recorder"))
        recorded: list[HologramScene] = []
        recorder.subscribe(Topic.HOLOGRAMS, recorded.append)

        study = secured.node(stack, "study")
        orch = Orchestrator(study, SCENE, condition="goal+trajectory")
        orch.wait_ready(60.0)
        measures = orch.run_trial("B", 0.99, seed=3)
        assert measures.success, measures
        assert "viz_bridge" in orch.alive
        # The viewer may not publish, query or announce: nothing of it reaches the rig.
        viewer.put(keys.key(rig, Topic.HOLOGRAMS), encode(HologramScene(condition="none", trial_id=4242)))
        assert list(viewer.get(keys.key(rig, Topic.SCENE), timeout=1.0)) == []
        viewer_token = viewer.liveliness().declare_token(keys.alive_key(rig, "viewer"))
        time.sleep(0.5)
        assert "viewer" not in orch.alive
        viewer_token.undeclare()
        with lock:
            viewer_keys, recorder_keys = set(seen["viewer"]), set(seen["recorder"])
        assert any(h.items for h in holograms), "the viewer got no holograms"
        assert viewer_keys == {keys.key(rig, Topic.HOLOGRAMS)}, viewer_keys
        for topic in (Topic.ROBOT_STATE, Topic.USER_COMMAND, Topic.ROBOT_COMMAND, Topic.HOLOGRAMS, Topic.TRIAL_EVENT):
            assert keys.key(rig, topic) in recorder_keys, (topic, recorder_keys)
        assert recorded and all(h.trial_id != 4242 for h in recorded), "the viewer's put reached the rig"


def test_every_topic_of_the_rig_has_an_account_that_may_publish_or_answer_it():
    """A topic added to common.keys without a line in the ACL would be refused on a secured rig."""
    from services.router.secure import PUTS, QUERYABLES

    allowed = {t for topics in PUTS.values() for t in topics} | {t for topics in QUERYABLES.values() for t in topics}
    missing = [t for t in Topic if t not in allowed and not t.value.startswith("bench/")]
    assert missing == [], f"services/router/secure.py gives no account {missing}"
