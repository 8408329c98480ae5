"""Who speaks for a service: the zenoh sessions the rig's own services run in.

A zenoh sample names no sender unless its publisher says so. Every ``common.service.Publisher``
attaches its entity id to each put (``zenoh.SourceInfo``: the session's zid and the entity), and
every ``Node.announce`` declares, beside ``alive/<service>``, a registration token
``alive/<service>/<zid>`` naming its session. A consumer that takes a topic only from the
service that owns it (UserCommands from input, TrialEvents from the study) asks
``Senders.admits(service, sample)``:

- True when the sample's session is registered for ``service``;
- True when no session is registered for ``service`` at all (a rig without that service, as in
  tests that drive a node by hand: then anyone is taken);
- False otherwise: a second session on the rig, a script, a raw ``zenoh put`` (no SourceInfo).

This is identification, not authentication: a deliberate impostor can declare a token or forge
a SourceInfo. Stopping that is the secured rig's router ACL (services/router/secure.py), which
also lets each account declare only its own service's registration tokens.
The check costs about 1 us per sample and runs before the payload is decoded.
"""

from __future__ import annotations

import threading

import zenoh

from common import keys

__all__ = ["Senders"]


class Senders:
    """The registered sessions of every service of a rig, kept by a liveliness subscriber."""

    def __init__(self, session: zenoh.Session, rig: str) -> None:
        self._lock = threading.Lock()
        self._zids: dict[str, frozenset[str]] = {}
        self._sub = session.liveliness().declare_subscriber(keys.sender_prefix(rig), self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        service, zid = keys.sender_of(str(sample.key_expr))
        with self._lock:
            zids = set(self._zids.get(service, ()))
            (zids.add if sample.kind == zenoh.SampleKind.PUT else zids.discard)(zid)
            self._zids = {**self._zids, service: frozenset(zids)}  # replaced whole: readers take no lock

    def registered(self, service: str) -> frozenset[str]:
        """The zids of the sessions registered for ``service`` now."""
        return self._zids.get(service, frozenset())

    def admits(self, service: str, sample: zenoh.Sample) -> bool:
        """Whether ``sample`` may be taken as ``service``'s (see the module docstring)."""
        zids = self._zids.get(service)
        if not zids:
            return True
        info = sample.source_info
        return info is not None and str(info.source_id.zid) in zids

    def undeclare(self) -> None:
        self._sub.undeclare()
