"""``fts-workstation certs``: a private certificate authority and one certificate per peer, for Zenoh TLS and
mutual TLS (``config/zenoh/tls/``, docs/deploy.md).

Each peer's certificate carries its name as the common name, which is what Zenoh's access control matches
(``cert_common_names``), and the hosts it may be reached by as subject alternative names, which is what a
connecting peer checks (``verify_name_on_connect``). Keys are ECDSA P-256 in PKCS#8 PEM, written readable by
the owner only. An existing CA in the folder is reused, so peers can be added later with the same trust root.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

PEERS = ("robot", "afd", "ssf", "observer", "router")
"""The peers of the shipped configs (config/zenoh/tls/): the robot side, two stations, an observer, a router."""
DEFAULT_HOSTS = ("127.0.0.1", "localhost")
DEFAULT_DIR = Path("config/zenoh/tls/certs")
CA_CERT = "ca.pem"
CA_KEY = "ca.key"
DEFAULT_DAYS = 365


@dataclass(frozen=True)
class Issued:
    """The files one run wrote: the CA's (``ca_created`` False if it was reused) and each peer's."""

    ca_cert: Path
    ca_key: Path
    ca_created: bool
    peers: dict[str, tuple[Path, Path]]  # name -> (certificate, key)


def cert_path(folder: Path, name: str) -> Path:
    return folder / f"{name}.pem"


def key_path(folder: Path, name: str) -> Path:
    return folder / f"{name}.key"


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    # Created 0600 from the start: a key must never be readable by others, not even for a moment.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(data)
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_TRUNC


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def _validity(days: int) -> tuple[datetime.datetime, datetime.datetime]:
    now = datetime.datetime.now(datetime.timezone.utc)
    # An hour back: a peer whose clock is a little behind must not see a certificate from the future.
    return now - datetime.timedelta(hours=1), now + datetime.timedelta(days=days)


def make_ca(common_name: str = "FTS workstation CA", days: int = 10 * DEFAULT_DAYS
            ) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A self-signed CA certificate that may sign peer certificates only (path length 0)."""
    key = _new_key()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    start, end = _validity(days)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name).issuer_name(name).public_key(key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                     crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return cert, key


def make_peer(name: str, hosts: Sequence[str], ca_cert: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey,
              days: int = DEFAULT_DAYS) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A peer certificate with common name ``name`` and ``hosts`` as SANs, good as TLS server and client
    (a Zenoh peer both listens and connects)."""
    if not name or "/" in name:
        raise ValueError(f"peer name {name!r}: must be non-empty, without '/'")
    key = _new_key()
    start, end = _validity(days)
    builder = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject).public_key(key.public_key())
        .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=True, key_cert_sign=False,
                                     crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                       critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
    )
    if hosts:
        builder = builder.add_extension(_san(hosts), critical=False)
    return builder.sign(ca_key, hashes.SHA256()), key


def issue(folder: Path, names: Sequence[str] = PEERS, hosts: Sequence[str] = DEFAULT_HOSTS,
          days: int = DEFAULT_DAYS, new_ca: bool = False) -> Issued:
    """Writes ``ca.pem``/``ca.key`` (unless both exist and ``new_ca`` is False) and ``<name>.pem``/``<name>.key``
    for each name into ``folder``.

    Raises:
        ValueError: For a bad name or host, or a folder holding only half a CA.
    """
    folder.mkdir(parents=True, exist_ok=True)
    ca_cert_file, ca_key_file = folder / CA_CERT, folder / CA_KEY
    reuse = not new_ca and ca_cert_file.exists() and ca_key_file.exists()
    if not new_ca and ca_cert_file.exists() != ca_key_file.exists():
        raise ValueError(f"{folder} holds only one of {CA_CERT} and {CA_KEY}; pass --new-ca to replace the CA")
    if reuse:
        ca_cert = x509.load_pem_x509_certificate(ca_cert_file.read_bytes())
        loaded = serialization.load_pem_private_key(ca_key_file.read_bytes(), password=None)
        if not isinstance(loaded, ec.EllipticCurvePrivateKey):
            raise ValueError(f"{ca_key_file} is not an EC key this helper wrote; pass --new-ca")
        ca_key = loaded
    else:
        ca_cert, ca_key = make_ca()
        _write_key(ca_key_file, ca_key)
        _write_cert(ca_cert_file, ca_cert)
    peers: dict[str, tuple[Path, Path]] = {}
    for name in names:
        cert, key = make_peer(name, hosts, ca_cert, ca_key, days)
        _write_key(key_path(folder, name), key)
        _write_cert(cert_path(folder, name), cert)
        peers[name] = (cert_path(folder, name), key_path(folder, name))
    return Issued(ca_cert_file, ca_key_file, not reuse, peers)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fts-workstation certs",
        description="Make a private CA and one certificate per peer for Zenoh TLS / mutual TLS "
                    "(config/zenoh/tls/, docs/deploy.md). An existing CA in the folder is reused.")
    parser.add_argument("names", nargs="*", default=list(PEERS), metavar="NAME",
                        help=f"peer names, each the certificate's common name (default: {' '.join(PEERS)})")
    parser.add_argument("--out", type=Path, default=DEFAULT_DIR, metavar="DIR",
                        help="folder to write into (default %(default)s, where the shipped configs look)")
    parser.add_argument("--host", action="append", default=None, metavar="HOST",
                        help="a DNS name or IP address peers reach each other by, written into every "
                             f"certificate (repeatable; default {' '.join(DEFAULT_HOSTS)})")
    parser.add_argument("--days", type=int, default=DEFAULT_DAYS,
                        help="peer certificates' validity in days (default %(default)s)")
    parser.add_argument("--new-ca", action="store_true",
                        help="replace the folder's CA (every peer then needs a new certificate)")
    return parser


def main(argv: Sequence[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(list(argv))
    if args.days <= 0:
        parser.error("--days must be positive")
    try:
        issued = issue(args.out, args.names, tuple(args.host or DEFAULT_HOSTS), args.days, args.new_ca)
    except ValueError as exc:
        parser.error(str(exc))
    print(f"CA: {issued.ca_cert} ({'new' if issued.ca_created else 'reused'}); key {issued.ca_key}: keep it off "
          "the peers' machines")
    for name, (cert, key) in issued.peers.items():
        print(f"{name}: {cert} {key}")
    return 0
