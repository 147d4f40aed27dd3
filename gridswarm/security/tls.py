"""TLS for a run's transport (``security.transport = "tls"``): a per-run CA and one certificate per identity.

What "tls" means: every link to the run's router is mutual TLS — the router presents a certificate signed by the
run's CA, every client presents its own (common name = its login name), and a client without one, or with one
another CA signed, is refused during the handshake. On top of that the sessions log in with usrpwd exactly as
with ``transport = "usrpwd"``, and the router's access control names each subject by username *and* certificate
common name, so a stolen password alone cannot speak for an agent, and neither can a stolen certificate alone.

The CA's private key signs the run's certificates and is then thrown away: nobody can issue another one later.
Files live beside the run's credentials file, in ``tls/`` (keys mode 0600): ``ca.pem``, and per identity
``<name>.pem`` / ``<name>.key`` (``/`` in a name becomes ``-``). Zenoh reads them through ``transport/link/tls``.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gridswarm.errors import GridswarmError

if TYPE_CHECKING:
    from cryptography import x509

    from gridswarm.config.scenario import Scenario

__all__ = ["ROUTER", "TlsError", "issue", "issue_for_run", "settings", "tls_folder"]

ROUTER = "router"  # the identity of the run's router certificate
VALID_DAYS = 7  # a run's certificates outlive any run; a new run issues new ones


class TlsError(GridswarmError):
    pass


def tls_folder(credentials: str | Path) -> Path:
    """Where a run keeps its TLS files: beside its credentials file."""
    return Path(credentials).parent / "tls"


def _stem(name: str) -> str:
    return name.replace("/", "-")


def issue_for_run(scenario: Scenario, credentials: str | Path) -> Path:
    """Issue the run's certificates beside its credentials file: one per transport identity
    (`ProcessPlan.login_groups`, the viewer) and the router's, valid for the host of every endpoint it listens on.
    Returns the folder."""
    from gridswarm.names import VIEWER
    from gridswarm.plan import ProcessPlan

    bus = scenario.bus
    folder = tls_folder(credentials)
    identities = [*ProcessPlan.of(scenario).login_groups(), VIEWER]
    issue(folder, identities, [_host(e) for e in [bus.rendezvous, *(bus.listen or [])]])
    return folder


def issue(folder: Path, identities: Iterable[str], router_hosts: Iterable[str]) -> None:
    """Write a new CA certificate, a server certificate for the router (valid for ``router_hosts``: IPs or DNS
    names, checked by clients) and a client certificate per identity, each with its own P-256 key."""
    # cryptography takes a few hundred ms to import: only the launcher, once per run, pays for it
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    folder.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"gridswarm run CA {os.urandom(4).hex()}")])
    ca = (
        _builder(ca_name, ca_name, ca_key.public_key(), now)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
                                     encipher_only=False, decipher_only=False), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    (folder / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    sans = [_san(h) for h in dict.fromkeys([*router_hosts, "localhost"])]
    for name in [ROUTER, *identities]:
        key = ec.generate_private_key(ec.SECP256R1())
        usage = ExtendedKeyUsageOID.SERVER_AUTH if name == ROUTER else ExtendedKeyUsageOID.CLIENT_AUTH
        builder = (
            _builder(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]), ca_name, key.public_key(), now)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
        )
        if name == ROUTER:
            builder = builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
        cert = builder.sign(ca_key, hashes.SHA256())
        (folder / f"{_stem(name)}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _write_secret(folder / f"{_stem(name)}.key", key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))


def settings(folder: Path, identity: str) -> dict[str, Any]:
    """Zenoh ``transport/link/tls`` of one identity: the router listens with mutual TLS, a client connects with
    its own certificate and checks the router's name."""
    cert, key = folder / f"{_stem(identity)}.pem", folder / f"{_stem(identity)}.key"
    missing = [p for p in (folder / "ca.pem", cert, key) if not p.is_file()]
    if missing:
        raise TlsError(f"TLS transport: no {', '.join(map(str, missing))} for {identity!r} (the launcher issues "
                       "them per run)")
    # enable_mtls on both sides: a client presents its certificate only when it is set
    common = {"root_ca_certificate": str(folder / "ca.pem"), "enable_mtls": True, "close_link_on_expiration": True}
    if identity == ROUTER:
        return {**common, "listen_private_key": str(key), "listen_certificate": str(cert)}
    return {**common, "connect_private_key": str(key), "connect_certificate": str(cert),
            "verify_name_on_connect": True}


def _host(endpoint: str) -> str:
    """The host of ``proto/host:port`` (brackets of an IPv6 address removed)."""
    return endpoint.split("/", 1)[-1].rpartition(":")[0].strip("[]")


def _builder(subject: x509.Name, issuer: x509.Name, public_key: Any, now: dt.datetime) -> x509.CertificateBuilder:
    from cryptography import x509

    return (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(public_key)
            .serial_number(x509.random_serial_number()).not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=VALID_DAYS)))


def _san(host: str) -> x509.GeneralName:
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _write_secret(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
