"""ZenohBus over real sessions on loopback: put/subscribe, deferred replies, loopback-only defaults."""

from __future__ import annotations

import threading
import time

import pytest

from server.protocol import BusTimeout, Request
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

pytestmark = pytest.mark.zenoh


@pytest.fixture
def pair(zenoh_endpoint: str):
    server = ZenohBus(ZenohSettings(listen=(zenoh_endpoint,)))
    client = ZenohBus(ZenohSettings(connect=(zenoh_endpoint,)))
    yield server, client
    client.close()
    server.close()


def test_defaults_keep_zenoh_on_loopback_with_scouting_off() -> None:
    config = ZenohSettings(listen=("tcp/127.0.0.1:7447",)).to_config()
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("scouting/gossip/enabled") == "false"
    assert config.get_json("listen/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("connect/endpoints") == "[]"


def test_puts_reach_a_subscriber_in_another_session(pair) -> None:
    server, client = pair
    got: list[bytes] = []
    arrived = threading.Event()
    client.subscribe("fts/state", lambda s: (got.append(s.payload), arrived.set()))
    deadline = time.monotonic() + 5.0
    while not arrived.is_set() and time.monotonic() < deadline:  # the subscription takes a moment to propagate
        server.put("fts/state", b'{"seq":1}')
        arrived.wait(0.05)
    assert got and got[0] == b'{"seq":1}'


def test_a_request_gets_exactly_the_deferred_reply(pair) -> None:
    server, client = pair
    pending: list[Request] = []
    server.serve("fts/cmd/*", pending.append)
    time.sleep(0.3)
    future = client.request_async("fts/cmd/estop", b'{"station":"afd"}', timeout=3.0)
    deadline = time.monotonic() + 3.0
    while not pending and time.monotonic() < deadline:
        time.sleep(0.01)
    assert pending[0].key == "fts/cmd/estop" and pending[0].payload == b'{"station":"afd"}'
    pending[0].reply(b'{"ok":true}')  # from this thread, not Zenoh's
    assert future.result(3.0) == b'{"ok":true}'


def test_a_request_nobody_serves_times_out(pair) -> None:
    _, client = pair
    with pytest.raises(BusTimeout):
        client.request("fts/cmd/nothing", b"{}", timeout=0.3)


def test_command_line_options_build_settings_and_a_config_file_is_used_as_written(tmp_path) -> None:
    import argparse

    from server.protocol.zenoh_bus import add_zenoh_arguments, settings_from_args

    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, default_listen=("tcp/127.0.0.1:7447",))
    defaults = settings_from_args(parser.parse_args([]))
    assert defaults.listen == ("tcp/127.0.0.1:7447",) and defaults.connect == ()
    explicit = settings_from_args(
        parser.parse_args(["--zenoh-listen", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2"])
    )
    assert explicit.listen == ("tcp/127.0.0.1:1",) and explicit.connect == ("tcp/127.0.0.1:2",)

    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:17999"] },'
                    ' scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }')
    from_file = settings_from_args(parser.parse_args(["--zenoh-config", str(path)]))
    assert from_file.listen == () and from_file.config_file == str(path)  # the file's endpoints stand
    config = from_file.to_config()
    assert config.get_json("listen/endpoints") == '["tcp/127.0.0.1:17999"]'
    assert config.get_json("scouting/multicast/enabled") == "false"
