"""TLS for a run: a run CA, one certificate and key per role, their Zenoh settings, and their checks.

``make_run_pki`` makes a certificate authority for one run, signs one certificate per role (the
role's name as common name, so that the router's ACL can match ``cert_common_names``) and one per
router (its host names and addresses as subject alternative names, so that clients verify whom they
reach), writes the keys owner-only and then forgets the CA's key: nobody can add an identity to a run
afterwards (its ACL is fixed when the router opens anyway).

``check_config`` reads the TLS files a Zenoh configuration names and refuses, with one sentence naming
the file, what would otherwise fail later or silently: a missing, unparsable, expired or not yet valid
certificate, one not signed by the configured CA, one issued to another role, a key that does not
belong to its certificate, a key that group or others may read.

``cryptography`` is imported where certificates are made or read: every role's session passes here,
most of them without TLS.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from comms.bus.private import private_dir, private_write, public_write, shared_by_others

if TYPE_CHECKING:
    from cryptography import x509

VALID_DAYS = 30
SECURE_PROTOCOLS = ("tls", "quic")
LOOPBACK_NAMES = ("localhost",)
UNIX_SOCKET = "unixsock-stream"  # Zenoh's link over a Unix socket: never leaves this machine


class TlsError(ValueError):
    """A TLS file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class TlsFiles:
    """What one role needs: the run CA's certificate, its own certificate and its private key."""

    ca: Path
    cert: Path
    key: Path


def _name(common_name: str) -> x509.Name:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _alt_names(names: list[str]) -> list[x509.GeneralName]:
    from cryptography import x509

    out: list[x509.GeneralName] = []
    for n in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return out


def _issue(ca_key, ca_name: x509.Name, common_name: str, alt_names: list[str], *, server: bool,
           not_before: dt.datetime, not_after: dt.datetime):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = ec.generate_private_key(ec.SECP256R1())
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH] + ([ExtendedKeyUsageOID.SERVER_AUTH] if server else [])
    builder = (x509.CertificateBuilder()
               .subject_name(_name(common_name)).issuer_name(ca_name).public_key(key.public_key())
               .serial_number(x509.random_serial_number())
               .not_valid_before(not_before).not_valid_after(not_after)
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, key_encipherment=False, content_commitment=False,
                                            data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                            crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage(usages), critical=False))
    if alt_names:
        builder = builder.add_extension(x509.SubjectAlternativeName(_alt_names(alt_names)), critical=False)
    return key, builder.sign(ca_key, hashes.SHA256())


def _pem(cert: x509.Certificate) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def _key_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def make_run_pki(directory: Path, run: str, roles: list[str], routers: dict[str, list[str]], *,
                 valid_days: float = VALID_DAYS, now: dt.datetime | None = None) -> dict[str, TlsFiles]:
    """``directory/ca.pem`` and ``<name>.pem``/``<name>.key`` for every role and router.

    ``routers`` maps each router's name to the host names and addresses clients reach it by. A router's
    certificate serves both its listener and its links to other routers (server and client use)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec

    private_dir(directory)
    now = now or dt.datetime.now(dt.UTC)
    not_before, not_after = now - dt.timedelta(minutes=5), now + dt.timedelta(days=valid_days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name(f"mrta run {run} CA")
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(not_before).not_valid_after(not_after)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=False, key_encipherment=False, content_commitment=False,
                                       data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                       crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    ca_path = public_write(directory / "ca.pem", _pem(ca))
    out: dict[str, TlsFiles] = {}
    identities: list[tuple[str, list[str], bool]] = [(r, [], False) for r in roles]
    identities += [(r, names, True) for r, names in routers.items()]
    for name, alt_names, server in identities:
        key, cert = _issue(ca_key, ca_name, name, alt_names, server=server, not_before=not_before,
                           not_after=not_after)
        cert_path = public_write(directory / f"{name}.pem", _pem(cert))
        out[name] = TlsFiles(ca_path, cert_path, private_write(directory / f"{name}.key", _key_pem(key)))
    return out


def client_tls(files: TlsFiles) -> dict:
    """``transport.link.tls`` of a client: verify the router by the run CA, show its own certificate."""
    return {"root_ca_certificate": str(files.ca), "enable_mtls": True,
            "connect_certificate": str(files.cert), "connect_private_key": str(files.key),
            "verify_name_on_connect": True, "close_link_on_expiration": True}


def router_tls(files: TlsFiles) -> dict:
    """``transport.link.tls`` of a router: its certificate on the listener, clients' certificates
    required and verified by the run CA; the same certificate on its links to other routers."""
    return {**client_tls(files), "listen_certificate": str(files.cert), "listen_private_key": str(files.key)}


# --- checks -----------------------------------------------------------------------------------------

def _load_cert(path: Path, what: str) -> x509.Certificate:
    from cryptography import x509

    if not path.is_file():
        raise TlsError(f"{path}: {what} does not exist")
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except (ValueError, OSError) as e:
        raise TlsError(f"{path}: not a PEM certificate ({e})") from None


def _check_dates(path: Path, cert: x509.Certificate, now: dt.datetime) -> None:
    if cert.not_valid_after_utc <= now:
        raise TlsError(f"{path}: certificate expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC")
    if cert.not_valid_before_utc > now:
        raise TlsError(f"{path}: certificate not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC")


def common_name(cert: x509.Certificate) -> str:
    from cryptography.x509.oid import NameOID

    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else ""


def check_identity(ca: Path, cert_path: Path, key_path: Path, *, role: str | None = None,
                   now: dt.datetime | None = None) -> x509.Certificate:
    """Refuse (TlsError) a CA, certificate or key that cannot make a valid mutual TLS identity."""
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives import serialization

    now = now or dt.datetime.now(dt.UTC)
    ca_cert = _load_cert(ca, "CA certificate")
    _check_dates(ca, ca_cert, now)
    cert = _load_cert(cert_path, "certificate")
    _check_dates(cert_path, cert, now)
    try:
        cert.verify_directly_issued_by(ca_cert)
    except (ValueError, TypeError, InvalidSignature):
        raise TlsError(f"{cert_path}: not signed by the CA in {ca} (another run's certificate or CA?)") from None
    if role is not None and common_name(cert) != role:
        raise TlsError(f"{cert_path}: certificate is issued to {common_name(cert)!r}, this role is {role!r}")
    if not key_path.is_file():
        raise TlsError(f"{key_path}: private key does not exist")
    mode = shared_by_others(key_path)
    if mode is not None:
        raise TlsError(f"{key_path}: private key is accessible to group or others (mode {mode:04o}); "
                       "chmod 600 it")
    try:
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    except (ValueError, TypeError, OSError) as e:
        raise TlsError(f"{key_path}: not an unencrypted PEM private key ({e})") from None
    spki = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    if key.public_key().public_bytes(*spki) != cert.public_key().public_bytes(*spki):
        raise TlsError(f"{key_path}: private key does not belong to the certificate {cert_path}")
    return cert


def tls_section(conf: zenoh.Config) -> dict:
    return json.loads(conf.get_json("transport/link/tls")) or {}


def check_config(conf: zenoh.Config, role: str | None = None) -> None:
    """Check every TLS file a session configuration names (the identities it connects and listens with)."""
    tls = tls_section(conf)
    ca = tls.get("root_ca_certificate")
    pairs = [(tls.get(f"{side}_certificate"), tls.get(f"{side}_private_key"), side) for side in ("connect", "listen")]
    for cert, key, side in pairs:
        if cert is None and key is None:
            continue
        if cert is None or key is None:
            raise TlsError(f"{cert or key}: transport.link.tls.{side}_certificate and _private_key go together")
        if ca is None:
            raise TlsError(f"{cert}: no transport.link.tls.root_ca_certificate to verify the other side with")
        check_identity(Path(ca), Path(cert), Path(key), role=role if side == "connect" else None)
    if ca is not None and all(c is None for c, _, _ in pairs):
        _check_dates(Path(ca), _load_cert(Path(ca), "CA certificate"), dt.datetime.now(dt.UTC))


def endpoints(conf: zenoh.Config, section: str) -> list[str]:
    """A configuration's ``connect`` or ``listen`` endpoints."""
    value = json.loads(conf.get_json(f"{section}/endpoints")) or []
    if isinstance(value, dict):  # per mode: the ones of this session's mode
        return list(value.get(json.loads(conf.get_json("mode")) or "peer") or [])
    return list(value)


def is_loopback(endpoint: str) -> bool:
    """Whether an endpoint ``proto/host:port[#...]`` stays on this machine (a Unix socket always does)."""
    if endpoint.startswith(f"{UNIX_SOCKET}/"):
        return True
    address = endpoint.split("/", 1)[-1].split("#", 1)[0].split("?", 1)[0]
    host = address.rsplit(":", 1)[0].strip("[]")
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        found = {str(info[4][0]) for info in socket.getaddrinfo(host, None)}
    except OSError:
        return False
    return bool(found) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in found)


def plaintext_off_loopback(conf: zenoh.Config) -> str | None:
    """The first endpoint a session would use in clear off this machine, if any."""
    for section in ("listen", "connect"):
        for e in endpoints(conf, section):
            if e.split("/", 1)[0] not in SECURE_PROTOCOLS and not is_loopback(e):
                return f"{section} endpoint {e}"
    return None
