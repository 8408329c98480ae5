"""python -m common.health [SERVICE ...]: is the rig's SERVICE up? Exit 0 if yes, 1 if not.

A service is healthy when its liveliness token ``sc/<rig>/alive/<service>`` is up: it declares
the token only once its subscribers and queryables are declared (``Node.announce``), so this
says "wired", not merely "started". The check opens a zenoh session with the usual session
flags and ``SC_*`` environment variables (``common/session.py``), in client mode by default
(it joins through the router in SC_CONNECT and listens on nothing, so it never takes a port the
service it checks is using), asks for the tokens once, and prints what is missing.

With no SERVICE it checks only that a session opens: in client mode, that the router in
SC_CONNECT answers (the health check of a router container).

  python -m common.health robot_sim --rig demo --connect tcp/127.0.0.1:7447
  SC_RIG=demo SC_CONNECT=tcp/router:7447 python -m common.health inference arbiter

Used by docker-compose.yml's health checks; exits 2 on bad flags.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Sequence

from common import keys
from common.session import add_session_args, options_from_args, zenoh_config


def check(services: Sequence[str], opts, timeout: float) -> tuple[list[str], str | None]:
    """The services of ``services`` whose token is missing, and an error when no session opened."""
    import zenoh

    try:
        session = zenoh.open(zenoh_config(opts))
    except Exception as exc:  # zenoh raises ZError; a router that is down is exactly this case
        return list(services), f"no zenoh session ({exc})"
    try:
        missing = list(services)
        end = time.monotonic() + timeout
        while missing:
            found = set()
            for reply in session.liveliness().get(
                keys.alive_prefix(opts.rig), timeout=max(0.1, end - time.monotonic())
            ):
                if reply.ok is not None:
                    found.add(keys.service_of(str(reply.ok.key_expr)))
            missing = [s for s in missing if s not in found]
            if not missing or time.monotonic() >= end:
                break
            time.sleep(0.1)  # a token declared a moment ago may still be on its way to the router
        return missing, None
    finally:
        session.close()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m common.health", description=__doc__.split("\n\n")[0])
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="services whose liveliness token must be up")
    parser.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the tokens (default 3)")
    parser.add_argument("--quiet", action="store_true", help="print nothing when healthy")
    add_session_args(parser)
    args = parser.parse_args(argv)
    try:
        for s in args.services:
            keys.check_rig(s)
        opts = options_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    if args.mode is None:  # the default here is client, whatever SC_MODE says
        opts = dataclasses.replace(opts, mode="client", listen=())
    if not 0.0 < args.timeout <= 600.0:
        parser.error(f"timeout: {args.timeout} is outside (0, 600]")
    missing, error = check(args.services, opts, args.timeout)
    if error:
        print(f"unhealthy: {error}", file=sys.stderr)
        return 1
    if missing:
        print(f"unhealthy: rig {opts.rig}: no liveliness token for {', '.join(missing)}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"healthy: rig {opts.rig}: {', '.join(args.services) or 'session open'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
