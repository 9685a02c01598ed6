"""Sim types to contract messages and back; keeps the protocol out of the sim core."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from importlib import metadata

import numpy as np

from server.bridge.authority import AuthorityConfig
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol import verbs as verb_registry
from server.protocol.errors import ProtocolError
from server.protocol.keys import CONTRACT_VERSION
from server.protocol.vocabulary import AUTHORITY_FUNCTIONS
from server.sim.loop import SimLoop, SimState
from server.sim.modes import AVAILABLE


def state_message(state: SimState, seq: int, authority: str | None, wall_time: float | None = None,
                  discretes: dict[str, bool] | None = None,
                  authority_pending: dict[str, object] | None = None,
                  link: dict[str, float] | None = None, procedure: dict[str, object] | None = None,
                  inputs: dict[str, dict[str, object]] | None = None,
                  authority_functions: dict[str, str | None] | None = None,
                  authority_pending_functions: dict[str, dict[str, object]] | None = None) -> msg.State:
    """The contract's state message of a snapshot. This runs at the telemetry rate on the robot side's loop
    thread, so it builds the Struct straight from the snapshot's lists and tuples (msgspec encodes it
    without a second, hand-built dict); the snapshot's values are already plain floats and strings."""
    sample = msg.JointSample
    return msg.State(
        seq=seq,
        sim_time=state.sim_time,
        wall_time=time.time() if wall_time is None else wall_time,
        joints=dict(zip(state.joint_names, map(sample, state.q.tolist(), state.qd.tolist()), strict=True)),
        mode=dict(state.modes),
        estop=state.estop,
        cw=tuple(msg.Annunciation(c.id, c.level, c.text) for c in state.cautions),  # type: ignore[arg-type]
        authority=authority,
        cameras={name: msg.PtzSample(*ptz) for name, ptz in state.ptz.items()},
        lights=dict(state.light_levels),
        discretes=dict(discretes or {}),
        hc=msg.HcState(**state.hc) if state.hc else None,  # type: ignore[arg-type]
        authority_pending=msg.AuthorityPending(**authority_pending) if authority_pending else None,  # type: ignore[arg-type]
        link=msg.LinkState(**link) if link else None,  # type: ignore[arg-type]
        goals={arm: msg.FlyToState(tuple(g["position"]), tuple(g["quat"]), g["status"])  # type: ignore[arg-type]
               for arm, g in state.goals.items()},
        grasped=dict(state.grasped),
        latched=dict(state.latched),
        procedure=msg.ProcedureStatus(**procedure) if procedure else None,  # type: ignore[arg-type]
        shaping=msg.ShapingState(**state.shaping) if state.shaping else None,  # type: ignore[arg-type]
        rms_tip=msg.RmsTip(**state.rms_tip) if state.rms_tip else None,  # type: ignore[arg-type]
        clearance=_clearance(state.clearance),
        wrench={name: msg.Wrench(w["force"], w["torque"], w["level"], w["limiting"])  # type: ignore[arg-type]
                for name, w in state.wrench.items()},
        compliance={arm: msg.ComplianceState(**c) for arm, c in state.compliance.items()},  # type: ignore[arg-type]
        rms_readout=msg.RmsReadout(**state.rms_readout) if state.rms_readout else None,  # type: ignore[arg-type]
        inputs={device: msg.InputStatus(**status) for device, status in (inputs or {}).items()},  # type: ignore[arg-type]
        poses=state.poses,  # type: ignore[arg-type]  # tuples of 7 floats, fresh from each snapshot
        fly_to=msg.FlyToState(tuple(state.fly_to["position"]), tuple(state.fly_to["quat"]),  # type: ignore[arg-type]
                              state.fly_to["status"]) if state.fly_to else None,  # type: ignore[arg-type]
        authority_functions=dict(authority_functions or {}),
        authority_pending_functions={f: msg.AuthorityPending(**p)  # type: ignore[arg-type]
                                     for f, p in (authority_pending_functions or {}).items()},
    )


def _clearance(c: dict[str, object]) -> msg.ClearanceState | None:
    if not c:
        return None
    pairs = tuple(msg.ClearancePair(**p) for p in c["pairs"])  # type: ignore[attr-defined]
    return msg.ClearanceState(c["range_m"], pairs, c["min_m"], c["scale"], c["inhibit"])  # type: ignore[arg-type]


def _finite(state: msg.State, snap: SimState) -> bool:
    """Whether every float of ``state`` is finite, in one vectorised step for the joint arrays and one sum
    for the rest (a NaN or an infinity anywhere makes the sum non-finite; finite telemetry values are far
    too small to overflow it). A float field added to :class:`messages.State` belongs here too."""
    if not (np.isfinite(snap.q).all() and np.isfinite(snap.qd).all()):
        return False
    total = state.sim_time + sum(map(sum, state.poses.values())) + sum(state.lights.values())
    total += sum(c.pan + c.tilt + c.fovy for c in state.cameras.values())
    for goal in (*state.goals.values(), *((state.fly_to,) if state.fly_to else ())):
        total += sum(goal.position) + sum(goal.quat)
    if state.link is not None:
        link = state.link
        total += link.delay_up_s + link.delay_down_s + link.jitter_s + link.loss + link.video_bps
    if state.authority_pending is not None:
        total += state.authority_pending.expires_in_s
    if state.procedure is not None:
        total += state.procedure.progress
    if state.shaping is not None:
        total += state.shaping.freq_hz + state.shaping.zeta + state.shaping.duration_s
    if state.rms_tip is not None:
        total += sum(state.rms_tip.deflection) + state.rms_tip.vibration_m
    if state.clearance is not None:
        c = state.clearance
        total += sum(c.min_m.values()) + sum(c.scale.values())
        for p in c.pairs:
            total += p.distance_m + sum(p.point_a) + sum(p.point_b)
    for w in state.wrench.values():
        total += sum(w.force) + sum(w.torque)
    for c in state.compliance.values():
        total += sum(c.offset)
    if state.rms_readout is not None:
        r = state.rms_readout
        total += sum(r.position) + sum(r.attitude) + sum(r.linear_rate) + sum(r.angular_rate) + r.reach_m
    for status in state.inputs.values():
        total += status.rate_hz + (status.age_s or 0.0) + sum(status.heard.values())
    return math.isfinite(total)


def encode_state(state: msg.State, snap: SimState) -> bytes:
    """The JSON of ``state`` (of ``snap``, built with ``wall_time`` 0.0: the placeholder :func:`stamp` fills).

    Raises:
        ProtocolError: If a value is NaN or infinite (JSON has neither).
    """
    if not _finite(state, snap):
        where = codec.non_finite(state) or "q/qd"  # name it: this is a fault worth a clear message
        raise ProtocolError(f"cannot encode the state: non-finite number at {where}")
    return codec.encode(state, assume_finite=True)


def stamp(payload: bytes, wall_time: float) -> bytes:
    """``payload`` (from :func:`encode_state`) with ``wall_time`` set: the placeholder is the third key, so
    the first match is it. Stamping after encoding makes ``wall_time`` mark publication, so the encoding of a
    3 KB state does not count as transport latency."""
    return payload.replace(b'"wall_time":0.0', b'"wall_time":' + repr(float(wall_time)).encode(), 1)


def state_payload(state: SimState, seq: int, authority: str | None, clock: Callable[[], float] = time.time,
                  discretes: dict[str, bool] | None = None,
                  authority_pending: dict[str, object] | None = None,
                  link: dict[str, float] | None = None, procedure: dict[str, object] | None = None) -> bytes:
    """The JSON of :func:`state_message`, ``wall_time`` stamped from ``clock`` after encoding.
    tests/test_server/test_bridge.py checks that it decodes to exactly :func:`state_message`."""
    message = state_message(state, seq, authority, 0.0, discretes, authority_pending, link, procedure)
    return stamp(encode_state(message, state), clock())


def package_version() -> str:
    try:
        return metadata.version("fts-workstation")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def info_message(loop: SimLoop, verbs: tuple[str, ...], state_rate_hz: float,
                 video: msg.VideoInfo | None = None, authority: AuthorityConfig | None = None,
                 link: dict[str, float] | None = None, procedures: tuple[str, ...] = (),
                 feedback_rate_hz: float = 0.0) -> msg.Info:
    w = loop.world
    return msg.Info(
        version=package_version(),
        contract=CONTRACT_VERSION,
        joints=tuple(
            msg.JointInfo(j.name, j.group, j.kind, j.lower, j.upper, j.control.rate_limit)  # type: ignore[arg-type]
            for j in w.joints
        ),
        cameras=w.cameras,
        lights=w.lights,
        modes={"fts_left": msg.FTS_MODES, "fts_right": msg.FTS_MODES, "rms": msg.RMS_MODES},
        modes_available={arm: tuple(modes) for arm, modes in AVAILABLE.items()},
        verbs=verbs,
        procedures=tuple(procedures),
        link=link or {"delay_up_s": 0.0, "delay_down_s": 0.0, "jitter_s": 0.0, "loss": 0.0, "video_bps": 0.0},
        state_rate_hz=state_rate_hz,
        physics_dt=w.dt,
        ptz={
            name: msg.PtzInfo(pc.pan, pc.tilt, pc.fovy, pc.pan_rate, pc.tilt_rate, pc.zoom_rate, pc.joints)
            for name, pc in loop.cameras.controls.items()
        },
        lights_on_max=loop.lights.max_on,
        video=video or msg.VideoInfo(cameras=w.cameras),
        cartesian=cartesian_info(loop),
        sites=fixed_sites(loop),
        regions=tuple(msg.Region(r.name, r.kind, r.shape, r.position, r.quat, r.size) for r in w.regions),
        force_sensors={s.name: msg.ForceSensorInfo(s.arm, s.frame, s.force_limit_n, s.torque_limit_nm,
                                                   s.force_overload_n, s.torque_overload_nm, s.force_range_n,
                                                   s.torque_range_nm, loop.force.config.filter_hz, s.source)
                       for s in loop.force.config.sensors},
        feedback_rate_hz=feedback_rate_hz,
        feedback_devices={f.device: msg.FeedbackDeviceInfo(f.force_scale, f.torque_scale, f.max_force_n,
                                                           f.max_torque_nm, f.axes)  # type: ignore[arg-type]
                          for f in loop.force.config.feedback},
        authority=msg.AuthorityInfo(a.required, a.takeover_timeout_s, a.request_timeout_s, a.holder_timeout_s,
                                    verb_registry.free_verbs(), AUTHORITY_FUNCTIONS,
                                    {v: verb_registry.authority_rule(v) for v in verbs})
        if (a := authority) else None,
    )


def fixed_sites(loop: SimLoop) -> dict[str, tuple[float, ...]]:
    """Sites on bodies welded to the world: they never move, so ``fts/info`` can carry them once."""
    import mujoco

    m, d = loop.world.model, loop.world.data
    out = {}
    for i in range(m.nsite):
        if int(m.body_weldid[m.site_bodyid[i]]) == 0:
            q = np.empty(4)
            mujoco.mju_mat2Quat(q, d.site_xmat[i])
            out[m.site(i).name] = (*d.site_xpos[i].tolist(), *q.tolist())
    return out


def cartesian_info(loop: SimLoop) -> dict[str, msg.CartesianInfo]:
    rm = loop.rate_modes
    fts = msg.CartesianInfo(rm.fts.max_linear, rm.fts.max_angular, rm.fts.vernier, rm.fts.deadband,
                            rm.fts.stale_after_s)
    rms = msg.CartesianInfo(rm.rms.max_linear, rm.rms.max_angular, rm.rms.vernier, rm.rms.deadband,
                            rm.rms.stale_after_s, *rm.loaded_rates)
    return {"fts_left": fts, "fts_right": fts, "rms": rms}
