"""The measured mode finder of the resonance tool (issue 15 item 5): excite the RMS through its actuators, record
the tip accelerometer, and estimate the first mode's frequency and damping from the signal alone, as a resonance
test on the real arm would (in the spirit of Klipper's resonance test and shaper calibration).

Two halves:

- the signal side, pure numpy/scipy: :func:`power_spectrum`, :func:`spectral_peak` (the spectrum's peak refined
  by a parabola through the log power of the three bins around it), :func:`half_power_damping` (the peak's
  half-power bandwidth) and :func:`fit_free_decay` (a least-squares fit of one damped sinusoid, beside the servos'
  slow real pole, to the free decay, started from the spectrum's estimate); :func:`estimate_mode` chains them on a
  one- or three-axis record.
- the excitation side, physics only (no sim loop, no bus): :func:`pulse_response` holds every servo, pulses one
  joint's commanded rate for a short time and records a sensor through the free decay that follows;
  :func:`measure_first_mode` does that on the RMS's shoulder pitch and shoulder yaw (in-plane and out-of-plane
  bending: a pitch pulse hardly moves the out-of-plane mode, and the lower of the two is the first mode), and
  :func:`measured_table` over a grid, as :func:`server.sim.resonance.mode_table` does by linearisation;
  :func:`step_residuals` measures what a shaped velocity step (SS-08) leaves of the mode.

The servos are driven as the sim's primitive level drives them, once per 80 ms period (SS-06), whichever kind
the model has (:class:`Servo`): a MuJoCo velocity actuator (``biasprm[1] == 0``: a rate loop, ctrl is the
commanded rate) gets the rate plus its position-hold loop, ``rate + kpos (setpoint - q)``, written at the start
of each period; a position actuator (ctrl is the setpoint) gets a setpoint that ramps at the rate every step.

Why a free decay after a short pulse and not a sine sweep: the arm's servos hold it during the decay as the
linearisation assumes (:func:`server.sim.resonance.hold`), so the two methods see the same system but for what
the linearisation leaves out (the rate servos' hold loop sampled every 80 ms: the measured first mode is 0.0-0.3 %
lower unloaded, 0.5-0.7 % with the FTS), and a pulse of 0.8 s puts energy from a few tenths of a Hz to 1-2 Hz,
where the first modes are (0.2-0.95 Hz), in one short run. The record starts once the servos are off their
torque limits, so the decay fitted is linear.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

import robots
from server.sim import resonance, shaping
from server.sim.servo import rate_servo_command

PERIOD_S = shaping.RMS_SERVO_PERIOD_S
"""The RMS servo period (seed SS-06): the position-hold loop and the rate command change once per period."""
EXCITE_JOINTS: tuple[str, ...] = ("rms_shoulder_pitch", "rms_shoulder_yaw")
"""Pulsed one after the other: in-plane and out-of-plane bending of the booms (either may be the first mode)."""
PULSE_RATE = 0.005
"""rad/s: an eighth of the shoulder's unloaded rate limit; small enough that the decay starts off the torque
limits within a second or two, and in a noise-free sim the amplitude costs no accuracy."""
PULSE_S = 0.8
"""Ten servo periods: the pulse's spectrum, ``|2 sin(pi f T)|``, peaks at 0.625 Hz and is above 0.6 of that peak
from 0.15 Hz to 1.3 Hz (the first modes, unloaded and with the FTS)."""
RECORD_S = 30.0
"""Free decay recorded after the pulse: six periods of the slowest first mode (0.2 Hz, FTS on the end)."""
SAMPLE_S = 0.01
"""The accelerometer's sample interval: 100 Hz, far above the first modes, and the boom's higher modes (up to
~30 Hz, heavily damped) not aliased onto them."""
FMIN_HZ, FMAX_HZ = 0.05, 5.0
"""The band searched for the first mode."""
PAD = 16
"""Zero padding of the spectrum (times the record length): bins fine enough for the parabola's refinement."""


class ModeEstimate(NamedTuple):
    """A mode measured from a signal.

    Attributes:
        freq_hz: Natural frequency from the decay fit (undamped: ``sqrt(wd^2 + sigma^2) / 2 pi``).
        zeta: Damping ratio from the decay fit.
        peak_hz: The spectrum's peak (the damped frequency, to the spectrum's resolution).
        zeta_half_power: Damping ratio from the half-power bandwidth; NaN where a half-power point is not in the
            band (too short a record or too close a neighbour).
        fit_error: RMS of the fit's residual over RMS of the signal: near 0 for a clean single mode.
    """

    freq_hz: float
    zeta: float
    peak_hz: float
    zeta_half_power: float
    fit_error: float


def _checked_signal(signal: np.ndarray | Sequence[float], dt: float) -> np.ndarray:
    x = np.asarray(signal, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 16:
        raise ValueError(f"signal: expected at least 16 samples of 1 or more axes, got shape {np.shape(signal)}")
    if not np.all(np.isfinite(x)):
        raise ValueError("signal: has NaN or infinite samples")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a positive number of seconds, got {dt!r}")
    return x


def power_spectrum(signal: np.ndarray | Sequence[float], dt: float, pad: int = PAD) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies (Hz) and power of ``signal`` (samples along axis 0; the axes' powers summed), mean removed,
    zero padded to ``pad`` times its length. No window: a free decay that has died out by the record's end is its
    own window, and a taper would widen the peak the half-power bandwidth is read from.

    Raises:
        ValueError: For too short, non-finite or badly shaped a signal, or a bad ``dt``.
    """
    x = _checked_signal(signal, dt)
    x = x - x.mean(axis=0)
    n = int(2 ** math.ceil(math.log2(max(pad, 1) * x.shape[0])))
    spec = np.fft.rfft(x, n, axis=0)
    return np.fft.rfftfreq(n, dt), np.sum(np.abs(spec) ** 2, axis=1)


def spectral_peak(freq: np.ndarray, power: np.ndarray, fmin: float = FMIN_HZ, fmax: float = FMAX_HZ) -> float:
    """The frequency of the largest power in ``[fmin, fmax]``, refined by a parabola through the log power of the
    bin and its neighbours (exact for a Gaussian peak, within a small part of a bin for a resonance).

    Raises:
        ValueError: For an empty band or no power in it.
    """
    band = np.flatnonzero((freq >= fmin) & (freq <= fmax))
    if len(band) < 3:
        raise ValueError(f"band {fmin:g}-{fmax:g} Hz: fewer than 3 spectrum bins in it")
    i = int(band[np.argmax(power[band])])
    if power[i] <= 0.0:
        raise ValueError(f"band {fmin:g}-{fmax:g} Hz: the signal has no power in it")
    if i == 0 or i == len(power) - 1 or power[i - 1] <= 0.0 or power[i + 1] <= 0.0:
        return float(freq[i])
    a, b, c = np.log(power[i - 1 : i + 2])
    denom = a - 2.0 * b + c
    shift = 0.5 * (a - c) / denom if denom < 0.0 else 0.0
    return float(freq[i] + float(np.clip(shift, -0.5, 0.5)) * (freq[1] - freq[0]))


def half_power_damping(freq: np.ndarray, power: np.ndarray, peak_hz: float) -> float:
    """Damping ratio from the half-power bandwidth around ``peak_hz``: ``(f2 - f1) / (f2 + f1)``, with ``f1`` and
    ``f2`` where the power first falls to half the peak's on either side (linear between bins). For a lightly
    damped mode the bandwidth is ``2 zeta fn``; it reads high when the record is too short for the decay to die
    out (the truncation widens the peak). NaN when either side does not fall to half before the spectrum ends or
    rises again (a neighbouring mode).
    """
    i = int(np.argmin(np.abs(freq - peak_hz)))
    level = 0.5 * power[i]

    def crossing(step: int) -> float:
        k = i
        while 0 < k < len(power) - 1 and power[k + step] > level:
            if power[k + step] > power[k]:  # climbing again before half power: a neighbour's peak
                return math.nan
            k += step
        if not 0 < k < len(power) - 1 and power[k] > level:
            return math.nan
        f0, f1, p0, p1 = freq[k], freq[k + step], power[k], power[k + step]
        return float(f0 + (p0 - level) / (p0 - p1) * (f1 - f0))

    lo, hi = crossing(-1), crossing(1)
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return math.nan
    return float((hi - lo) / (hi + lo))


def _decay_basis(t: np.ndarray, sigma: float, wd: float, lam: float) -> np.ndarray:
    env = np.exp(-sigma * t)
    # Beside the mode: a real pole (the servos creeping back to their setpoints, kp/kv = 1/s on the RMS, which a
    # constant and a slope fitted far worse: 5-16 % residual against under 2 %) and an accelerometer offset.
    return np.column_stack([env * np.cos(wd * t), env * np.sin(wd * t), np.exp(-lam * t), np.ones_like(t)])


CREEP_GUESSES = (0.1, 0.5, 2.0)
"""1/s: starts for the real pole's rate; the fit keeps the best of the three (the residual has local minima in it)."""


def fit_free_decay(signal: np.ndarray | Sequence[float], dt: float, freq_hz: float, zeta: float = 0.05
                   ) -> tuple[float, float, float]:
    """Fits ``exp(-sigma t) (A cos(wd t) + B sin(wd t)) + C exp(-lam t) + D`` to a one-axis free decay by least
    squares, from the guess ``freq_hz`` (the damped frequency, e.g. :func:`spectral_peak`) and ``zeta``; the
    amplitudes are solved exactly for each ``(sigma, wd, lam)`` (variable projection), so only those are searched.

    Returns:
        The natural frequency (Hz), the damping ratio, and the residual's RMS over the signal's.

    Raises:
        ValueError: For a bad signal, ``dt`` or guess.
    """
    from scipy.optimize import least_squares

    y = _checked_signal(signal, dt)
    if y.shape[1] != 1:
        raise ValueError(f"signal: fit_free_decay takes one axis, got {y.shape[1]}")
    y = y[:, 0]
    if not (math.isfinite(freq_hz) and freq_hz > 0):
        raise ValueError(f"freq_hz: must be a positive number, got {freq_hz!r}")
    t = np.arange(len(y)) * dt
    scale = float(np.sqrt(np.mean((y - y.mean()) ** 2)))
    if scale == 0.0:
        raise ValueError("signal: constant, nothing to fit")
    y = y / scale
    wd0 = 2.0 * math.pi * freq_hz
    z0 = float(np.clip(zeta if math.isfinite(zeta) else 0.05, 1e-4, 0.5))

    def residual(p: np.ndarray) -> np.ndarray:
        basis = _decay_basis(t, p[0], p[1], p[2])
        coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
        return basis @ coef - y

    best = None
    for lam in CREEP_GUESSES:
        res = least_squares(residual, x0=[z0 * wd0, wd0, lam], bounds=([0.0, 0.5 * wd0, 0.0], [wd0, 1.5 * wd0, 50.0]),
                            x_scale=[z0 * wd0, wd0, lam], xtol=1e-12, ftol=1e-12)
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None
    sigma, wd = float(best.x[0]), float(best.x[1])
    wn = math.hypot(sigma, wd)
    return wn / (2.0 * math.pi), sigma / wn, float(np.sqrt(np.mean(best.fun ** 2)))


def principal_axis(signal: np.ndarray, dt: float, freq_hz: float) -> np.ndarray:
    """The unit direction in which a multi-axis record oscillates at ``freq_hz`` (a mode moves every axis in or
    against phase): the leading eigenvector of the real part of the axes' cross-spectrum at that frequency, so
    that stronger motion at other frequencies does not pull it."""
    x = _checked_signal(signal, dt)
    x = x - x.mean(axis=0)
    t = np.arange(x.shape[0]) * dt
    c = np.exp(-2j * math.pi * freq_hz * t) @ x
    w, v = np.linalg.eigh(np.real(np.outer(c, np.conj(c))))
    axis = v[:, int(np.argmax(w))]
    return axis if axis[int(np.argmax(np.abs(axis)))] >= 0 else -axis


def estimate_mode(signal: np.ndarray | Sequence[float], dt: float, fmin: float = FMIN_HZ, fmax: float = FMAX_HZ
                  ) -> ModeEstimate:
    """The dominant mode in ``[fmin, fmax]`` of a free decay (samples along axis 0, one or more axes, every
    ``dt`` s): the spectrum's peak and half-power damping, then the decay fit along the mode's direction
    (:func:`principal_axis`) started from them.

    Raises:
        ValueError: For a bad signal, ``dt`` or band, or no power in the band.
    """
    if not (math.isfinite(fmin) and math.isfinite(fmax) and 0.0 <= fmin < fmax):
        raise ValueError(f"band: expected 0 <= fmin < fmax, got {fmin!r}, {fmax!r}")
    x = _checked_signal(signal, dt)
    freq, power = power_spectrum(x, dt)
    peak = spectral_peak(freq, power, fmin, fmax)
    zeta_hp = half_power_damping(freq, power, peak)
    y = x @ principal_axis(x, dt, peak)
    fn, zeta, err = fit_free_decay(y, dt, peak, zeta_hp)
    return ModeEstimate(fn, zeta, peak, zeta_hp, err)


# --- exciting the arm --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Servo:
    """One joint servo as the primitive level drives it.

    Attributes:
        joint: The joint's name.
        actuator: Its actuator's id.
        qpos: The joint's qpos address.
        velocity: A rate loop (MuJoCo velocity actuator: ctrl is the commanded rate) rather than a position servo
            (ctrl is the setpoint).
        kpos: The position-hold loop's gain (1/s) of a rate loop: ``ctrl = rate + kpos (setpoint - q)``.
    """

    joint: str
    actuator: int
    qpos: int
    velocity: bool
    kpos: float


def servos(model: mujoco.MjModel, joints: Sequence[str], kpos: Mapping[str, float] | None = None) -> tuple[Servo, ...]:
    """The servo of each joint in ``joints`` (the actuator whose transmission is that joint). ``kpos``: the rate
    loops' position gains by joint (0 for a joint not in it).

    Raises:
        ValueError: For a joint the model does not have or that no actuator drives.
    """
    out = []
    for name in joints:
        try:
            jid = model.joint(name).id
        except KeyError:
            raise ValueError(f"joint {name!r}: not in the model") from None
        acts = [a for a in range(model.nu) if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)
                and int(model.actuator_trnid[a, 0]) == jid]
        if not acts:
            raise ValueError(f"joint {name!r}: no actuator drives it")
        a = acts[0]
        kind = _servo_kind(model, a)
        if kind is None:
            raise ValueError(f"joint {name!r}: its actuator is neither a position nor a velocity actuator")
        out.append(Servo(name, a, int(model.jnt_qposadr[jid]), kind == "velocity", float((kpos or {}).get(name, 0.0))))
    return tuple(out)


def _servo_kind(model: mujoco.MjModel, a: int) -> str | None:
    """``velocity`` (force ``kv (ctrl - qdot)``: ``biasprm[1] == 0``, ``biasprm[2] < 0``), ``position`` (a
    position term, ``biasprm[1] < 0``) or None (a motor or anything else the drive cannot command)."""
    if int(model.actuator_biastype[a]) != int(mujoco.mjtBias.mjBIAS_AFFINE):
        return None
    if model.actuator_biasprm[a, 1] == 0.0:
        return "velocity" if model.actuator_biasprm[a, 2] < 0.0 else None
    return "position" if model.actuator_biasprm[a, 1] < 0.0 else None


def rms_servos(model: mujoco.MjModel) -> tuple[Servo, ...]:
    """The six RMS servos, with the position-hold gains ``kp / kv`` of ``robots/spar_srms/control.toml``: the
    continuous equivalent of a rate loop with that outer loop is the position servo of gains kp and kv."""
    gains = {j["name"]: float(j["kp"]) / float(j["kv"]) for j in robots.load_control("spar_srms")["joints"]}
    return servos(model, resonance.RMS_JOINTS, gains)


@dataclass(frozen=True)
class Response:
    """What :func:`rate_response` (or :func:`pulse_response`) recorded.

    Attributes:
        dt: Sample interval (s).
        signal: The sensor, one row per sample, from the first sample after the command's end on.
        start_s: Time of the first row (s from the command's start).
        saturated_s: The last time (s from the command's start) a driven servo was at its torque limit; the
            record's linear part starts after it.
    """

    dt: float
    signal: np.ndarray
    start_s: float
    saturated_s: float

    def after(self, t_s: float) -> np.ndarray:
        """The rows from ``t_s`` (s from the command's start) on."""
        return self.signal[max(0, int(math.ceil((t_s - self.start_s) / self.dt))):]


def _last_at_limit(model: mujoco.MjModel, actuators: np.ndarray, times: list[float], forces: list[np.ndarray]
                   ) -> float:
    """The last of ``times`` at which one of ``actuators`` was at its torque limit (0 if none was)."""
    limited = model.actuator_forcelimited[actuators].astype(bool)
    if not np.any(limited) or not forces:
        return 0.0
    f = np.array(forces)[:, limited]
    lo, hi = model.actuator_forcerange[actuators[limited]].T
    hit = np.flatnonzero(np.any((f >= hi * (1.0 - 1e-9)) | (f <= lo * (1.0 - 1e-9)), axis=1))
    return float(times[hit[-1]]) if len(hit) else 0.0


def pulse_response(model: mujoco.MjModel, data: mujoco.MjData, drive: Sequence[Servo], joint: str, sensor: str,
                   rate: float = PULSE_RATE, pulse_s: float = PULSE_S, record_s: float = RECORD_S,
                   period_s: float = PERIOD_S, sample_s: float = SAMPLE_S) -> Response:
    """Commands ``joint`` at ``rate`` for ``pulse_s`` (whole periods) and then zero, every servo in ``drive``
    holding its joint where it started, and records ``sensor`` every ``sample_s`` from the pulse's end through
    ``record_s`` of free decay (:func:`rate_response`).

    Raises:
        ValueError: For a joint not in ``drive``, an unknown sensor or bad times.
    """
    if not (math.isfinite(pulse_s) and pulse_s > 0):
        raise ValueError(f"pulse_s: must be a positive number of seconds, got {pulse_s!r}")
    periods = max(1, int(round(pulse_s / period_s)))
    return rate_response(model, data, drive, joint, sensor, [rate] * periods, record_s, period_s, sample_s)


def rate_response(model: mujoco.MjModel, data: mujoco.MjData, drive: Sequence[Servo], joint: str, sensor: str,
                  rates: Sequence[float], record_s: float = RECORD_S, period_s: float = PERIOD_S,
                  sample_s: float = SAMPLE_S) -> Response:
    """Commands ``joint`` at ``rates[k]`` in servo period ``k`` and then zero, every servo in ``drive`` holding
    its joint where it started, and records ``sensor`` every ``sample_s`` from the command's end through
    ``record_s`` more. ``data`` is the start (posed and at rest, e.g. :func:`resonance.hold`); it is not
    changed.

    Raises:
        ValueError: For a joint not in ``drive``, an unknown sensor, no or non-finite rates or bad times.
    """
    by_joint = {s.joint: s for s in drive}
    if joint not in by_joint:
        raise ValueError(f"joint {joint!r}: not among the driven servos ({', '.join(by_joint)})")
    try:
        sens = model.sensor(sensor)
    except KeyError:
        raise ValueError(f"sensor {sensor!r}: not in the model") from None
    h = float(model.opt.timestep)
    steps = max(1, int(round(period_s / h)))
    every = max(1, int(round(sample_s / h)))
    command = np.asarray(rates, dtype=float)
    if command.ndim != 1 or len(command) == 0 or not np.all(np.isfinite(command)):
        raise ValueError(f"rates: expected one finite rate per servo period, got {len(command)} values")
    if not (math.isfinite(record_s) and record_s > 0 and math.isfinite(period_s) and period_s > 0
            and math.isfinite(sample_s) and sample_s > 0):
        raise ValueError(f"times: record_s, period_s and sample_s must be positive, got {record_s!r}, {period_s!r}, "
                         f"{sample_s!r}")
    pulse_periods = len(command)
    total = pulse_periods + int(math.ceil(record_s / period_s))
    d = mujoco.MjData(model)
    mujoco.mj_copyData(d, model, data)
    setpoint = {s.joint: float(d.qpos[s.qpos]) for s in drive}
    for s in drive:
        if not s.velocity:
            d.ctrl[s.actuator] = setpoint[s.joint]
    actuators = np.array([s.actuator for s in drive], dtype=int)
    adr, dim = int(sens.adr[0]), int(sens.dim[0])
    rows: list[np.ndarray] = []
    times: list[float] = []
    forces: list[np.ndarray] = []
    step = 0
    pulse_steps = pulse_periods * steps
    for period in range(total):
        u = float(command[period]) if period < pulse_periods else 0.0
        for s in drive:  # the rate loops' outer position loop: sampled once per period, as the sim's primitive
            if s.velocity:
                r = u if s.joint == joint else 0.0
                # setpoint[] is where the cycle starts; the law takes where it ends.
                d.ctrl[s.actuator] = rate_servo_command(r, setpoint[s.joint] + r * period_s, d.qpos[s.qpos], s.kpos,
                                                        period_s)
        target = by_joint[joint]
        done = 0
        while done < steps:
            if u:  # a position servo's setpoint ramps every step; a rate loop's ctrl is the period's
                n = 1
                setpoint[joint] += u * h
                if not target.velocity:
                    d.ctrl[target.actuator] = setpoint[joint]
            else:  # ctrl is constant until the next sample: one mj_step call (the Python loop cost 4x the physics)
                n = min(steps - done, every - (step - pulse_steps) % every)
            mujoco.mj_step(model, d, nstep=n)
            step += n
            done += n
            times.append(step * h)
            forces.append(d.actuator_force[actuators])  # fancy indexing: a copy
            if step > pulse_steps and (step - pulse_steps) % every == 0:  # the command's last force is not decay
                rows.append(d.sensordata[adr : adr + dim].copy())
    return Response(every * h, np.array(rows), (pulse_steps + every) * h,
                    _last_at_limit(model, actuators, times, forces))


class MeasuredMode(NamedTuple):
    """The first mode measured at one configuration: the lowest of the modes the pulsed joints excite."""

    freq_hz: float
    zeta: float
    joint: str
    """The pulsed joint whose decay gave it."""
    estimate: ModeEstimate


SETTLE_S = 1.0
"""Skipped after the pulse and after the last torque-limited step before the decay is fitted: the boom's higher
modes (2.5 Hz and up, damping ratio 0.1 to 0.45) have mostly died out by then."""


def measure_first_mode(model: mujoco.MjModel, q_rms: Sequence[float], data: mujoco.MjData | None = None,
                       joints: Sequence[str] = EXCITE_JOINTS, rate: float = PULSE_RATE, pulse_s: float = PULSE_S,
                       record_s: float = RECORD_S, fmin: float = FMIN_HZ, fmax: float = FMAX_HZ) -> MeasuredMode:
    """Pulses each of ``joints`` in turn with the RMS held at ``q_rms`` (:data:`resonance.RMS_JOINTS` order; every
    other joint as in ``data``, default the model's reference pose), fits each free decay of the tip accelerometer
    (:func:`estimate_mode`) and returns the lowest-frequency one.

    Raises:
        ValueError: For a bad configuration, joint or band (see :func:`pulse_response`, :func:`estimate_mode`).
    """
    d = mujoco.MjData(model)
    if data is not None:
        mujoco.mj_copyData(d, model, data)
    resonance.hold(model, d, q_rms)
    drive = rms_servos(model)
    found: list[MeasuredMode] = []
    for joint in joints:
        resp = pulse_response(model, d, drive, joint, resonance.TIP_ACCEL_SENSOR, rate, pulse_s, record_s)
        est = estimate_mode(resp.after(max(resp.start_s, resp.saturated_s) + SETTLE_S), resp.dt, fmin, fmax)
        found.append(MeasuredMode(est.freq_hz, est.zeta, joint, est))
    return min(found, key=lambda m: m.freq_hz)


def measured_table(shoulder_pitch: Sequence[float], elbow_pitch: Sequence[float], payload: resonance.Payload = "none",
                   shoulder_yaw: float = 0.0, wrist: tuple[float, float, float] = (0.0, 0.0, 0.0),
                   model: mujoco.MjModel | None = None,
                   progress: Callable[[int, int, MeasuredMode | None], None] | None = None) -> resonance.ModeTable:
    """:func:`resonance.mode_table`'s table measured instead (:func:`measure_first_mode` at every grid point,
    angles in rad); a point where no mode could be measured (no power in the band) is NaN, as the linearised
    table's point without a mode is. ``progress(i, k, mode or None)`` is called after each point (a long grid
    reports as it goes)."""
    m = resonance.payload_model(payload) if model is None else model
    sp, ep = np.asarray(shoulder_pitch, dtype=float), np.asarray(elbow_pitch, dtype=float)
    freq = np.full((len(sp), len(ep)), np.nan)
    zeta = np.full_like(freq, np.nan)
    for i, pitch in enumerate(sp.tolist()):
        for k, elbow in enumerate(ep.tolist()):
            try:
                found: MeasuredMode | None = measure_first_mode(m, (shoulder_yaw, pitch, elbow, *wrist))
            except ValueError:
                found = None
            if found is not None:
                freq[i, k], zeta[i, k] = found.freq_hz, found.zeta
            if progress is not None:
                progress(i, k, found)
    return resonance.ModeTable(payload, float(shoulder_yaw), sp, ep, freq, zeta)


# --- residual vibration of a shaped move, measured -----------------------------------------------------------------

STEP_JOINT = "rms_shoulder_pitch"
STEP_S = 3.0
"""The velocity step of Singer & Seering's test (SS-08): the joint's unloaded rate limit for 3 s, then zero."""
TAIL_S = 8.0
"""Recorded after the longest shaped command ends."""


def shaped_rates(step: np.ndarray, shaper: shaping.Shaper | None, period_s: float = PERIOD_S) -> np.ndarray:
    """``step`` (one rate per servo period) through ``shaper`` as the sim applies it (:class:`ShapedCommand`,
    impulses on the period grid), run on until the shaped command is back at zero."""
    if shaper is None:
        return np.asarray(step, dtype=float)
    f = shaping.ShapedCommand(shaper, period_s, 1)
    tail = int(round(shaper.duration_s / period_s)) + 1
    return np.array([f.step(np.array([u]))[0] for u in np.concatenate([step, np.zeros(tail)])])


def max_rate(joint: str = STEP_JOINT, loaded: bool = False) -> float:
    """A joint's rate limit (rad/s) from ``robots/spar_srms/control.toml``: unloaded, or loaded (the FTS on the
    end: ``rate_limit_loaded``), the step's "maximum rate" (SS-08).

    Raises:
        ValueError: For a joint that is not an RMS joint.
    """
    for j in robots.load_control("spar_srms")["joints"]:
        if j["name"] == joint:
            return float(j["rate_limit_loaded" if loaded else "rate_limit"])
    raise ValueError(f"joint {joint!r}: not an RMS joint ({', '.join(resonance.RMS_JOINTS)})")


def mode_amplitude(signal: np.ndarray, dt: float, mode: resonance.Mode) -> float:
    """The amplitude of ``mode`` (known frequency and damping) at the start of a record: the damped sinusoid's
    coefficients by linear least squares along the mode's direction, beside an offset and a slope. Other modes
    and the servos' creep are nearly orthogonal to it over a few of its periods, so this reads the one mode a
    shaper was designed for, where the record's peak would read them all."""
    x = _checked_signal(signal, dt)
    wn = 2.0 * math.pi * mode.freq_hz
    sigma, wd = mode.zeta * wn, wn * math.sqrt(1.0 - mode.zeta**2)
    y = x @ principal_axis(x, dt, wd / (2.0 * math.pi))
    t = np.arange(len(y)) * dt
    env = np.exp(-sigma * t)
    basis = np.column_stack([env * np.cos(wd * t), env * np.sin(wd * t), np.ones_like(t), t])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return float(math.hypot(coef[0], coef[1]))


def step_residuals(model: mujoco.MjModel, q_rms: Sequence[float], shapers: Sequence[shaping.Shaper | None],
                   mode: resonance.Mode | None = None, rate: float | None = None, step_s: float = STEP_S,
                   joint: str = STEP_JOINT, data: mujoco.MjData | None = None) -> list[float]:
    """The residual vibration a velocity step on ``joint`` (``rate``, default its unloaded rate limit, for
    ``step_s``) leaves through each of ``shapers`` (None: unshaped), the RMS held at ``q_rms``, all judged from
    the moment the longest shaped command has ended (each case over the same span, as ``bench/shaping.py``
    does): with ``mode``, that mode's amplitude then (:func:`mode_amplitude`: what ``Shaper.residual`` predicts,
    as a fraction of the unshaped one); without, the tip accelerometer's largest magnitude (m/s^2) from then on.

    Raises:
        ValueError: For a bad configuration, joint or times.
    """
    if rate is None:
        rate = max_rate(joint)
    if not (math.isfinite(step_s) and step_s > 0):
        raise ValueError(f"step_s: must be a positive number of seconds, got {step_s!r}")
    d = mujoco.MjData(model)
    if data is not None:
        mujoco.mj_copyData(d, model, data)
    resonance.hold(model, d, q_rms)
    drive = rms_servos(model)
    step = np.full(max(1, int(round(step_s / PERIOD_S))), float(rate))
    commands = [shaped_rates(step, s) for s in shapers]
    end = max(len(c) for c in commands) * PERIOD_S
    tail = TAIL_S if mode is None else max(TAIL_S, 4.0 / mode.freq_hz)  # a few of the mode's periods to fit
    out = []
    for c in commands:
        resp = rate_response(model, d, drive, joint, resonance.TIP_ACCEL_SENSOR, c, end - len(c) * PERIOD_S + tail)
        after = resp.after(end + PERIOD_S)
        out.append(mode_amplitude(after, resp.dt, mode) if mode is not None
                   else float(np.max(np.linalg.norm(after, axis=1))))
    return out
