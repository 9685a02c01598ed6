"""Sim types to contract messages and back; keeps the protocol out of the sim core."""

from __future__ import annotations

import time
from collections.abc import Callable
from importlib import metadata

import numpy as np

from server.bridge.authority import AuthorityConfig
from server.protocol import messages as msg
from server.protocol import verbs as verb_registry
from server.protocol.codec import dumps
from server.protocol.keys import CONTRACT_VERSION
from server.sim.loop import SimLoop, SimState
from server.sim.modes import AVAILABLE


def state_message(state: SimState, seq: int, authority: str | None, wall_time: float | None = None,
                  discretes: dict[str, bool] | None = None,
                  authority_pending: dict[str, object] | None = None,
                  link: dict[str, float] | None = None, procedure: dict[str, object] | None = None) -> msg.State:
    return msg.State(
        seq=seq,
        sim_time=state.sim_time,
        wall_time=time.time() if wall_time is None else wall_time,
        joints={
            name: msg.JointSample(float(q), float(qd))
            for name, q, qd in zip(state.joint_names, state.q, state.qd, strict=True)
        },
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
        poses={name: tuple(pose) for name, pose in state.poses.items()},  # type: ignore[misc]
        fly_to=msg.FlyToState(tuple(state.fly_to["position"]), tuple(state.fly_to["quat"]),  # type: ignore[arg-type]
                              state.fly_to["status"]) if state.fly_to else None,  # type: ignore[arg-type]
    )


def state_payload(state: SimState, seq: int, authority: str | None, clock: Callable[[], float] = time.time,
                  discretes: dict[str, bool] | None = None,
                  authority_pending: dict[str, object] | None = None,
                  link: dict[str, float] | None = None, procedure: dict[str, object] | None = None) -> bytes:
    """The JSON of :func:`state_message`, built straight from the arrays: this runs at 60 Hz on the
    robot side's loop thread, and building the dataclasses first costs twice as much. ``wall_time`` is
    stamped last, into the serialised bytes, so it marks the moment of publication.
    tests/test_server/test_bridge.py checks that it decodes to exactly :func:`state_message`."""
    joints = {
        name: {"q": q, "qd": qd}
        for name, q, qd in zip(state.joint_names, state.q.tolist(), state.qd.tolist(), strict=True)
    }
    data = {
        "seq": seq,
        "sim_time": state.sim_time,
        "wall_time": 0.0,
        "joints": joints,
        "mode": dict(state.modes),
        "estop": state.estop,
        "cw": [{"id": c.id, "level": c.level, "text": c.text} for c in state.cautions],
        "authority": authority,
        "cameras": {name: {"pan": p, "tilt": t, "fovy": f} for name, (p, t, f) in state.ptz.items()},
        "lights": state.light_levels,
        "discretes": dict(discretes or {}),
        "hc": state.hc or None,
        "poses": state.poses,
        "fly_to": state.fly_to,
        "authority_pending": authority_pending,
        "link": link,
        "goals": state.goals,
        "grasped": state.grasped,
        "latched": state.latched,
        "procedure": procedure,
    }
    # Stamp after serialising: ``wall_time`` marks publication, so the encoding of a 3 KB state must not
    # count as transport latency. The placeholder is the third key, so the first match is it.
    payload = dumps(data)
    return payload.replace(b'"wall_time":0.0', b'"wall_time":' + repr(float(clock())).encode(), 1)


def package_version() -> str:
    try:
        return metadata.version("fts-workstation")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def info_message(loop: SimLoop, verbs: tuple[str, ...], state_rate_hz: float,
                 video: msg.VideoInfo | None = None, authority: AuthorityConfig | None = None,
                 link: dict[str, float] | None = None, procedures: tuple[str, ...] = ()) -> msg.Info:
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
            name: msg.PtzInfo(pc.pan, pc.tilt, pc.fovy, pc.pan_rate, pc.tilt_rate, pc.zoom_rate)
            for name, pc in loop.cameras.controls.items()
        },
        lights_on_max=loop.lights.max_on,
        video=video or msg.VideoInfo(cameras=w.cameras),
        cartesian=cartesian_info(loop),
        sites=fixed_sites(loop),
        authority=msg.AuthorityInfo(a.required, a.takeover_timeout_s, a.request_timeout_s, a.holder_timeout_s,
                                    verb_registry.free_verbs()) if (a := authority) else None,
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
