"""Refusing to listen beyond loopback without peer authentication (issue 13, TLS item): the decision on
endpoints, on whole Zenoh configs (the shipped ones included), and a session that is not opened."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from server.protocol.zenoh_bus import (
    InsecureListenError,
    ZenohBus,
    ZenohSettings,
    add_zenoh_arguments,
    check_listen_security,
    endpoint_is_loopback,
    is_loopback_host,
    settings_from_args,
    unprotected_listeners,
    unprotected_listeners_of,
)

CONFIG = Path(__file__).resolve().parents[2] / "config" / "zenoh"


@pytest.mark.parametrize(("host", "loopback"), [
    ("127.0.0.1", True), ("127.3.2.1", True), ("::1", True), ("[::1]", True), ("localhost", True),
    ("LOCALHOST", True), ("0.0.0.0", False), ("", False), ("::", False), ("10.0.0.2", False),
    ("192.168.1.5", False), ("robot.example.org", False), ("localhost.example.org", False),
])
def test_loopback_hosts_are_127_8_and_ipv6_one_and_localhost_only(host: str, loopback: bool) -> None:
    assert is_loopback_host(host) is loopback


@pytest.mark.parametrize(("endpoint", "loopback"), [
    ("tcp/127.0.0.1:7447", True), ("tls/127.0.0.1:7447", True), ("tcp/[::1]:7447", True),
    ("tcp/localhost:7447", True), ("udp/127.0.0.1:7447", True), ("unixsock-stream//tmp/fts.sock", True),
    ("tcp/127.0.0.1:7447#iface=lo", True), ("tcp/127.0.0.1:7447?prio=1", True),
    ("tcp/0.0.0.0:7447", False), ("tcp/[::]:7447", False), ("tls/10.0.0.2:7447", False),
    ("quic/robot.example.org:7447", False), ("tcp/10.0.0.2:7447#iface=eth0", False),
])
def test_an_endpoint_is_loopback_by_its_host(endpoint: str, loopback: bool) -> None:
    assert endpoint_is_loopback(endpoint) is loopback


def test_only_unauthenticated_listeners_beyond_loopback_are_unprotected() -> None:
    endpoints = ["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447", "tls/10.0.0.2:7448"]
    assert unprotected_listeners(endpoints, usrpwd=False, mtls=False) == endpoints[1:]
    # User/password holds on every link; mutual TLS only on tls/ (and quic/): a tcp/ listener beside it is open.
    assert unprotected_listeners(endpoints, usrpwd=True, mtls=False) == []
    assert unprotected_listeners(endpoints, usrpwd=False, mtls=True) == ["tcp/10.0.0.2:7447"]
    # The endpoint's own link settings count too.
    assert unprotected_listeners(["tls/10.0.0.2:7448#enable_mtls=true"], usrpwd=False, mtls=False) == []
    assert unprotected_listeners(["tcp/10.0.0.2:7447#enable_mtls=true"], usrpwd=False, mtls=False) == [
        "tcp/10.0.0.2:7447#enable_mtls=true"]
    assert unprotected_listeners([], usrpwd=False, mtls=False) == []


def test_configs_are_judged_by_their_endpoints_auth_and_tls_settings() -> None:
    wide = ("tcp/0.0.0.0:7447",)
    assert unprotected_listeners_of(ZenohSettings(listen=wide).to_config()) == list(wide)
    assert unprotected_listeners_of(ZenohSettings(listen=("tcp/127.0.0.1:7447",)).to_config()) == []
    usrpwd = ZenohSettings(listen=wide, config_file=str(CONFIG / "robot.json5")).to_config()
    assert unprotected_listeners_of(usrpwd) == []
    tls = str(CONFIG / "tls" / "robot.json5")
    assert unprotected_listeners_of(ZenohSettings(listen=("tls/10.0.0.2:7447",), config_file=tls).to_config()) == []
    assert unprotected_listeners_of(ZenohSettings(listen=wide, config_file=tls).to_config()) == list(wide)
    # mTLS asked for without a CA to check against authenticates nobody.
    no_ca = ZenohSettings(listen=("tls/10.0.0.2:7447",), extra={"transport/link/tls/enable_mtls": "true"})
    assert unprotected_listeners_of(no_ca.to_config()) == ["tls/10.0.0.2:7447"]


def test_a_config_file_without_listen_endpoints_gets_zenohs_every_interface_default(tmp_path: Path) -> None:
    bare = tmp_path / "bare.json5"
    bare.write_text('{ scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }')
    assert unprotected_listeners_of(ZenohSettings(config_file=str(bare)).to_config()) != []
    per_mode = tmp_path / "per-mode.json5"
    per_mode.write_text(json.dumps({"listen": {"endpoints": {"peer": ["tcp/127.0.0.1:1"],
                                                             "router": ["tcp/0.0.0.0:2"]}}}))
    assert unprotected_listeners_of(ZenohSettings(mode="peer", config_file=str(per_mode)).to_config()) == []
    assert unprotected_listeners_of(ZenohSettings(mode="router", config_file=str(per_mode)).to_config()) == [
        "tcp/0.0.0.0:2"]


@pytest.mark.parametrize("path", sorted(CONFIG.glob("**/*.json5")), ids=lambda p: str(p.relative_to(CONFIG)))
def test_every_shipped_config_that_listens_protects_a_listener_beyond_loopback(path: Path) -> None:
    config = ZenohSettings(config_file=str(path)).to_config()
    listens = json.loads(config.get_json("listen/endpoints"))
    if not listens:
        return  # a station, observer or router client: it listens nowhere
    protocol = listens[0].partition("/")[0]
    moved = ZenohSettings(listen=(f"{protocol}/10.0.0.2:7447",), config_file=str(path)).to_config()
    assert unprotected_listeners_of(moved) == []


def test_a_session_is_not_opened_and_the_reason_says_why_and_how() -> None:
    with pytest.raises(InsecureListenError) as refused:
        ZenohBus(ZenohSettings(listen=("tcp/0.0.0.0:0",)))
    text = str(refused.value)
    assert "tcp/0.0.0.0:0" in text and "without authentication" in text and "--insecure" in text
    assert "config/zenoh/" in text


def test_insecure_lets_it_listen_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    # Judged only: a test never opens a listener beyond loopback.
    check_listen_security(ZenohSettings(listen=("tcp/0.0.0.0:7447",)).to_config(), insecure=True)
    assert "without authentication (--insecure)" in caplog.text


def test_the_command_line_exits_with_the_reason(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="fts-test")
    add_zenoh_arguments(parser, default_listen=("tcp/127.0.0.1:7447",))
    with pytest.raises(SystemExit) as exited:
        settings_from_args(parser.parse_args(["--zenoh-listen", "tcp/10.0.0.2:7447"]))
    assert exited.value.code == 2
    assert "refusing to listen on tcp/10.0.0.2:7447 without authentication" in capsys.readouterr().err
    assert settings_from_args(parser.parse_args(["--zenoh-listen", "tcp/10.0.0.2:7447", "--insecure"])).insecure
    assert not settings_from_args(parser.parse_args([])).insecure
