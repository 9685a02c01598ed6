"""``fts-workstation certs``: a CA and one certificate per peer, named for Zenoh's access control and for
name verification on connect."""

from __future__ import annotations

import ipaddress
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from fts_workstation import certs
from fts_workstation.cli import main


def load(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_every_peer_gets_a_cert_signed_by_the_ca_named_for_acl_and_host_checks(tmp_path: Path) -> None:
    issued = certs.issue(tmp_path, hosts=("127.0.0.1", "localhost", "robot.example.org"))
    assert set(issued.peers) == set(certs.PEERS) == {"robot", "afd", "ssf", "observer", "router"}
    ca = load(issued.ca_cert)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for name, (cert_file, key_file) in issued.peers.items():
        cert = load(cert_file)
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1")]
        assert san.get_values_for_type(x509.DNSName) == ["localhost", "robot.example.org"]
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usage)
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
        assert key_file.read_bytes().startswith(b"-----BEGIN PRIVATE KEY-----")  # PKCS#8, which Zenoh reads
    assert stat.S_IMODE(issued.ca_key.stat().st_mode) == 0o600


def test_a_second_run_reuses_the_ca_so_added_peers_share_the_trust_root(tmp_path: Path) -> None:
    first = certs.issue(tmp_path, names=("robot",))
    ca_bytes = first.ca_cert.read_bytes()
    second = certs.issue(tmp_path, names=("ssf2",))
    assert not second.ca_created and second.ca_cert.read_bytes() == ca_bytes
    load(second.peers["ssf2"][0]).verify_directly_issued_by(load(first.ca_cert))
    third = certs.issue(tmp_path, names=("robot",), new_ca=True)
    assert third.ca_created and third.ca_cert.read_bytes() != ca_bytes


def test_half_a_ca_and_bad_names_are_refused(tmp_path: Path) -> None:
    certs.issue(tmp_path, names=())
    (tmp_path / certs.CA_KEY).unlink()
    with pytest.raises(ValueError, match="only one of"):
        certs.issue(tmp_path, names=("robot",))
    with pytest.raises(ValueError, match="peer name"):
        certs.issue(tmp_path / "other", names=("a/b",))


def test_the_command_writes_into_the_folder_it_is_given(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["certs", "--out", str(tmp_path), "--host", "10.0.0.2", "robot", "afd"]) == 0
    out = capsys.readouterr().out
    assert "CA:" in out and "robot:" in out and "afd:" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afd.key", "afd.pem", "ca.key", "ca.pem", "robot.key",
                                                          "robot.pem"]
    san = load(tmp_path / "robot.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.0.0.2")]
    with pytest.raises(SystemExit):
        main(["certs", "--out", str(tmp_path), "--days", "0"])
