"""A zenoh router in a Python process: for machines without zenohd, for the local launcher's hub,
and for a lab network (with the TLS, authentication and access control of a config file).

``router_config`` builds the ``zenoh.Config`` (the file first, then the flags on top, mode always
router); ``open_router`` opens it and turns zenoh's errors into a ``RouterError`` that names the
flag or the file responsible (a busy port names ``--listen`` and the endpoint). With a rig name the
router also declares the liveliness token ``sc/<rig>/alive/router``, so a rig (or a container's
health check) can see its hub is up.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field

import zenoh

from common import keys

__all__ = ["RouterOptions", "RouterError", "router_config", "open_router", "DEFAULT_LISTEN", "check_endpoint"]

#: Where the router listens when neither a flag, SC_LISTEN nor a config file says: loopback only,
#: so that a router started without thought is not open to the network.
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"

# Protocols whose address is host:port (zenoh's own parser reports bad ones without naming them).
_HOST_PORT = {"tcp", "udp", "tls", "quic", "ws"}
_SOURCE_LOCATION = re.compile(r"\s+at\s+/\S+?\.rs:\d+\.?")


class RouterError(ValueError):
    """A configuration the router cannot run with; the message names the flag or file."""


@dataclass(frozen=True)
class RouterOptions:
    """``listen``/``connect``: endpoints (``connect`` links this router to other routers);
    ``config_file``: a zenoh json5 file applied first; ``rig``: declare ``sc/<rig>/alive/router``;
    ``listen_source``: how to name the origin of ``listen`` in errors (``--listen`` or ``SC_LISTEN``)."""

    listen: tuple[str, ...] = field(default_factory=tuple)
    connect: tuple[str, ...] = field(default_factory=tuple)
    config_file: str | None = None
    rig: str | None = None
    multicast: bool = False
    listen_source: str = "--listen"
    connect_source: str = "--connect"

    def __post_init__(self) -> None:
        for ep in self.listen:
            check_endpoint(ep, self.listen_source)
        for ep in self.connect:
            check_endpoint(ep, self.connect_source)
        if self.rig is not None:
            try:
                keys.check_rig(self.rig)
            except ValueError as exc:
                raise RouterError(f"--{exc}") from None

    def endpoints(self) -> tuple[str, ...]:
        """The endpoints it will listen on as far as the flags say (the file's are its own)."""
        if self.listen:
            return self.listen
        return () if self.config_file else (DEFAULT_LISTEN,)


def check_endpoint(ep: str, flag: str) -> str:
    """``ep`` if it looks like a zenoh endpoint (``proto/address``, host:port for the IP protocols),
    else a RouterError naming ``flag``."""
    proto, sep, address = ep.partition("/")
    if not sep or not proto or not address:
        raise RouterError(f"{flag}: {ep!r} is not a zenoh endpoint like tcp/127.0.0.1:7447")
    if proto in _HOST_PORT:
        host, colon, port = address.split("#", 1)[0].rpartition(":")
        if not colon or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise RouterError(f"{flag}: {ep!r} needs an address HOST:PORT with a port 0-65535")
    return ep


def router_config(opts: RouterOptions) -> zenoh.Config:
    """The router's ``zenoh.Config``: the file (if any), then mode router, the endpoints and
    multicast scouting (off unless asked for) on top."""
    if opts.config_file:
        if not os.path.isfile(opts.config_file):
            raise RouterError(f"--config: file {opts.config_file!r} does not exist")
        try:
            conf = zenoh.Config.from_file(opts.config_file)
        except zenoh.ZError as exc:
            raise RouterError(f"--config: {opts.config_file}: {clean(exc)}") from None
    else:
        conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(opts.multicast))
    if opts.endpoints():
        conf.insert_json5("listen/endpoints", json.dumps(list(opts.endpoints())))
    if opts.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
    return conf


def clean(exc: BaseException) -> str:
    """zenoh's error text without its Rust source locations."""
    return _SOURCE_LOCATION.sub("", str(exc)).strip()


def _blame(opts: RouterOptions, message: str) -> str:
    """Which flag (or file) an error of ``zenoh.open`` is about, and why, in one line."""
    for ep in opts.endpoints():
        address = ep.split("#", 1)[0]
        if address in message or address.partition("/")[2] in message:
            reason = "address already in use" if "already in use" in message else message
            return f"{opts.listen_source if opts.listen else 'listen'}: cannot listen on {ep}: {reason}"
    for ep in opts.connect:
        if ep.split("#", 1)[0] in message:
            return f"{opts.connect_source}: cannot connect to {ep}: {message}"
    where = f"--config {opts.config_file}" if opts.config_file else "--listen/--connect"
    return f"{where}: zenoh could not open the router: {message}"


def open_router(opts: RouterOptions) -> tuple[zenoh.Session, zenoh.LivelinessToken | None]:
    """Open the router session (and its liveliness token when ``opts.rig``). The caller closes
    both: ``token.undeclare()`` then ``session.close()``."""
    conf = router_config(opts)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        raise RouterError(_blame(opts, clean(exc))) from None
    token = None
    if opts.rig is not None:
        token = session.liveliness().declare_token(keys.alive_key(opts.rig, "router"))
    return session, token
