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
