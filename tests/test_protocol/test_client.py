"""The typed client drops nothing silently: a command-log entry that does not decode is logged and counted."""

from __future__ import annotations

import logging

import pytest

from server.protocol import MemoryBus, codec
from server.protocol import messages as m
from server.protocol.client import Client


def test_a_bad_command_log_entry_is_warned_about_and_counted(caplog: pytest.LogCaptureFixture) -> None:
    bus = MemoryBus()
    heard: list[m.CommandLogEntry] = []
    with Client(bus=bus) as client:
        client.on_command_log(heard.append)
        entry = m.CommandLogEntry(seq=1, wall_time=1.7e9, sim_time=0.5, verb="estop", station="afd", args={},
                                  ok=True, error=None)
        with caplog.at_level(logging.WARNING, logger="server.protocol.client"):
            bus.put("fts/log/cmd", codec.encode(entry))
            bus.put("fts/log/cmd", b'{"seq": "one"}')
            bus.put("fts/log/cmd", b"not json")
        assert heard == [entry]
        assert client.bad_log_entries == 2
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 2 and "dropped a command-log entry on fts/log/cmd" in warnings[0].getMessage()


def test_the_reply_timeout_follows_the_link_and_a_timeout_says_what_was_waited(monkeypatch) -> None:  # noqa: ANN001
    """Issue 20: under a 4 s loop ``fts-client info`` and ``cmd`` timed out at the default 3 s."""
    import server.protocol.client as client_module
    from server.protocol.errors import BusTimeout

    bus = MemoryBus()
    bus.serve("fts/station/*/cmd/*", lambda req: None)  # handled, never answered in time
    with Client(bus=bus, timeout=3.0) as client:
        assert client.reply_timeout() == 3.0 and client.link_round_trip() is None
        client._info_link = {"delay_up_s": 1.0, "delay_down_s": 1.0, "jitter_s": 0.1}  # as info() keeps it
        assert client.link_round_trip() == pytest.approx((2.2, "fts/info"))
        assert client.reply_timeout() == pytest.approx(4.2)
        state = m.State(seq=1, sim_time=0.0, wall_time=0.0, joints={}, mode={}, estop=False,
                        link=m.LinkState(delay_up_s=2.0, delay_down_s=2.0))
        bus.put("fts/state", codec.encode(state))
        assert client.link_round_trip() == (4.0, "fts/state"), "the live link wins over the start-up one"
        assert client.reply_timeout() == pytest.approx(6.0)
        monkeypatch.setattr(client_module, "LINK_MARGIN_S", 0.01)
        bus.put("fts/state", codec.encode(m.State(seq=2, sim_time=0.0, wall_time=0.0, joints={}, mode={}, estop=False,
                                                  link=m.LinkState(delay_up_s=0.05, delay_down_s=0.05))))
        client.timeout = 0.02
        assert client.reply_timeout() == pytest.approx(0.11)
        client.timeout = 0.5
        assert client.reply_timeout() == 0.5, "the default where it is longer"
        client.timeout = 0.02
        with pytest.raises(BusTimeout) as exc:
            client.cmd("estop")
        assert ("(waited 0.1 s: the link's round trip 0.1 s (from fts/state) + 0.01 s; state arrives, so the robot "
                "side runs)") in str(exc.value)
        with pytest.raises(BusTimeout, match=r"waited 0.0 s: the timeout asked for"):
            client.cmd("estop", timeout=0.01)
