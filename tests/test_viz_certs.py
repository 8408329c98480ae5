"""The bridge's local certificate authority and server certificate: made once, reused, renewed
when the host names change, and a real TLS handshake verifies the server against the CA."""

from __future__ import annotations

import datetime as dt
import ipaddress
import socket
import ssl
import stat
import sys
import threading

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ed25519
from cryptography.x509.oid import NameOID

from services.viz_bridge.certs import credentials, local_addresses, server_names, spki_sha256, ssl_server_context


def sans(cert_file) -> tuple[set[str], set[str]]:
    cert = x509.load_pem_x509_certificate(cert_file.read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    return set(san.get_values_for_type(x509.DNSName)), {str(a) for a in san.get_values_for_type(x509.IPAddress)}


def handshake(creds, server_hostname: str) -> str:
    """Serve one TLS handshake on loopback with ``creds`` and connect to it trusting only the CA;
    returns the negotiated version."""
    server_ctx = ssl_server_context(creds)
    client_ctx = ssl.create_default_context(cafile=str(creds.ca))
    with socket.create_server(("127.0.0.1", 0)) as listener:
        port = listener.getsockname()[1]

        def serve() -> None:
            conn, _ = listener.accept()
            try:
                with server_ctx.wrap_socket(conn, server_side=True) as tls:
                    tls.recv(1)
            except (ssl.SSLError, OSError):  # the client refused the certificate
                conn.close()

        t = threading.Thread(target=serve, daemon=True)
        t.start()
        with socket.create_connection(("127.0.0.1", port), timeout=5) as raw:
            with client_ctx.wrap_socket(raw, server_hostname=server_hostname) as tls:
                version = tls.version()
                tls.sendall(b"x")
        t.join(5)
    return version or ""


def test_first_start_makes_a_ca_and_a_server_cert_that_verifies_against_it(tmp_path):
    creds = credentials(tmp_path, host="127.0.0.1")
    assert creds.ca is not None and creds.ca.exists() and creds.cert.exists() and creds.key.exists()
    dns, ips = sans(creds.cert)
    assert {"localhost", socket.gethostname().lower()} <= dns
    assert {"127.0.0.1", "::1"} <= ips
    for key in (creds.key, creds.ca.with_name("ca.key")):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600
    ca = x509.load_pem_x509_certificate(creds.ca.read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert handshake(creds, "localhost").startswith("TLSv1.")
    assert handshake(creds, "127.0.0.1")
    # a name the certificate does not cover fails the check (the CA alone is not enough)
    with pytest.raises(ssl.SSLCertVerificationError):
        handshake(creds, "not-this-host.invalid")


def test_later_starts_reuse_both_and_a_new_host_renews_only_the_server_cert(tmp_path):
    first = credentials(tmp_path, host="127.0.0.1")
    ca_bytes, cert_bytes = first.ca.read_bytes(), first.cert.read_bytes()
    again = credentials(tmp_path, host="localhost")
    assert again.ca.read_bytes() == ca_bytes and again.cert.read_bytes() == cert_bytes
    wider = credentials(tmp_path, host="192.0.2.7")  # the address a headset on the LAN would use
    assert wider.ca.read_bytes() == ca_bytes  # the headset keeps trusting the same authority
    assert wider.cert.read_bytes() != cert_bytes
    assert "192.0.2.7" in sans(wider.cert)[1]
    assert handshake(wider, "localhost")
    named = credentials(tmp_path, host="0.0.0.0", extra_names=["rig-pc.lab.example"])
    assert "rig-pc.lab.example" in sans(named.cert)[0]
    assert "0.0.0.0" not in sans(named.cert)[1]  # a wildcard bind address is no name


def test_a_damaged_server_cert_or_ca_is_made_again(tmp_path):
    first = credentials(tmp_path)
    first.cert.write_text("garbage")
    fixed = credentials(tmp_path)
    assert fixed.ca.read_bytes() == first.ca.read_bytes() and handshake(fixed, "localhost")
    first.ca.with_name("ca.key").write_text("garbage")
    renewed = credentials(tmp_path)
    assert handshake(renewed, "localhost")  # a new CA, and a server cert signed by it


def ed25519_cert() -> bytes:
    """A self-signed certificate of a key type the bridge never makes (its keys are RSA)."""
    key = ed25519.Ed25519PrivateKey.generate()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "not the bridge's")])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(1)
        .not_valid_before(now)
        .not_valid_after(now + dt.timedelta(days=365))
        .sign(key, None)
    )
    return cert.public_bytes(serialization.Encoding.PEM)


def test_a_server_cert_or_ca_of_another_key_type_is_made_again(tmp_path):
    """A certificate whose key is not RSA does not match the RSA key beside it: made again (it
    raised AttributeError: only RSA keys have public_numbers)."""
    first = credentials(tmp_path)
    other = ed25519_cert()
    first.cert.write_bytes(other)
    fixed = credentials(tmp_path)
    assert fixed.ca.read_bytes() == first.ca.read_bytes() and fixed.cert.read_bytes() != other
    assert handshake(fixed, "localhost")
    first.ca.write_bytes(other)
    renewed = credentials(tmp_path)
    assert renewed.ca.read_bytes() != other and handshake(renewed, "localhost")


def test_given_cert_and_key_are_taken_as_they_are(tmp_path):
    made = credentials(tmp_path / "a")
    given = credentials(tmp_path / "b", cert=made.cert, key=made.key)
    assert given.cert == made.cert and given.key == made.key and given.ca is None
    assert not (tmp_path / "b").exists()
    with pytest.raises(ValueError, match="together"):
        credentials(tmp_path, cert=made.cert)
    with pytest.raises(ValueError, match="--key"):
        credentials(tmp_path, cert=made.cert, key=tmp_path / "missing.key")
    with pytest.raises(ValueError, match="do not load"):
        credentials(tmp_path, cert=made.cert, key=made.ca)  # a certificate is not a key


def test_server_names_cover_the_host_or_every_local_address():
    names = server_names("10.1.2.3")
    assert "localhost" in names and ipaddress.ip_address("10.1.2.3") in names
    assert ipaddress.ip_address("127.0.0.1") in names
    assert len(names) == len(set(names))
    wildcard = server_names("0.0.0.0")
    assert all(ipaddress.ip_address(a) in wildcard for a in local_addresses())
    assert ipaddress.ip_address("0.0.0.0") not in wildcard
    if sys.platform == "linux":
        assert "127.0.0.1" in local_addresses()  # read from the kernel's table


def test_spki_hash_is_base64_sha256(tmp_path):
    import base64

    creds = credentials(tmp_path)
    assert len(base64.b64decode(spki_sha256(creds.cert))) == 32
