"""Cost of the EXPERIMENT feature per station refresh during a run (issue 19 item 6), against the refresh's 33 ms.

A station model on a memory bus whose robot side answers every command at once; a synthetic state stream at 60 Hz
(the tool moving along the task's axis, the poses the feature reads); the station's refresh at 30 Hz takes the newest
state, as ``Station.refresh_once`` does. Timed per refresh, on a manual clock (so the run lasts its full length
however fast the machine is): what the feature adds to a refresh, i.e. its ``on_state``, ``tick`` (the display's
sample, the session's book), ``stream`` (the THC in place of the gizmo's) and the app's encoding of the status and
the sample it publishes; and once per run the close (metrics, CSV) that ends it. Run: ``python bench/experiment.py
[--seconds 60] [--predictor]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.station import StationModel

REFRESH_S = 1.0 / 30.0
STATE_S = 1.0 / 60.0

PROTOCOL = """
name = "bench"
randomise = false
input = "keys"
duration_s = {seconds}
countdown_s = 0.0
scored_from_s = 1.0

[[trials]]
loop_delay_s = {delay}
predictor = {predictor}
"""


class Clock:
    def __init__(self) -> None:
        self.t = 1_000_000.0

    def __call__(self) -> float:
        return self.t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="the run's length (default %(default)s)")
    ap.add_argument("--predictor", action="store_true", help="a 2 s run with the predictor (a phantom's tool each "
                                                             "refresh, from a stand-in callable)")
    args = ap.parse_args()
    clock, bus, keys = Clock(), MemoryBus(), Keys()
    state = {"mode": "hold", "hc": m.HcState("rms", "body", None, "coarse"), "seq": 0, "link": m.LinkState()}

    def serve(req) -> None:  # noqa: ANN001
        verb, body = keys.verb_of(req.key), codec.loads(req.payload)
        if verb == "mode":
            state["mode"] = body["mode"]
        elif verb == "hand_controller":
            state["hc"] = m.HcState(body["arm"], body["frame"], None, body["scale"])
        elif verb == "link":  # at once: the bench's states are not delayed, only labelled
            state["link"] = m.LinkState(body["delay_up_s"], body["delay_down_s"])
        req.reply(codec.dumps({"ok": True}))

    bus.serve("fts/station/*/cmd/*", serve)

    def make_state() -> m.State:
        state["seq"] += 1
        y = 0.05 * math.sin(0.5 * clock.t)
        return m.State(seq=state["seq"], sim_time=state["seq"] * STATE_S, wall_time=clock.t, joints={},
                       mode={"fts_left": state["mode"], "fts_right": "hold", "rms": "hold"}, estop=False,
                       link=state["link"], hc=state["hc"],
                       poses={"fts_body": [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0],
                              "fts_left_tool": [0.4, 0.2 + y, 0.8, 1.0, 0.0, 0.0, 0.0]})

    with tempfile.TemporaryDirectory() as root:
        model = StationModel("afd", BusCommandSink(bus), clock=clock, wall_clock=clock, experiment_root=Path(root),
                             predicted_tool=(lambda arm: (0.4, 0.21, -0.2)) if args.predictor else None)
        e = model.experiment
        model.apply_state(make_state())
        e.load(toml=PROTOCOL.format(seconds=args.seconds, predictor=str(args.predictor).lower(),
                                    delay=2.0 if args.predictor else 0.0))
        e.start()
        costs: list[float] = []
        close_s = 0.0
        next_state = clock.t
        while e.phase in ("countdown", "running", "settling"):
            clock.t += REFRESH_S
            model.poll()
            newest = None
            while next_state <= clock.t:  # 60 Hz arrive; the refresh takes the newest
                newest = make_state()
                next_state += STATE_S
            phase = e.phase
            t0 = time.perf_counter()
            if newest is not None:
                model.core.take_state(newest)
                e.on_state(None, newest)
            e.tick()
            e.stream(model.arms.hc_samples())
            if e.last_sample is not None:
                codec.encode(e.last_sample)
            codec.encode(e.status())
            dt = time.perf_counter() - t0
            if phase == "running" and e.phase == "running":
                costs.append(dt)
                if len(costs) % 30 == 0:
                    e.key("+" if len(costs) % 60 else "-")
            elif phase == "settling" and e.phase == "rating":
                close_s = dt
            if len(costs) > 1e7:
                break
    costs.sort()
    us = [c * 1e6 for c in costs]
    print(f"EXPERIMENT feature per refresh during a {args.seconds:g} s run ({len(us)} refreshes at 30 Hz, states "
          f"at 60 Hz{', predictor on' if args.predictor else ''}):")
    print(f"  median {statistics.median(us):.0f} us, p95 {us[int(0.95 * (len(us) - 1))]:.0f} us, max {us[-1]:.0f} us"
          f"  = {100 * statistics.median(costs) / REFRESH_S:.2f} % of the 33 ms refresh (median)")
    print(f"  the run's close (metrics, CSV, session.json) once at its end: {1e3 * close_s:.1f} ms")


if __name__ == "__main__":
    main()
