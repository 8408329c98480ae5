"""TLS for the headset and browser client: a local certificate authority and a server certificate.

WebXR needs a secure context off localhost, and an HTTPS page may only open ``wss://``, so the
bridge serves over HTTPS. A headset cannot be given a self-signed server certificate for each
start, so the bridge keeps its own small certificate authority: install its certificate once
on the headset (docs/system.md, "The intent holograms and their viewers"), and every server certificate the bridge
makes later is trusted.

Layout of ``<state_dir>/tls/``: ``ca.crt`` and ``ca.key`` (the authority, RSA 2048, 10 years),
``server.crt`` and ``server.key`` (RSA 2048, 397 days, signed by the authority). RSA rather than
ECDSA because every TLS stack (the HoloLens 2 certificate store included) takes it.

On each start ``credentials(state_dir, host)`` reuses what is there and makes what is missing:
the authority once (or again when its files are unreadable, which means installing it again),
the server certificate again whenever it no longer covers the host names the bridge is reached
by (``server_names``: localhost, 127.0.0.1, ::1, the machine's hostname and its addresses, the
``--host`` address, or with ``--host 0.0.0.0`` every local address), is not signed by the authority, or expires
within 30 days. ``--cert/--key``
files given by the user are taken as they are (no authority then).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import logging
import os
import socket
import ssl
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import padding, rsa
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = [
    "Credentials",
    "credentials",
    "local_addresses",
    "server_names",
    "ssl_server_context",
    "spki_sha256",
    "TLS_DIR",
]

log = logging.getLogger("sc.viz_bridge.certs")

TLS_DIR = "tls"
CA_DAYS = 3650
SERVER_DAYS = 397  # the longest validity browsers accept for a TLS server certificate
RENEW_BEFORE = dt.timedelta(days=30)
_WILDCARD = {"", "0.0.0.0", "::", "*"}

Name = str | ipaddress.IPv4Address | ipaddress.IPv6Address


@dataclass(frozen=True)
class Credentials:
    """The server's certificate and key files, and the authority's certificate (None when the
    user gave ``--cert/--key``)."""

    cert: Path
    key: Path
    ca: Path | None = None


def _as_name(text: str) -> Name:
    text = text.strip().strip("[]")
    try:
        return ipaddress.ip_address(text)
    except ValueError:
        return text.lower().rstrip(".")


def local_addresses() -> list[str]:
    """This machine's own IPv4 addresses and global IPv6 addresses, read from the kernel's
    tables (Linux ``/proc/net``; elsewhere none): what a headset on the LAN connects to when the
    bridge listens on every interface."""
    found: list[str] = []
    try:
        last = None
        for line in Path("/proc/net/fib_trie").read_text().splitlines():
            text = line.strip()
            if text.startswith("|-- "):
                last = text[4:]
            elif text.startswith("/32 host LOCAL") and last and last not in found:
                found.append(last)
    except OSError:
        pass
    try:
        for line in Path("/proc/net/if_inet6").read_text().splitlines():
            fields = line.split()
            if len(fields) >= 4 and fields[3] == "00":  # global scope
                found.append(str(ipaddress.IPv6Address(bytes.fromhex(fields[0]))))
    except (OSError, ValueError):
        pass
    return found


def server_names(host: str | None = None, extra: Iterable[str] = ()) -> list[Name]:
    """Every name the bridge may be reached by: localhost, the loopback addresses, the
    machine's hostname (short and fully qualified) and the addresses it resolves to locally,
    ``host`` (a wildcard bind address stands for every local address instead), and ``extra``.
    No network traffic: only the local resolver (``/etc/hosts``) and kernel tables are read."""
    names: list[Name] = ["localhost", ipaddress.ip_address("127.0.0.1"), ipaddress.ip_address("::1")]
    hostname = socket.gethostname()
    candidates = [hostname, socket.getfqdn()]
    try:
        candidates += [str(info[4][0]) for info in socket.getaddrinfo(hostname, None, proto=socket.IPPROTO_TCP)]
    except OSError:
        pass
    if host is not None and host.strip() not in _WILDCARD:
        candidates.append(host)
    elif host is not None:
        candidates += local_addresses()
    candidates += list(extra)
    for text in candidates:
        if not text:
            continue
        name = _as_name(text.split("%")[0])  # drop an IPv6 zone (fe80::1%eth0)
        if name not in names:
            names.append(name)
    return names


def _san(names: Iterable[Name]) -> x509.SubjectAlternativeName:
    return x509.SubjectAlternativeName(
        [x509.IPAddress(n) if not isinstance(n, str) else x509.DNSName(n) for n in names]
    )


def _covered(cert: x509.Certificate) -> set[Name | ipaddress.IPv4Network | ipaddress.IPv6Network]:
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return set()
    return {n.lower() for n in san.get_values_for_type(x509.DNSName)} | set(san.get_values_for_type(x509.IPAddress))


def _write(path: Path, data: bytes, secret: bool = False) -> None:
    """Write atomically; keys readable by their owner only."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    tmp.replace(path)


def _new_key() -> rsa.RSAPrivateKey:
    return rsa.generate_private_key(public_exponent=65537, key_size=2048)


def _key_pem(key: rsa.RSAPrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc)


def _make_ca(tls: Path) -> tuple[x509.Certificate, rsa.RSAPrivateKey]:
    key = _new_key()
    name = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "shared-control-rig"),
            x509.NameAttribute(NameOID.COMMON_NAME, f"Shared-control rig local CA ({socket.gethostname()})"),
        ]
    )
    now = _now()
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=CA_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(ski, critical=False)
        .sign(key, hashes.SHA256())
    )
    _write(tls / "ca.key", _key_pem(key), secret=True)
    _write(tls / "ca.crt", cert.public_bytes(serialization.Encoding.PEM))
    log.warning("made a new local certificate authority %s: install it on the headset (docs/system.md)", tls / "ca.crt")
    return cert, key


def _load_ca(tls: Path) -> tuple[x509.Certificate, rsa.RSAPrivateKey] | None:
    try:
        cert = x509.load_pem_x509_certificate((tls / "ca.crt").read_bytes())
        key = serialization.load_pem_private_key((tls / "ca.key").read_bytes(), password=None)
    except FileNotFoundError:
        return None
    except (OSError, ValueError, TypeError) as exc:
        log.warning("local CA in %s unreadable (%s): making a new one", tls, exc)
        return None
    public = cert.public_key()
    if (
        not isinstance(key, rsa.RSAPrivateKey)
        or not isinstance(public, rsa.RSAPublicKey)
        or key.public_key().public_numbers() != public.public_numbers()
    ):
        log.warning("local CA in %s: key and certificate do not match: making a new one", tls)
        return None
    if cert.not_valid_after_utc - _now() < RENEW_BEFORE:
        log.warning("local CA in %s expires on %s: making a new one", tls, cert.not_valid_after_utc.date())
        return None
    return cert, key


def _server_ok(tls: Path, ca: x509.Certificate, names: list[Name]) -> bool:
    """The server certificate on disk is signed by ``ca``, matches its key, covers ``names``
    and is valid for at least RENEW_BEFORE."""
    try:
        cert = x509.load_pem_x509_certificate((tls / "server.crt").read_bytes())
        key = serialization.load_pem_private_key((tls / "server.key").read_bytes(), password=None)
    except (OSError, ValueError, TypeError):
        return False
    public = cert.public_key()
    if (
        not isinstance(key, rsa.RSAPrivateKey)
        or not isinstance(public, rsa.RSAPublicKey)
        or key.public_key().public_numbers() != public.public_numbers()
    ):
        return False
    if cert.issuer != ca.subject:
        return False
    ca_key = ca.public_key()
    if not isinstance(ca_key, rsa.RSAPublicKey):
        return False
    try:
        ca_key.verify(cert.signature, cert.tbs_certificate_bytes, padding.PKCS1v15(), cert.signature_hash_algorithm)  # type: ignore[arg-type]
    except InvalidSignature:
        return False
    if cert.not_valid_after_utc - _now() < RENEW_BEFORE:
        return False
    missing = set(names) - _covered(cert)
    if missing:
        log.info(
            "server certificate does not cover %s: making a new one", ", ".join(map(str, sorted(missing, key=str)))
        )
        return False
    return True


def _make_server(tls: Path, ca: x509.Certificate, ca_key: rsa.RSAPrivateKey, names: list[Name]) -> None:
    key = _new_key()
    now = _now()
    first = next((n for n in names if isinstance(n, str) and n != "localhost"), "localhost")
    cert = (
        x509.CertificateBuilder()
        .subject_name(
            x509.Name(
                [
                    x509.NameAttribute(NameOID.ORGANIZATION_NAME, "shared-control-rig"),
                    x509.NameAttribute(NameOID.COMMON_NAME, str(first)),
                ]
            )
        )
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=SERVER_DAYS))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=True,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=False,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .add_extension(_san(names), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    _write(tls / "server.key", _key_pem(key), secret=True)
    _write(tls / "server.crt", cert.public_bytes(serialization.Encoding.PEM))
    log.info("made server certificate %s for %s", tls / "server.crt", ", ".join(map(str, names)))


def credentials(
    state_dir: Path,
    host: str | None = None,
    cert: Path | None = None,
    key: Path | None = None,
    extra_names: Iterable[str] = (),
) -> Credentials:
    """The server's TLS files: ``cert``/``key`` when given (both or neither; checked to load),
    else the local authority's in ``state_dir/tls`` (made or renewed as the module says)."""
    if (cert is None) != (key is None):
        raise ValueError("--cert and --key go together: give both or neither")
    if cert is not None and key is not None:
        for flag, path in (("--cert", cert), ("--key", key)):
            if not Path(path).is_file():
                raise ValueError(f"{flag}: {path} is not a file")
        try:
            ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(str(cert), str(key))
        except (ssl.SSLError, OSError) as exc:
            raise ValueError(
                f"--cert/--key: {cert} and {key} do not load as a certificate and its key ({exc})"
            ) from exc
        return Credentials(Path(cert), Path(key), None)
    tls = Path(state_dir) / TLS_DIR
    tls.mkdir(parents=True, exist_ok=True)
    names = server_names(host, extra_names)
    loaded = _load_ca(tls)
    ca, ca_key = loaded if loaded is not None else _make_ca(tls)
    if loaded is None or not _server_ok(tls, ca, names):
        _make_server(tls, ca, ca_key, names)
    return Credentials(tls / "server.crt", tls / "server.key", tls / "ca.crt")


def ssl_server_context(creds: Credentials) -> ssl.SSLContext:
    """A TLS server context (TLS 1.2 or later) with the server's certificate and key."""
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    ctx.load_cert_chain(str(creds.cert), str(creds.key))
    return ctx


def spki_sha256(cert_file: Path) -> str:
    """Base64 SHA-256 of the certificate's public key (Chromium's
    ``--ignore-certificate-errors-spki-list`` takes it to trust exactly that key)."""
    import base64

    cert = x509.load_pem_x509_certificate(Path(cert_file).read_bytes())
    spki = cert.public_key().public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    digest = hashes.Hash(hashes.SHA256())
    digest.update(spki)
    return base64.b64encode(digest.finalize()).decode()
