"""TLS and mutual TLS on loopback (issue 13): certificates from ``fts-workstation certs``, the shipped
``config/zenoh/tls/`` files (their certificate paths pointed at the test's folder), the real robot side in its
own process, listening on ``tls/`` itself or behind a router that does. A station's certificate gets state,
info and commands; the observer's gets state and info and its commands reach nothing; a peer with no
certificate, with one from another CA, or speaking plain TCP to the TLS port gets nothing. And the
workstation refuses to listen beyond loopback without authentication, saying why."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from fts_workstation import certs
from server.protocol import BusTimeout
from server.protocol.client import Client
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from tests.conftest import free_port
from tests.test_integration.procs import ROOT, SIM, STATION, Topology, assert_nothing_reaches, run_cli, running

pytestmark = pytest.mark.zenoh

SHIPPED = ROOT / "config" / "zenoh" / "tls"
SHIPPED_CERTS = "config/zenoh/tls/certs/"
REFUSED_TIMEOUT = 1.0  # a refused peer's queries: nobody is there to answer, so they end at their timeout


@dataclass
class Pki:
    certs: Path  # ca.pem and every peer's certificate and key
    configs: Path  # the shipped config files, pointed at ``certs``
    other_ca: Path  # a second CA with its own "afd"


def configure(source: Path, target: Path, cert_dir: Path) -> Path:
    text = source.read_text()
    assert SHIPPED_CERTS in text, source
    target.write_text(text.replace(SHIPPED_CERTS, f"{cert_dir}/"))
    return target


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    root = tmp_path_factory.mktemp("tls")
    issued = certs.issue(root / "certs")  # the helper's defaults: every peer, 127.0.0.1 and localhost
    assert issued.ca_created
    certs.issue(root / "other", names=("afd",))
    configs = root / "configs"
    configs.mkdir()
    for path in SHIPPED.glob("*.json5"):
        configure(path, configs / path.name, root / "certs")
    configure(SHIPPED / "station-afd.json5", configs / "impostor-afd.json5", root / "other")
    return Pki(root / "certs", configs, root / "other")


@contextmanager
def session(endpoint: str, config: Path | None, *, mode: str = "peer", timeout: float = 3.0,
            extra: dict[str, str] | None = None) -> Iterator[Client]:
    bus = ZenohBus(ZenohSettings(mode=mode, connect=(endpoint,), config_file=str(config) if config else None,
                                 extra=extra or {}))
    # The station its certificate names (CN afd for station-afd.json5): the ACL gives it only its own keys.
    station = config.stem.removeprefix("station-") if config is not None else None
    try:
        with Client(bus=bus, timeout=timeout, station=station) as client:
            yield client
    finally:
        bus.close()


@contextmanager
def direct(pki: Pki, log: Path) -> Iterator[tuple[str, str]]:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    with running([*SIM, "--zenoh-config", str(pki.configs / "robot.json5"), "--zenoh-listen", endpoint,
                  "--video-rate", "0"], log):
        yield endpoint, "peer"


@contextmanager
def routed(pki: Pki, log: Path) -> Iterator[tuple[str, str]]:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    # zenohd is not installed here; a router-mode session runs the same routing, TLS and ACL code in-process.
    router = ZenohBus(ZenohSettings(mode="router", listen=(endpoint,), config_file=str(pki.configs / "router.json5")))
    try:
        with running([*SIM, "--zenoh-config", str(pki.configs / "robot-via-router.json5"), "--zenoh-connect",
                      endpoint, "--zenoh-mode", "client", "--video-rate", "0"], log):
            yield endpoint, "client"
    finally:
        router.close()


@pytest.fixture(scope="module", params=["direct", "routed"])
def robot(request: pytest.FixtureRequest, pki: Pki, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Topology]:
    """The robot side in its own process with the shipped config/zenoh/tls/ files, listening itself on a free
    tls/ loopback port or behind a router there, and a station session (certificate afd) that has seen its
    first state."""
    log = tmp_path_factory.mktemp(f"tls-{request.param}") / "robot.log"
    start = direct if request.param == "direct" else routed
    with start(pki, log) as (endpoint, mode), session(endpoint, pki.configs / "station-afd.json5",
                                                      mode=mode) as station:
        try:
            station.wait_for_state(timeout=60.0)
        except BusTimeout:
            raise AssertionError(f"the robot side did not start on TLS:\n{log.read_text()}") from None
        yield Topology(request.param, endpoint, mode, station, log)


def test_a_station_with_a_valid_certificate_gets_state_info_and_commands(robot: Topology) -> None:
    station = robot.station
    assert station.wait_for_state().seq > 0
    assert "joint_target" in station.info().verbs
    reply = station.cmd("joint_target", joint="fts_head_pan", q=0.2)
    assert reply["q"] == pytest.approx(0.2)
    station.cmd("joint_target", joint="fts_head_pan", q=0.0)


def test_the_observers_certificate_reads_but_its_commands_reach_nothing(pki: Pki, robot: Topology) -> None:
    with session(robot.endpoint, pki.configs / "observer.json5", mode=robot.mode,
                 timeout=REFUSED_TIMEOUT) as observer:
        assert observer.wait_for_state(timeout=10.0).seq > 0
        assert observer.info(timeout=5.0).verbs
        with pytest.raises(BusTimeout):
            observer.cmd("estop")
    assert not robot.station.wait_for_state().estop


@pytest.mark.parametrize("who", ["no certificate", "another CA's certificate", "plain TCP"])
def test_a_peer_without_a_valid_certificate_gets_nothing(pki: Pki, robot: Topology, who: str) -> None:
    endpoint = robot.endpoint
    if who == "no certificate":
        # It trusts the right CA (so it could check the robot side) but presents nothing itself.
        config, extra = None, {"transport/link/tls/root_ca_certificate": json.dumps(str(pki.certs / "ca.pem"))}
    elif who == "another CA's certificate":
        config, extra = pki.configs / "impostor-afd.json5", {}  # CN afd, signed by the other CA
    else:
        config, extra = None, {}
        endpoint = endpoint.replace("tls/", "tcp/", 1)
    # As a client its one transport fails, so the session does not open at all.
    with pytest.raises(Exception, match="Unable to connect"):
        with session(endpoint, config, mode="client", extra=extra):
            pass
    if robot.mode == "client":
        return  # behind a router everyone is a client: the failed open above is all there is
    # As a peer it opens alone, and nothing reaches it or comes back from it.
    with session(endpoint, config, timeout=REFUSED_TIMEOUT, extra=extra) as stranger:
        assert_nothing_reaches(stranger)
    assert not robot.station.wait_for_state().estop


def test_the_robot_side_refuses_to_listen_beyond_loopback_without_authentication() -> None:
    result = run_cli([*SIM, "--zenoh-listen", "tcp/10.0.0.2:7447"])
    assert result.returncode == 2, result
    assert "refusing to listen on tcp/10.0.0.2:7447 without authentication" in result.stderr
    assert "--insecure" in result.stderr and "config/zenoh/" in result.stderr


def test_a_station_refuses_to_serve_its_page_beyond_loopback() -> None:
    result = run_cli([*STATION, "--host", "0.0.0.0", "--port", str(free_port())])
    assert result.returncode == 2, result
    assert "refusing to serve the web page on --host 0.0.0.0" in result.stderr and "--insecure" in result.stderr
