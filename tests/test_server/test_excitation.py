"""The measured mode finder of the resonance tool (issue 15 item 5, server/sim/excitation.py): known modes recovered
from synthetic decays and from a MuJoCo hinge of known frequency driven through each kind of servo, and on the
flexible RMS the measured first mode against the linearised one."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.sim import excitation as ex
from server.sim import resonance as rs
from server.sim import shaping


def decay(freq_hz: float, zeta: float, seconds: float = 30.0, dt: float = 0.01, phase: float = 0.4) -> np.ndarray:
    t = np.arange(int(seconds / dt)) * dt
    wn = 2 * math.pi * freq_hz
    return np.exp(-zeta * wn * t) * np.cos(wn * math.sqrt(1 - zeta**2) * t + phase)


@pytest.mark.parametrize(("freq_hz", "zeta"), [(0.25, 0.11), (0.64, 0.078), (0.93, 0.02), (3.0, 0.005)])
def test_a_synthetic_damped_sinusoid_gives_its_frequency_and_damping(freq_hz: float, zeta: float) -> None:
    est = ex.estimate_mode(decay(freq_hz, zeta), 0.01)
    assert est.freq_hz == pytest.approx(freq_hz, rel=1e-3)
    assert est.zeta == pytest.approx(zeta, rel=1e-2)
    assert est.fit_error < 1e-3
    # The spectrum's own estimates: the peak is the damped frequency, the half-power width reads 2 zeta fn
    # once the record has rung out (the slowest, zeta 0.11 at 0.25 Hz, decays 1e-3 of the way in 30 s).
    assert est.peak_hz == pytest.approx(freq_hz * math.sqrt(1 - zeta**2), rel=1e-2)
    if zeta * 2 * math.pi * freq_hz * 30.0 > 6.0:
        assert est.zeta_half_power == pytest.approx(zeta, rel=0.1)


def test_the_fit_sees_through_a_second_mode_a_creep_an_offset_and_three_axes() -> None:
    dt = 0.01
    t = np.arange(3000) * dt
    first = decay(0.5, 0.08, dt=dt)
    second = 0.3 * decay(2.7, 0.1, dt=dt, phase=1.0)  # a higher boom mode, weighed up by the accelerometer
    creep = 0.2 * np.exp(-1.0 * t)  # the servos settling back onto their setpoints
    direction = np.array([0.3, -0.1, 0.95])
    signal = np.outer(first + creep, direction) + np.outer(second, [0.0, 1.0, 0.0]) + [0.01, -0.02, 0.005]
    est = ex.estimate_mode(signal, dt)
    assert est.freq_hz == pytest.approx(0.5, rel=1e-2)
    assert est.zeta == pytest.approx(0.08, rel=1e-2)
    axis = ex.principal_axis(signal, dt, est.peak_hz)
    assert abs(float(axis @ direction)) / np.linalg.norm(direction) > 0.99


@pytest.mark.parametrize(("signal", "dt", "field"), [
    (np.zeros(5), 0.01, "signal"),
    (np.full(100, np.nan), 0.01, "signal"),
    (np.zeros((10, 10, 3)), 0.01, "signal"),
    (decay(0.5, 0.05), 0.0, "dt"),
    (decay(0.5, 0.05), math.inf, "dt"),
])
def test_bad_signals_are_refused_naming_the_field(signal: np.ndarray, dt: float, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ex.estimate_mode(signal, dt)


def test_a_band_without_the_mode_or_power_is_refused() -> None:
    with pytest.raises(ValueError, match="band"):
        ex.estimate_mode(decay(0.5, 0.05), 0.01, fmin=2.0, fmax=1.0)
    with pytest.raises(ValueError, match="no power"):
        ex.estimate_mode(np.zeros(1000), 0.01)


# --- a MuJoCo hinge of known frequency -----------------------------------------------------------------------------

MASS, ARM = 20.0, 1.5  # kg at m from the hinge: I = m L^2 (its own inertia negligible)
SPRING, DAMPER = 400.0, 8.0  # N m/rad, N m s/rad on the joint


def hinge(actuator: str) -> mujoco.MjModel:
    """A mass on a hinge spring in zero g, with an accelerometer on the mass and one servo on the hinge."""
    xml = f"""
    <mujoco>
      <option timestep="0.001" gravity="0 0 0" integrator="RK4"/>
      <worldbody>
        <body name="arm">
          <joint name="hinge" type="hinge" axis="0 0 1" stiffness="{SPRING}" damping="{DAMPER}"/>
          <inertial pos="{ARM} 0 0" mass="{MASS}" diaginertia="1e-6 1e-6 1e-6"/>
          <site name="tip" pos="{ARM} 0 0"/>
        </body>
      </worldbody>
      <actuator>{actuator}</actuator>
      <sensor><accelerometer name="tip_accel" site="tip"/></sensor>
    </mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def hinge_mode(model: mujoco.MjModel, servos: tuple[ex.Servo, ...], rate: float) -> ex.ModeEstimate:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    resp = ex.pulse_response(model, data, servos, "hinge", "tip_accel", rate=rate, pulse_s=0.4, record_s=20.0)
    assert resp.saturated_s == 0.0
    return ex.estimate_mode(resp.after(resp.start_s), resp.dt)


def test_a_position_servo_on_a_hinge_spring_rings_at_the_analytic_frequency() -> None:
    kp, kv = 300.0, 4.0  # the servo's spring and damper add to the joint's
    model = hinge(f'<position name="servo" joint="hinge" kp="{kp}" kv="{kv}"/>')
    servos = ex.servos(model, ["hinge"])
    assert not servos[0].velocity
    inertia = MASS * ARM**2
    est = hinge_mode(model, servos, rate=0.05)
    assert est.freq_hz == pytest.approx(math.sqrt((SPRING + kp) / inertia) / (2 * math.pi), rel=2e-3)
    assert est.zeta == pytest.approx((DAMPER + kv) / (2 * math.sqrt((SPRING + kp) * inertia)), rel=1e-2)


def test_a_rate_loop_on_a_hinge_spring_rings_at_the_analytic_frequency() -> None:
    kv = 6.0  # a rate loop with no position hold is a damper on the joint spring
    model = hinge(f'<velocity name="servo" joint="hinge" kv="{kv}"/>')
    servos = ex.servos(model, ["hinge"], kpos={"hinge": 0.0})
    assert servos[0].velocity
    inertia = MASS * ARM**2
    est = hinge_mode(model, servos, rate=0.05)
    assert est.freq_hz == pytest.approx(math.sqrt(SPRING / inertia) / (2 * math.pi), rel=2e-3)
    assert est.zeta == pytest.approx((DAMPER + kv) / (2 * math.sqrt(SPRING * inertia)), rel=1e-2)


def test_pulse_arguments_are_checked() -> None:
    model = hinge('<position name="servo" joint="hinge" kp="300" kv="4"/>')
    data = mujoco.MjData(model)
    servos = ex.servos(model, ["hinge"])
    with pytest.raises(ValueError, match="joint 'elbow'"):
        ex.pulse_response(model, data, servos, "elbow", "tip_accel")
    with pytest.raises(ValueError, match="sensor 'nope'"):
        ex.pulse_response(model, data, servos, "hinge", "nope")
    with pytest.raises(ValueError, match="rates"):
        ex.rate_response(model, data, servos, "hinge", "tip_accel", [])
    with pytest.raises(ValueError, match="pulse_s"):
        ex.pulse_response(model, data, servos, "hinge", "tip_accel", pulse_s=-1.0)
    with pytest.raises(ValueError, match="joint 'wrist'"):
        ex.servos(model, ["wrist"])
    with pytest.raises(ValueError, match="neither a position nor a velocity actuator"):
        ex.servos(hinge('<motor name="servo" joint="hinge"/>'), ["hinge"])


# --- the flexible RMS ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def unloaded() -> mujoco.MjModel:
    return rs.payload_model("none")


Q = (0.0, math.radians(40.0), math.radians(-90.0), 0.0, 0.0, 0.0)


def test_the_measured_first_mode_agrees_with_the_linearised_one(unloaded: mujoco.MjModel) -> None:
    linear = rs.first_modes(unloaded, mujoco.MjData(unloaded), Q, n=1)[0]
    measured = ex.measure_first_mode(unloaded, Q)
    assert measured.freq_hz == pytest.approx(linear.freq_hz, rel=0.02)
    assert measured.zeta == pytest.approx(linear.zeta, rel=0.1)
    assert measured.estimate.fit_error < 0.1


def test_the_first_mode_is_the_lower_of_the_in_plane_and_out_of_plane_pulses(unloaded: mujoco.MjModel) -> None:
    pitch = ex.measure_first_mode(unloaded, Q, joints=("rms_shoulder_pitch",))
    yaw = ex.measure_first_mode(unloaded, Q, joints=("rms_shoulder_yaw",))
    both = ex.measure_first_mode(unloaded, Q)
    assert abs(pitch.freq_hz - yaw.freq_hz) > 0.05 * pitch.freq_hz, "the two pulses ring different modes"
    assert both.freq_hz == min(pitch.freq_hz, yaw.freq_hz)


def test_a_shaped_step_leaves_less_of_the_first_mode_than_an_unshaped_one(unloaded: mujoco.MjModel) -> None:
    found = ex.measure_first_mode(unloaded, Q)
    mode = rs.Mode(found.freq_hz, found.zeta)
    # The loaded rate: the unloaded 0.04 rad/s step with no acceleration limit drives the shoulder into its torque
    # limit, where the response is no longer the linear one a shaper is designed for.
    plain, zvd = ex.step_residuals(unloaded, Q, [None, shaping.zvd(mode.freq_hz, mode.zeta)], mode=mode,
                                   rate=ex.max_rate(loaded=True))
    assert zvd < 0.25 * plain
