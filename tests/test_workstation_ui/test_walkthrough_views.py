"""Views of issue 20's walk-through findings on a real ViserServer, no browser: the mini-masters' number boxes
carry units and drive the master in those units; the C&W ACK button is bright and enabled only while something
waits for acknowledgement, and the master alarm names what tripped it."""

from __future__ import annotations

import math

import pytest
import viser
from viser._gui_handles import GuiEvent

from server.protocol import MemoryBus
from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.station import StationModel
from workstation_ui.views.annunciators import AnnunciatorView
from workstation_ui.views.masters import MastersView, slider_label, slider_units

JOINTS = tuple(f"fts_left_{j}" for j in m.MINIMASTER_JOINTS)


def test_every_master_number_box_has_its_unit_and_drives_in_it(server: viser.ViserServer) -> None:
    assert slider_units("hinge")[:2] == ("deg", 180.0 / math.pi) and slider_units("slide")[:2] == ("mm", 1000.0)
    assert slider_label("fts_left_shoulder_pitch", "fts_left", "deg") == "shoulder_pitch (deg)"
    model = StationModel("afd", BusCommandSink(MemoryBus()), clock=Clock())
    view = MastersView(server, model.arms)
    sliders = view.sliders["fts_left"]
    assert all(s.label.endswith(" (deg)") for arm in view.sliders.values() for s in arm), "units before info"
    model.apply_info(m.Info(version="t", contract=1, cameras=(), lights=(), modes={}, verbs=(),
                            joints=tuple(m.JointInfo(n, "fts_left", "hinge", -2.0, 2.0, 1.0) for n in JOINTS)))
    model.apply_state(m.State(seq=1, sim_time=0.0, wall_time=0.0, mode={"fts_left": "hold"}, estop=False,
                              joints={n: m.JointSample(0.5, 0.0) for n in JOINTS}))
    view.refresh()
    assert (sliders[0].min, sliders[0].max) == (-114.6, 114.6) and sliders[0].value == pytest.approx(28.6)
    model.apply_state(m.State(seq=2, sim_time=0.0, wall_time=0.0, mode={"fts_left": "teleop"}, estop=False,
                              joints={n: m.JointSample(0.5, 0.0) for n in JOINTS}))
    sliders[1].value = 45.0
    for cb in sliders[1]._impl.update_cb:  # viser has no test client: fire the callback as its loop would
        cb(GuiEvent(client=None, client_id=None, target=sliders[1]))
    model.poll()
    assert model.arms.masters["fts_left"].q[1] == pytest.approx(math.radians(45.0)), "degrees in, radians out"


def test_the_ack_button_is_bright_only_with_something_to_acknowledge(server: viser.ViserServer) -> None:
    clock = Clock()
    model = StationModel("afd", BusCommandSink(MemoryBus()), clock=clock)
    view = AnnunciatorView(server, model.cw)
    assert (view.ack.color, view.ack.disabled) == ("gray", True), "nothing to acknowledge at start"
    model.apply_state(m.State(seq=1, sim_time=0.0, wall_time=0.0, joints={}, mode={}, estop=True,
                              cw=(m.Annunciation(id="estop", level="warning", text="E-STOP"),)))
    model.update_conditions()
    view.refresh()
    assert (view.ack.color, view.ack.disabled) == ("yellow", False)
    assert 'data-reason="E-STOP"' in view.panel.content and "MASTER ALARM: E-STOP" in view.panel.content
    model.cw.acknowledge()
    view.refresh()
    assert (view.ack.color, view.ack.disabled) == ("gray", True) and ">MASTER ALARM<" in view.panel.content
