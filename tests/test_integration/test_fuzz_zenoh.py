"""The hostile values of tests/hostile.py against the robot side in its own process, over Zenoh (issue 13): a
1 MB payload, 10**400 and 1e400, deep nesting and unicode on every verb get a clear refusal, on every input
device are dropped and counted, and the robot side carries on unchanged, with no internal error."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from server.protocol.client import Client
from server.protocol.keys import Keys
from tests.hostile import HUGE, MEGABYTE, OTHERS, VALID, VALID_INPUTS, clean, field_name, leaves, with_raw
from tests.test_integration.procs import robot_side, wait_for

pytestmark = pytest.mark.zenoh


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Client, Any]]:
    with robot_side(tmp_path_factory.mktemp("fuzz") / "sim.log", "--video-rate", "0") as running_sim:
        yield running_sim


def first(body: dict[str, Any], numeric: bool) -> tuple[Any, ...] | None:
    for path, value in leaves(body):
        is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if is_number == numeric and not isinstance(value, (list, dict)):
            return path
    return None


def test_every_verb_refuses_hostile_payloads_over_zenoh_and_the_robot_side_carries_on(sim) -> None:
    _, client, _ = sim
    before = client.wait_for_state()
    afd = Client(bus=client.bus, station="afd", timeout=client.timeout)  # VALID's bodies are afd's
    for verb, body in VALID.items():
        cases: list[tuple[str, bytes]] = []
        if (number := first(body, numeric=True)) is not None:
            cases += [(f"{field_name(number)}: number too large", with_raw(body, number, HUGE)),
                      (f"{field_name(number)}: number too large", with_raw(body, number, "-1e400"))]
        target = first(body, numeric=False) or number
        assert target is not None, verb
        cases += [("256 KiB", with_raw(body, target, MEGABYTE))]
        cases += [("", with_raw(body, target, raw)) for _, raw in OTHERS]
        for expected, payload in cases:
            reply = afd.request(verb, payload)
            assert not reply.ok and reply.error, (verb, expected)
            assert expected in reply.error and not reply.error.startswith("internal error"), (verb, reply.error[:200])
            assert clean(reply.error), reply.error[:200]
    afd.close()
    after = client.wait_for_state(newer_than=before.seq)
    assert after.mode == before.mode and not after.estop
    rejected = client.diagnostics()["rejected"]
    assert "internal_error" not in rejected and rejected.get("joint_target", 0) >= 6, rejected


def test_every_input_device_drops_and_counts_hostile_samples_over_zenoh(sim) -> None:
    _, client, _ = sim
    keys = Keys()
    for device, body in VALID_INPUTS.items():
        number = first(body, numeric=True)
        assert number is not None, device
        for raw in (HUGE, "1e400", MEGABYTE, OTHERS[0][1]):
            refused = client.diagnostics()["rejected"].get("input", 0)
            # Latest wins per tick: one sample at a time, each counted before the next is sent. Inputs go out
            # with congestion control DROP (a late sample is worth nothing), so on a loaded machine the 1 MB one
            # can be dropped in the transport and never arrive: it is sent again until one is counted.
            for attempt in range(5):
                client.bus.put(keys.station_input("afd", device), with_raw(body, number, raw))
                try:
                    wait_for(lambda: client.diagnostics()["rejected"].get("input", 0) > refused, 4.0,
                             f"{device} {raw[:10]!r} counted")
                    break
                except AssertionError:
                    if attempt == 4:
                        raise
    rejected = client.diagnostics()["rejected"]
    assert "input_internal_error" not in rejected, rejected
    assert rejected["input"] >= 4 * len(VALID_INPUTS)
    assert not client.wait_for_state().estop
