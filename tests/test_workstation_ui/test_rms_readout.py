"""The RMS pages' readouts (issue 20): the D&C block from ``fts/state`` ``rms_readout`` in display units, the reach
coloured against the envelope, the RMS LOAD caution beside it, and on the RMS JNT page the selected joint's angle
against its limits, in warning colour near them (the walk-through's shoulder pitch driven to +145 deg unseen)."""

from __future__ import annotations

import math

from server.protocol import MemoryBus
from server.protocol import messages as m
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.features.backup import EFFECTS
from workstation_ui.model.station import StationModel
from workstation_ui.views.rms_readout import readout_html

PITCH = m.JointInfo(name="rms_shoulder_pitch", group="rms", kind="hinge", lower=math.radians(-2.0),
                    upper=math.radians(145.0), rate_limit=0.04)
INFO = m.Info(version="t", contract=2, joints=(PITCH,), cameras=(), lights=(), modes={}, verbs=())


def _state(model: StationModel, q: float, cw: tuple[m.Annunciation, ...] = (), reach: float = 7.5,
           mode: str = "single_joint") -> None:
    seq = model.state.seq + 1 if model.state else 1
    readout = m.RmsReadout(frame="end_effector", point="rms_end_effector", position=(-8.0, 0.25, 0.55),
                           attitude=(math.radians(-90.0), math.radians(1.5), math.radians(10.0)),
                           linear_rate=(0.05, 0.0, -0.01), angular_rate=(0.0, math.radians(0.5), 0.0),
                           reach_m=reach, envelope_m=10.668, payload_kg=450.0)
    model.apply_state(m.State(seq=seq, sim_time=seq * 0.02, wall_time=1000.0 + seq,
                              joints={"rms_shoulder_pitch": m.JointSample(q, 0.04)},
                              mode={"fts_left": "hold", "fts_right": "hold", "rms": mode}, estop=False, cw=cw,
                              rms_readout=readout))


def test_the_dc_block_shows_the_readout_in_display_units_on_the_rms_pages() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    model.apply_info(INFO)
    assert model.rms.dc_readout() is None
    _state(model, 0.5)
    dc = model.rms.dc_readout()
    assert dc is not None and dc.frame == "END EFF" and dc.reach_level == "clear" and dc.load is None
    assert all(abs(a - b) < 1e-9 for a, b in zip(dc.attitude_deg, (-90.0, 1.5, 10.0), strict=True))
    text = readout_html(dc, None, False)
    assert "X   -8.00 Y   +0.25 Z   +0.55 m" in text and "P   -90.0 Y    +1.5 R   +10.0 deg" in text
    assert "+0.050 +0.000 -0.010 m/s" in text and "+0.00 +0.50 +0.00 deg/s" in text
    assert "REACH  7.50 of 10.67 m (70 %) · 450 kg" in text
    _state(model, 0.5, reach=9.8)  # 92 % of the envelope
    assert model.rms.dc_readout().reach_level == "caution"
    _state(model, 0.5, reach=10.9)
    assert model.rms.dc_readout().reach_level == "warning"
    load = m.Annunciation("rms_load/orbiter_unloaded", "caution", "RMS ORBITER UNLOADED RATES WITH 450 KG PAYLOAD")
    _state(model, 0.5, cw=(load,), mode="orbiter_unloaded")
    assert model.rms.dc_readout().load == load.text
    assert 'class="fts-rms-load" data-level="caution"' in readout_html(model.rms.dc_readout(), None, False)
    # The annunciator panel has a legend for each new caution id.
    legends = {a.id: a.legend for a in model.config.annunciators}
    assert legends["rms_load"] == "RMS LOAD" and legends["rms_brakes"] == "RMS BRAKES"
    assert legends["rms_safing"] == "SAFING" and legends["fts_power_off"] == "FTS PWR OFF"
    assert "RMS joint brakes on" in model.backup.hint("rms_brakes") and set(EFFECTS) == set(model.backup.flags)


def test_the_rms_jnt_page_shows_the_selected_joint_against_its_limits() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    model.apply_info(INFO)
    _state(model, math.radians(70.0))
    assert model.rms.joint_readout() is None  # no joint selected yet
    assert "JNT: select a joint" in readout_html(model.rms.dc_readout(), None, True)
    model.rms.select_rms_joint("rms_shoulder_pitch")
    j = model.rms.joint_readout()
    assert j is not None and j.level == "clear"
    assert abs(j.angle_deg - 70.0) < 1e-9 and abs(j.upper_deg - 145.0) < 1e-9 and abs(j.lower_deg + 2.0) < 1e-9
    assert abs(j.rate_limit_deg_s - math.degrees(0.04)) < 1e-9
    row = readout_html(model.rms.dc_readout(), j, True)
    assert "SHOULDER PITCH   +70.0 deg [-2 .. +145] +2.29 of 2.29 deg/s" in row and 'data-level="clear"' in row
    near = m.Annunciation("joint_near_limit/rms_shoulder_pitch", "caution", "RMS_SHOULDER_PITCH NEAR LIMIT")
    _state(model, math.radians(140.0), cw=(near,))
    assert model.rms.joint_readout().level == "caution"
    at = m.Annunciation("joint_at_limit/rms_shoulder_pitch", "warning", "RMS_SHOULDER_PITCH AT LIMIT")
    _state(model, math.radians(145.0), cw=(at,))
    j = model.rms.joint_readout()
    assert j.level == "warning"
    assert 'class="fts-rms-joint" data-level="warning"' in readout_html(model.rms.dc_readout(), j, True)
    # Another joint's limit is not this one's.
    other = m.Annunciation("joint_at_limit/rms_elbow_pitch", "warning", "RMS_ELBOW_PITCH AT LIMIT")
    _state(model, math.radians(70.0), cw=(other,))
    assert model.rms.joint_readout().level == "clear"


def test_the_view_shows_the_block_only_on_the_rms_pages(server) -> None:  # noqa: ANN001
    from workstation_ui.views.rms_readout import RmsReadoutView

    model = StationModel("afd", BusCommandSink(MemoryBus()))
    model.apply_info(INFO)
    _state(model, 0.5)
    view = RmsReadoutView(server, model.rms, model.pages)
    assert model.page == "MAIN" and not view.block.visible
    model.page = "MODE"
    view.refresh()
    assert view.block.visible and "REACH  7.50 of 10.67 m" in view.block.content
    assert "fts-rms-joint" not in view.block.content  # the joint row is RMS JNT's
    model.page = "RMS JNT"
    view.refresh()
    assert "JNT: select a joint" in view.block.content
    model.page = "LIGHTS"
    view.refresh()
    assert not view.block.visible


def test_a_still_arm_reads_without_minus_zeros() -> None:
    from workstation_ui.model.features.rms import DcReadout

    dc = DcReadout("ORB", "rms_end_effector", (-8.0, -1e-6, 0.55), (-90.0, -1e-4, -1e-4), (-1e-6, 0.0, 0.0),
                   (-1e-5, 0.0, 0.0), 7.63, 10.668, "clear", 450.0, None)
    text = readout_html(dc, None, False)
    assert "-0.0" not in text and "Y   +0.00" in text and "R    +0.0 deg" in text
