"""python -m services.router: a zenoh router (router mode session) for a rig or a lab network.

  --listen EP      endpoint to listen on, repeatable (env SC_LISTEN, comma separated);
                   default tcp/127.0.0.1:7447 unless the --config file says
  --connect EP     another router to link to, repeatable (env SC_CONNECT)
  --config FILE    zenoh json5 file (TLS, user/password authentication, access control), applied
                   first; the flags apply on top and the mode is always router (env SC_ZENOH_CONFIG)
  --rig NAME       also declare the liveliness token sc/<NAME>/alive/router (env SC_RIG)
  --multicast      answer multicast scouting (off by default)

Logs "router ready: ..." once it listens. Bad values (a malformed endpoint, a missing or invalid
file, a busy port) exit 2 naming the flag. SIGINT/SIGTERM close the session and exit 0.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from typing import Sequence

from common.runtime import setup_logging, stop_on_signals
from services.router.router import DEFAULT_LISTEN, RouterError, RouterOptions, open_router

DESCRIPTION = (
    "A zenoh router in router mode: the hub of a local rig, or of several rigs (each its --rig "
    "namespace) on a lab network, with TLS, authentication and access control from --config."
)


def _split(value: str | None) -> tuple[str, ...]:
    return tuple(v.strip() for v in (value or "").split(",") if v.strip())


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.router", description=DESCRIPTION)
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (env SC_LISTEN; default {DEFAULT_LISTEN}, or the --config file's)",
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="another router to connect to, repeatable (env SC_CONNECT)",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="zenoh json5 config (TLS, auth, ACL), applied first; flags apply on top (env SC_ZENOH_CONFIG)",
    )
    p.add_argument("--rig", metavar="NAME", help="declare the liveliness token sc/<NAME>/alive/router (env SC_RIG)")
    p.add_argument("--multicast", action="store_true", help="enable multicast scouting (off by default)")
    p.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    return p


def options(args: argparse.Namespace, env=os.environ) -> RouterOptions:
    return RouterOptions(
        listen=tuple(args.listen) if args.listen else _split(env.get("SC_LISTEN")),
        connect=tuple(args.connect) if args.connect else _split(env.get("SC_CONNECT")),
        config_file=args.config or env.get("SC_ZENOH_CONFIG") or None,
        rig=args.rig or env.get("SC_RIG") or None,
        multicast=args.multicast,
        listen_source="--listen" if args.listen else "SC_LISTEN",
        connect_source="--connect" if args.connect else "SC_CONNECT",
    )


def main(argv: Sequence[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    setup_logging("router", args.log_level)
    log = logging.getLogger("sc.router")
    stop = threading.Event()

    stop_on_signals(stop, log=log)
    try:
        opts = options(args)
        session, token = open_router(opts)
    except RouterError as exc:
        p.error(str(exc))
    try:
        where = ", ".join(opts.endpoints()) or f"the endpoints of {opts.config_file}"
        extra = f", rig {opts.rig} (sc/{opts.rig}/alive/router)" if opts.rig else ""
        log.info("router ready: listening on %s%s, zid %s", where, extra, session.info.zid())
        stop.wait()
    finally:
        if token is not None:
            token.undeclare()
        session.close()
    log.info("router stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
