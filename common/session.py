"""One way to turn command-line flags and environment variables into a ``zenoh.Config``.

Every service accepts the same connection flags:

  --rig NAME         key namespace ``sc/<NAME>/...``          env SC_RIG (default ``default``)
  --mode MODE        peer | client | router                   env SC_MODE (default: the file's, else peer)
  --connect EP       endpoint to connect to, repeatable       env SC_CONNECT (comma separated)
  --listen EP        endpoint to listen on, repeatable        env SC_LISTEN (comma separated)
  --config FILE      zenoh json5 file (TLS, auth, ACL, ...)   env SC_ZENOH_CONFIG
  --multicast        enable multicast scouting                env SC_MULTICAST=1

Flags win over environment variables. The json5 file is loaded first and the flags are
applied on top, so a deployment can keep TLS and access control in the file. The mode is the
flag's (or SC_MODE's) when given, else the file's, else peer: a file written for a client of a
secured router (``python -m services.router.secure``) keeps its client mode. Multicast
scouting is off unless asked for: on shared lab networks it makes unrelated rigs find each
other, and tests must not depend on it.

Reconnection: a session with ``--connect`` endpoints retries a lost (or not yet reachable)
endpoint every ``RECONNECT`` (first after 0.1 s, then at most every 0.25 s) instead of zenoh's
default 1 s doubling to 4 s: a service the launcher restarts (robot_sim, the rig's hub) is
reached again within about a quarter of a second of listening, not up to 4 s later (a restarted
robot_sim's first query answered 0.15-0.25 s after it listened, tests/test_faults_recovery.py;
0.56-0.76 s with zenoh's default after 0.5 s down, and up to 4 s once the hub was down for over
3 s). A failed TCP connect costs next to nothing. A config file that sets ``connect/retry``
keeps its own.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass, field
from typing import Literal, Mapping

import zenoh

from common.keys import check_rig

__all__ = ["SessionOptions", "add_session_args", "options_from_args", "zenoh_config", "open_session"]

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")
#: zenoh's ``connect/retry`` for the ``--connect`` endpoints (see the module docstring).
RECONNECT = {"period_init_ms": 100, "period_max_ms": 250, "period_increase_factor": 1.5}


@dataclass(frozen=True)
class SessionOptions:
    """How a service joins the rig. Defaults: rig ``default``, peer mode, no explicit
    endpoints (zenoh listens on an ephemeral port), no config file, multicast scouting off.
    ``mode`` None: the config file's mode, else peer."""

    rig: str = "default"
    mode: Mode | None = None
    connect: tuple[str, ...] = field(default_factory=tuple)
    listen: tuple[str, ...] = field(default_factory=tuple)
    config_file: str | None = None
    multicast: bool = False

    def __post_init__(self) -> None:
        check_rig(self.rig)
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"mode: {self.mode!r} is not one of {', '.join(MODES)}")
        for name in ("connect", "listen"):
            for ep in getattr(self, name):
                if "/" not in ep:
                    raise ValueError(f"{name}: {ep!r} is not a zenoh endpoint like tcp/127.0.0.1:7447")


def _split(value: str | None) -> tuple[str, ...]:
    return tuple(v.strip() for v in (value or "").split(",") if v.strip())


def add_session_args(parser: argparse.ArgumentParser) -> None:
    """Add the connection flags shared by every service to ``parser``."""
    g = parser.add_argument_group("zenoh session (same for every service)")
    g.add_argument("--rig", help="rig namespace: keys are sc/<rig>/... (env SC_RIG; default 'default')")
    g.add_argument("--mode", choices=MODES, help="zenoh mode (env SC_MODE; default: the --config file's, else peer)")
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447; repeatable (env SC_CONNECT)",
    )
    g.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447; repeatable (env SC_LISTEN)",
    )
    g.add_argument(
        "--config",
        dest="zenoh_config",
        metavar="FILE",
        help="zenoh json5 config file for TLS/auth/ACL; flags apply on top (env SC_ZENOH_CONFIG)",
    )
    g.add_argument(
        "--multicast",
        action="store_true",
        default=None,
        help="enable multicast scouting (off by default; env SC_MULTICAST=1)",
    )


def options_from_args(args: argparse.Namespace, env: Mapping[str, str] | None = None) -> SessionOptions:
    """Merge parsed flags with ``SC_*`` environment variables (flags win)."""
    env = os.environ if env is None else env
    multicast = args.multicast if args.multicast is not None else env.get("SC_MULTICAST", "0") in ("1", "true", "yes")
    return SessionOptions(
        rig=args.rig or env.get("SC_RIG") or "default",
        mode=args.mode or env.get("SC_MODE") or None,  # type: ignore[arg-type]
        connect=tuple(args.connect) if args.connect else _split(env.get("SC_CONNECT")),
        listen=tuple(args.listen) if args.listen else _split(env.get("SC_LISTEN")),
        config_file=args.zenoh_config or env.get("SC_ZENOH_CONFIG") or None,
        multicast=multicast,
    )


def zenoh_config(opts: SessionOptions) -> zenoh.Config:
    """Build the ``zenoh.Config`` for ``opts``."""
    if opts.config_file:
        if not os.path.isfile(opts.config_file):
            raise ValueError(f"config: file {opts.config_file!r} does not exist")
        try:
            conf = zenoh.Config.from_file(opts.config_file)
        except zenoh.ZError as exc:  # a file zenoh rejects: name it, exit 2 like a bad flag
            raise ValueError(f"config: {opts.config_file}: {str(exc).split(' at /', 1)[0]}") from None
    else:
        conf = zenoh.Config()
    if opts.mode is not None or not opts.config_file:
        conf.insert_json5("mode", json.dumps(opts.mode or "peer"))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(opts.multicast))
    if opts.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
    retry = json.loads(conf.get_json("connect/retry")) or {}
    if all(v is None for v in retry.values()):  # the file sets none of it
        conf.insert_json5("connect/retry", json.dumps(RECONNECT))
    if opts.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    return conf


def open_session(opts: SessionOptions) -> zenoh.Session:
    """Open a zenoh session for ``opts``. The caller must close it (use it as a context manager).
    A session zenoh cannot open (a client whose router is not there or refuses it: wrong user
    or password, TLS not trusted; a busy listen port) raises ValueError naming the endpoints, so
    a service exits 2 with one line instead of a traceback."""
    conf = zenoh_config(opts)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        reason = str(exc).split(" at /", 1)[0].strip()
        source = f" (config {opts.config_file})" if opts.config_file else ""
        if "listener" in reason:
            raise ValueError(f"listen: {reason}{source}") from None
        where = ", ".join(opts.connect) or json.loads(conf.get_json("connect/endpoints")) or "no endpoints"
        raise ValueError(
            f"connect: no zenoh session with {where}{source}: {reason} "
            "(router down, wrong user or password, or its certificate not trusted?)"
        ) from None
