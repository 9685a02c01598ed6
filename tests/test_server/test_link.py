"""The simulated space-ground link (issue 6 item 1): parameters, loss, video cap, delays both ways, order
under jitter, and the link verb."""

from __future__ import annotations

import json
import random
import threading
import time

import pytest

from server.bridge import SimNode
from server.link import LinkedBus, LinkModel, LinkParams
from server.link.model import LinkError
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop


@pytest.mark.parametrize("bad", [{"delay_up_s": -0.1}, {"delay_down_s": 10.5}, {"jitter_s": 3.0},
                                 {"loss": 1.0}, {"loss": float("nan")}, {"video_bps": -1.0}])
def test_out_of_range_parameters_are_refused_and_change_nothing(bad: dict) -> None:
    link = LinkModel(LinkParams(delay_up_s=1.0))
    with pytest.raises(LinkError):
        link.update(**bad)
    assert link.params == LinkParams(delay_up_s=1.0)


def test_loss_drops_about_that_fraction_and_counts_it() -> None:
    link = LinkModel(LinkParams(delay_down_s=0.5, loss=0.3), rng=random.Random(7))
    fates = [link.delay("down") for _ in range(4000)]
    lost = sum(f is None for f in fates)
    assert lost == link.lost["down"] and 0.27 < lost / 4000 < 0.33
    assert all(f == 0.5 for f in fates if f is not None)


def test_the_video_cap_drops_frames_beyond_the_bandwidth() -> None:
    link = LinkModel(LinkParams(video_bps=80_000))  # 10 kB/s
    admitted = sum(link.admit_video(2000, t / 20) for t in range(200))  # 40 kB/s offered for 10 s
    assert 50 <= admitted <= 62, admitted  # 10 kB/s for 10 s plus the 10 kB start
    assert link.video_dropped == 200 - admitted


def timed_link(params: LinkParams) -> tuple[MemoryBus, LinkedBus]:
    inner = MemoryBus()
    return inner, LinkedBus(inner, LinkModel(params, rng=random.Random(1)))


def test_downlink_puts_arrive_after_the_delay_in_order_despite_jitter() -> None:
    inner, linked = timed_link(LinkParams(delay_down_s=0.3, jitter_s=0.05))
    got: list[tuple[int, float]] = []
    done = threading.Event()

    def on(s) -> None:  # noqa: ANN001
        got.append((json.loads(s.payload)["i"], time.monotonic() - json.loads(s.payload)["t"]))
        if len(got) == 50:
            done.set()

    inner.subscribe("fts/state", on)
    for i in range(50):
        linked.put("fts/state", json.dumps({"i": i, "t": time.monotonic()}).encode())
        time.sleep(0.005)
    assert done.wait(5.0)
    linked.close()
    assert [i for i, _ in got] == list(range(50)), "jitter stretches the stream, never shuffles it"
    delays = [d for _, d in got]
    assert min(delays) >= 0.3 and max(delays) < 0.3 + 0.05 + 0.1


def test_a_command_waits_for_the_uplink_and_its_reply_for_the_downlink() -> None:
    inner, linked = timed_link(LinkParams(delay_up_s=0.2, delay_down_s=0.3))
    arrived: list[float] = []

    def serve(req) -> None:  # noqa: ANN001
        arrived.append(time.monotonic())
        req.reply(b'{"ok": true}')

    linked.serve("fts/cmd/*", serve)
    t0 = time.monotonic()
    reply = inner.request("fts/cmd/estop", b"{}", timeout=3.0)
    rtt = time.monotonic() - t0
    linked.close()
    assert reply == b'{"ok": true}'
    assert arrived[0] - t0 >= 0.2
    assert 0.5 <= rtt < 0.5 * 1.1 + 0.05


def test_an_ideal_link_passes_straight_through() -> None:
    inner, linked = timed_link(LinkParams())
    got: list[bytes] = []
    inner.subscribe("k", lambda s: got.append(s.payload))
    linked.put("k", b"now")
    assert got == [b"now"] and linked.in_flight == 0
    linked.close()


def test_the_link_verb_changes_the_link_and_reports_it() -> None:
    bus = MemoryBus()
    link = LinkModel()
    node = SimNode(SimLoop(), LinkedBus(bus, link), Keys(), link=link)
    states: list[m.State] = []
    bus.subscribe("fts/state", lambda s: states.append(codec.decode(m.State, s.payload)))
    try:
        reply = node.handle("fts/station/afd/cmd/link", b'{"delay_up_s": 2.0, "delay_down_s": 1.5, "station": "afd"}')
        assert reply.ok and reply.data["delay_up_s"] == 2.0 and reply.data["loss"] == 0.0
        bad = node.handle("fts/station/afd/cmd/link", b'{"loss": 1.5}')
        assert not bad.ok and "loss" in bad.error and link.params.loss == 0.0
        info = codec.decode(m.Info, node._info)
        assert info.link["delay_down_s"] == 1.5
        link.update(delay_up_s=0.0, delay_down_s=0.0)  # so the state below arrives at once
        node.step(0.05)
        assert states[-1].link is not None and states[-1].link.delay_up_s == 0.0
    finally:
        node.close()
