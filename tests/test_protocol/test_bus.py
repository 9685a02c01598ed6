"""Key-expression matching, MemoryBus semantics, key building."""

from __future__ import annotations

import threading

import pytest

from server.protocol import BusTimeout, Keys, MemoryBus, Request
from server.protocol.bus import key_matches


@pytest.mark.parametrize(
    ("expr", "key", "expected"),
    [
        ("fts/state", "fts/state", True),
        ("fts/cmd/*", "fts/cmd/estop", True),
        ("fts/cmd/*", "fts/cmd/a/b", False),
        ("fts/input/**", "fts/input/minimaster/left", True),
        ("fts/**", "fts", True),
        ("fts/*/left", "fts/minimaster/left", True),
        ("fts/state", "fts/statex", False),
    ],
)
def test_key_matching_follows_zenoh_wildcards(expr: str, key: str, expected: bool) -> None:
    assert key_matches(expr, key) is expected


def test_keys_build_contract_names_and_refuse_wildcards() -> None:
    k = Keys()
    assert (k.state, k.info, k.cmd("estop"), k.input("minimaster/left"), k.video("fts_head")) == (
        "fts/state", "fts/info", "fts/cmd/estop", "fts/input/minimaster/left", "fts/video/fts_head")
    assert k.station("afd", "panel") == "fts/station/afd/panel"
    assert k.verb_of("fts/cmd/joint_target") == "joint_target"
    assert k.verb_of("fts/state") == ""
    for bad in ("*", "a/b", "", "x?y", "$*"):
        with pytest.raises(ValueError):
            k.cmd(bad)
    with pytest.raises(ValueError):
        Keys("fts/**")


def test_memory_bus_delivers_to_matching_subscribers_only() -> None:
    bus = MemoryBus()
    got: list[str] = []
    sub = bus.subscribe("fts/input/**", lambda s: got.append(s.key))
    bus.put("fts/input/thc", b"{}")
    bus.put("fts/state", b"{}")
    sub.close()
    bus.put("fts/input/rhc", b"{}")
    assert got == ["fts/input/thc"]


def test_memory_bus_request_waits_for_a_deferred_reply() -> None:
    bus = MemoryBus()
    pending: list[Request] = []
    bus.serve("fts/cmd/*", pending.append)
    future = bus.request_async("fts/cmd/estop", b"{}", timeout=2.0)
    assert not future.done()
    threading.Timer(0.05, lambda: pending[0].reply(b'{"ok":true}')).start()
    assert future.result(2.0) == b'{"ok":true}'
    with pytest.raises(RuntimeError, match="already answered"):
        pending[0].reply(b"again")


def test_memory_bus_request_times_out_or_fails_fast() -> None:
    bus = MemoryBus()
    with pytest.raises(BusTimeout, match="nothing serves"):
        bus.request("fts/cmd/estop")
    bus.serve("fts/cmd/*", lambda req: None)  # never replies
    with pytest.raises(BusTimeout, match="within"):
        bus.request("fts/cmd/estop", timeout=0.1)


def test_every_server_sees_a_request_and_declines_leave_one_reply() -> None:
    bus = MemoryBus()
    seen: list[str] = []

    def robot(req: Request) -> None:
        seen.append("robot")
        req.decline()

    def station(req: Request) -> None:
        seen.append("station")
        req.reply(b'{"ok":true}')

    bus.serve("fts/cmd/*", robot)
    bus.serve("fts/cmd/pdp_press", station)
    assert bus.request("fts/cmd/pdp_press", b"{}") == b'{"ok":true}'
    assert seen == ["robot", "station"]


def test_a_request_every_server_declines_fails_at_once() -> None:
    bus = MemoryBus()
    bus.serve("fts/cmd/*", lambda req: req.decline())
    with pytest.raises(BusTimeout, match="declined"):
        bus.request("fts/cmd/pdp_press", timeout=5.0)
