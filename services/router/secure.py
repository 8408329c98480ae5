"""python -m services.router.secure: a rig's secured lab network in one command.

Writes into ``--out DIR``:

- ``tls/ca.crt``, ``tls/ca.key`` (the rig's certificate authority; keep ``ca.key`` off the lab
  network once done), ``tls/server.crt``, ``tls/server.key`` (the router's certificate, for
  localhost, the loopback addresses, this machine's names and every ``--host``): made by the viz
  bridge's own certificate code (``services.viz_bridge.certs``), RSA 2048;
- ``router.json5``: router mode, TLS only (``transport/link/protocols: ["tls"]``), listening on
  ``--listen`` (``tls/0.0.0.0:PORT``), user/password authentication with ``passwords.txt`` as the
  dictionary, multicast and gossip scouting off, and the access-control list below;
- ``passwords.txt`` (mode 0600): ``user:password`` per line, one user per service and a viewer;
- ``<service>.json5`` for input, inference, arbiter, robot_sim, viz_bridge, study (the study
  runner and ``python -m rig attach``) and recorder, and ``viewer.json5`` (a headset): client mode,
  TLS to ``tls/HOST:PORT`` (the first ``--host``) checked against ``ca.crt``, its user and
  password (mode 0600: each holds a password), multicast and gossip scouting off.

The access-control list (``access_control``, default deny; the router enforces it on every
message it receives from a client, ingress, and sends to one, egress), for keys under
``sc/<rig>/``:

- every service may subscribe to any key of its rig, watch its liveliness tokens, declare its
  own token ``alive/<service>`` and its sessions' registration tokens ``alive/<service>/<zid>``
  (and no other's: nobody can pose as robot_sim, or register as input) and query ``scene``;
  the router delivers it anything of its rig (egress);
- puts: only the arbiter on ``robot/command`` (and ``arbiter/assist_plan``); only robot_sim on
  ``robot/state`` and ``robot/grasp_event``; input on ``input/user_command``; inference on
  ``inference/belief``; the viz bridge on ``viz/holograms`` and ``viz/anchor``; the study runner on
  ``study/trial_event``, ``study/participant`` and ``study/survey``; input, inference, arbiter and
  the viz bridge on ``study/trial_ack``; the recorder puts nothing;
- queryables and their replies: only robot_sim on ``scene`` and ``robot/control``, only the
  arbiter on ``arbiter/control``; queries on ``robot/control`` and ``arbiter/control`` (reset,
  set_alpha) only from the study runner;
- the viewer may subscribe to ``viz/**`` and nothing else, and the router sends it nothing else.

Rules name exact keys (``allow`` lists), so a put on a wildcard key such as ``sc/<rig>/**`` or
``sc/<rig>/robot/*`` is refused rather than reaching robot/command's subscribers.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

from common import keys
from common.keys import Topic
from services.router.router import RouterError, check_endpoint

__all__ = ["SERVICES", "VIEWER", "PUTS", "QUERYABLES", "QUERIES", "access_control", "generate", "Layout", "main"]

SERVICES = ("input", "inference", "arbiter", "robot_sim", "viz_bridge", "study", "recorder")
VIEWER = "viewer"
DEFAULT_PORT = 7447


#: What each account may put (publish).
PUTS: dict[str, tuple[Topic, ...]] = {
    "input": (Topic.USER_COMMAND, Topic.TRIAL_ACK),
    "inference": (Topic.BELIEF, Topic.TRIAL_ACK),
    "arbiter": (Topic.ROBOT_COMMAND, Topic.ASSIST_PLAN, Topic.TRIAL_ACK),
    "robot_sim": (Topic.ROBOT_STATE, Topic.GRASP_EVENT),
    # The bridge's web page answers the study's survey requests (study/survey_answer) and relays
    # the participant's pad (input/pad_state); its experimenter's console publishes the
    # experimenter's actions (study/experimenter).
    "viz_bridge": (
        Topic.HOLOGRAMS,
        Topic.ANCHOR,
        Topic.TRIAL_ACK,
        Topic.SURVEY_ANSWER,
        Topic.PAD_STATE,
        Topic.EXPERIMENTER,
    ),
    "study": (Topic.TRIAL_EVENT, Topic.PARTICIPANT, Topic.SURVEY, Topic.SURVEY_REQUEST, Topic.SESSION),
    "recorder": (),
}
#: The queryables each account may declare and answer.
QUERYABLES: dict[str, tuple[Topic, ...]] = {
    "robot_sim": (Topic.SCENE, Topic.SIM_CONTROL),
    "arbiter": (Topic.ARBITER_CONTROL,),
}
#: Queries beyond the scene (which every service may ask for).
QUERIES: dict[str, tuple[Topic, ...]] = {
    "study": (Topic.SIM_CONTROL, Topic.ARBITER_CONTROL),
}

ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]


def _rule(rule_id: str, flows: list[str], messages: list[str], key_exprs: Iterable[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": list(key_exprs)}


def access_control(rig: str) -> dict:
    """The ``access_control`` section of the router's config for ``rig`` (see the module docstring)."""
    root = f"{keys.ROOT}/{keys.check_rig(rig)}"
    k = lambda topic: keys.key(rig, topic)  # noqa: E731
    rules = [
        _rule("member-egress", ["egress"], ALL_MESSAGES, [f"{root}/**"]),
        _rule(
            "member-read",
            ["ingress"],
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            [f"{root}/**"],
        ),
        _rule("member-scene", ["ingress"], ["query"], [k(Topic.SCENE)]),
        _rule("viewer-read", ["ingress"], ["declare_subscriber"], [f"{root}/viz/**"]),
        _rule("viewer-egress", ["egress"], ["put"], [f"{root}/viz/**"]),
    ]
    subjects, policies = [], []
    for service in SERVICES:
        own = [f"{service}-token"]
        # its alive token and the registration tokens of its sessions (common/senders.py), so a
        # consumer's sender check works here too and no account registers as another service
        rules.append(
            _rule(
                f"{service}-token",
                ["ingress"],
                ["liveliness_token"],
                [keys.alive_key(rig, service), keys.sender_prefix(rig, service)],
            )
        )
        # its counters (common/stats.py), for python -m rig health
        rules.append(_rule(f"{service}-stats", ["ingress"], ["put"], [keys.stats_key(rig, service)]))
        own.append(f"{service}-stats")
        if PUTS[service]:
            rules.append(_rule(f"{service}-put", ["ingress"], ["put"], map(k, PUTS[service])))
            own.append(f"{service}-put")
        if service in QUERYABLES:
            rules.append(
                _rule(f"{service}-answer", ["ingress"], ["declare_queryable", "reply"], map(k, QUERYABLES[service]))
            )
            own.append(f"{service}-answer")
        if service in QUERIES:
            rules.append(_rule(f"{service}-query", ["ingress"], ["query"], map(k, QUERIES[service])))
            own.append(f"{service}-query")
        subjects.append({"id": service, "usernames": [service]})
        policies.append(
            {"id": service, "subjects": [service], "rules": ["member-egress", "member-read", "member-scene"] + own}
        )
    subjects.append({"id": VIEWER, "usernames": [VIEWER]})
    policies.append({"id": VIEWER, "subjects": [VIEWER], "rules": ["viewer-read", "viewer-egress"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


@dataclass(frozen=True)
class Layout:
    """What ``generate`` wrote."""

    out: Path
    router: Path
    passwords: Path
    clients: dict[str, Path]  # account -> its client config (services and the viewer)
    ca: Path
    connect: str  # the endpoint the clients connect to


def _write(path: Path, text: str, secret: bool) -> None:
    """Write atomically; ``secret`` files readable by their owner only (0600)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, 0o600 if secret else 0o644)
    tmp.replace(path)


def _json5(header: str, conf: dict) -> str:
    return "".join(f"// {line}\n" for line in header.splitlines()) + json.dumps(conf, indent=2) + "\n"


def _tls_credentials(out: Path, hosts: Sequence[str]):
    from services.viz_bridge import certs

    # The bridge's CA code says "install it on the headset" when it makes one: not this CA's story.
    quiet = logging.getLogger("sc.viz_bridge.certs")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        return certs.credentials(out, host=None, extra_names=hosts)
    finally:
        quiet.setLevel(level)


def generate(
    rig: str,
    out: Path,
    hosts: Sequence[str] = (),
    port: int = DEFAULT_PORT,
    listen: Sequence[str] = (),
    config_dir: Path | None = None,
    force: bool = False,
) -> Layout:
    """Write the rig's secured network into ``out`` (see the module docstring). ``hosts``: names
    or addresses the router is reached by (the first is what the clients connect to; default
    127.0.0.1); ``listen``: the router's endpoints (default ``tls/0.0.0.0:PORT``); ``config_dir``:
    where ``out`` will be when the files are used (paths inside them point there; default ``out``).
    Existing configs are kept unless ``force`` (new passwords would lock out the running rig);
    the CA and the router's certificate are reused while valid and covering every host."""
    keys.check_rig(rig)
    if not 0 < port < 65536:
        raise RouterError(f"--port: {port} is not a TCP port 1-65535")
    for ep in listen:
        check_endpoint(ep, "--listen")
        if not ep.startswith("tls/"):
            raise RouterError(f"--listen: {ep!r} must be a tls/ endpoint (the router accepts TLS only)")
    hosts = [h.strip() for h in hosts if h.strip()]
    for h in hosts:
        if "/" in h or " " in h or (":" in h and not h.startswith("[")):
            raise RouterError(f"--host: {h!r} must be a host name or address (IPv6 in brackets), without a port")
    out = Path(out)
    passwords_file = out / "passwords.txt"
    if passwords_file.exists() and not force:
        raise RouterError(
            f"--out: {out} already holds a secured network (passwords.txt); --force replaces its passwords and configs"
        )
    out.mkdir(parents=True, exist_ok=True)
    creds = _tls_credentials(out, [h.strip("[]") for h in hosts])
    where = Path(config_dir) if config_dir is not None else out.resolve()
    tls = where / creds.cert.parent.name
    connect_host = hosts[0] if hosts else "127.0.0.1"
    connect = f"tls/{connect_host}:{port}"
    accounts = list(SERVICES) + [VIEWER]
    passwords = {name: secrets.token_urlsafe(24) for name in accounts}
    _write(passwords_file, "".join(f"{name}:{pw}\n" for name, pw in passwords.items()), secret=True)

    router = {
        "mode": "router",
        "listen": {"endpoints": list(listen) or [f"tls/0.0.0.0:{port}"]},
        # No gossip: clients never learn each other's addresses, so every message crosses the ACL.
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "listen_certificate": str(tls / creds.cert.name),
                    "listen_private_key": str(tls / creds.key.name),
                },
            },
            "auth": {"usrpwd": {"dictionary_file": str(where / passwords_file.name)}},
        },
        "access_control": access_control(rig),
    }
    router_file = out / "router.json5"
    _write(
        router_file,
        _json5(
            f"zenoh router of rig {rig}: python -m services.router --config {where / 'router.json5'}\n"
            "(or zenohd -c router.json5); written by python -m services.router.secure",
            router,
        ),
        secret=False,
    )
    clients: dict[str, Path] = {}
    for name in accounts:
        conf = {
            "mode": "client",
            "connect": {"endpoints": [connect]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {
                "link": {"protocols": ["tls"], "tls": {"root_ca_certificate": str(tls / "ca.crt")}},
                "auth": {"usrpwd": {"user": name, "password": passwords[name]}},
            },
        }
        usage = (
            f"python -m services.{name} --rig {rig} --config {where / (name + '.json5')}"
            if name in SERVICES
            else "a headset's zenoh client: may only subscribe to sc/" + rig + "/viz/**"
        )
        if name == "study":
            usage += f"\n(also: python -m rig attach --rig {rig} --config {where / 'study.json5'})"
        clients[name] = out / f"{name}.json5"
        _write(
            clients[name],
            _json5(f"account {name} of rig {rig} (holds its password: keep it 0600)\n{usage}", conf),
            secret=True,
        )
    return Layout(out, router_file, passwords_file, clients, creds.ca, connect)


def build_parser() -> argparse.ArgumentParser:
    """The command's flags (also what the manual's flags page is generated from)."""
    p = argparse.ArgumentParser(
        prog="python -m services.router.secure",
        description="Write a rig's TLS certificates, router config (TLS, user/password "
        "authentication, access control) and a client config per service "
        "and for a viewer.",
    )
    p.add_argument("--rig", required=True, help="the rig's name (its keys are sc/<rig>/...)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write into")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="a name or address the router is reached by, repeatable; the first is what the clients "
        "connect to (default 127.0.0.1; the certificate always covers localhost and this machine)",
    )
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"the router's TLS port (default {DEFAULT_PORT})")
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="the router's listen endpoint, repeatable (default tls/0.0.0.0:PORT)",
    )
    p.add_argument(
        "--config-dir",
        metavar="DIR",
        help="where DIR will be when the files are used, e.g. a container's mount (default: DIR itself)",
    )
    p.add_argument("--force", action="store_true", help="replace the passwords and configs of an existing DIR")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    try:
        layout = generate(
            args.rig,
            Path(args.out),
            args.host,
            args.port,
            args.listen,
            Path(args.config_dir) if args.config_dir else None,
            args.force,
        )
    except (RouterError, ValueError) as exc:
        p.error(str(exc))
    except OSError as exc:
        p.error(f"--out: {exc}")
    where = Path(args.config_dir) if args.config_dir else layout.out.resolve()
    print(f"secured network of rig {args.rig} in {layout.out}:")
    print(f"  {'router:':<11} python -m services.router --config {where / 'router.json5'}")
    for name in SERVICES:
        print(f"  {name + ':':<11} python -m services.{name} --rig {args.rig} --config {where / (name + '.json5')}")
    print(f"  {'viewer:':<11} {where / 'viewer.json5'} (subscribes to sc/{args.rig}/viz/** only)")
    print(
        f"clients connect to {layout.connect}; passwords in {where / 'passwords.txt'} (0600); "
        f"CA {where / 'tls' / 'ca.crt'} (keep tls/ca.key off the network)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
