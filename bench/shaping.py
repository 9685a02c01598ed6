"""Singer & Seering's result (seed SS-08) on the flexible RMS: a velocity step to the maximum rate and back to
zero, unshaped and through each shaper, at three configurations, unloaded and with the FTS, in one run.

Per case: the first mode (server/sim/resonance.py, at that configuration, servos holding), the residual
vibration after the move (``--measure deflection``, the default: the tip's deflection from the rigid kinematics,
server/sim/flex.py's measure, as its largest distance from its final value once every shaped command has ended,
in mm; ``accel``: the tip accelerometer's largest reading, mm/s^2, which weighs the higher modes by their
frequency squared; each also as % of unshaped), the 5 % settling time (after the command ends, until the
deflection stays within 5 % of the unshaped residual), the time the shaper adds to the move, and the energy the
RMS actuators spend (integral of |torque x rate|, shaped over unshaped; the seed: 20 % less, SS-11). Then the
design-frequency error from -30 % to +30 % at the middle configuration, unloaded.

Physics only, no sim loop: the stand scenes of the modal analysis (the arm alone, or with the FTS on its end
effector), flex on, every servo holding; the shoulder pitch's rate servo is commanded as the sim commands it
(server/sim/servo.py rate_servo_command: the setpoint's rate plus the hold term, once per 80 ms cycle, SS-06).
The step has no acceleration limit, as the seed's test input (the sim's single-joint mode ramps it, which shapes
it a little itself; tests/test_server/test_shaping_flex.py measures that path).

Measured (December 2026, rate servos): the digital sequence cuts the residual 26x, 32x and 81x unloaded at the
three configurations (the seed: 25x, SS-08) and 23-60x with the FTS; ZV, ZVD and EI 7-113x. Over the design
error the digital sequence keeps 4x at -20 % and 9x at +20 % (theory, Shaper.residual: 13x and 15x): what
rings then is partly the second in-plane mode (0.97 Hz at elbow -90 deg), which a sequence designed for the
first passes, and the rate step's brief torque saturation. Energy: 29-88 % less. With the first wave's stiff
position servos (no feed-forward, a 1 s lag) the same bench gave 1.0-1.3x unloaded.
Run: ``python bench/shaping.py [--move 3] [--measure accel|deflection]``.
"""

from __future__ import annotations

import argparse
import math

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
import numpy as np

import robots
from server.sim import excitation, resonance, shaping
from server.sim.flex import tip_deflection
from server.sim.servo import rate_servo_command

PERIOD = shaping.RMS_SERVO_PERIOD_S
RATE = 0.04  # rad/s: the shoulder pitch's unloaded rate limit (robots/spar_srms/control.toml)
JOINT = "rms_shoulder_pitch"
SHOULDER = math.radians(30.0)
ELBOWS = (-150.0, -90.0, -20.0)  # deg
SHAPERS = ("zv", "zvd", "ei", "digital")


class Run:
    """One stand model posed at a configuration, driven by a rate command through one servo."""

    def __init__(self, model: mujoco.MjModel, q_rms: list[float], accel: bool) -> None:
        self.model = model
        self.accel_measure = accel
        self.data = mujoco.MjData(model)
        resonance.hold(model, self.data, q_rms)
        self.start = mujoco.MjData(model)
        mujoco.mj_copyData(self.start, model, self.data)
        servos = excitation.rms_servos(model)  # actuators, qpos and hold gains kp/kv, in RMS_JOINTS order
        self.rms_actuators = np.array([s.actuator for s in servos])
        self.rms_dofs = np.array([model.jnt_dofadr[model.actuator_trnid[a, 0]] for a in self.rms_actuators])
        self.rms_qpos = np.array([s.qpos for s in servos])
        self.joint = resonance.RMS_JOINTS.index(JOINT)
        self.hold_gain = np.array([s.kpos for s in servos])
        self.flex = np.array([model.joint(j).id for j in robots.flex_joints("spar_srms")], dtype=int)
        self.flex_qpos = model.jnt_qposadr[self.flex]
        self.tip = model.site(resonance.TIP_SITE).id
        sensor = model.sensor(resonance.TIP_ACCEL_SENSOR)
        self.accel = slice(int(sensor.adr[0]), int(sensor.adr[0]) + 3)

    def deflection(self) -> np.ndarray:
        return tip_deflection(self.data, self.flex, self.flex_qpos, self.tip)

    def drive(self, rates: np.ndarray, tail_s: float) -> tuple[np.ndarray, float]:
        """The deflection each servo period while ``rates`` (one per period) run and ``tail_s`` after, and the
        actuators' energy. The RMS's rate servos as the sim runs them (server/sim/servo.py): once per 80 ms cycle
        each joint's command is its setpoint's rate plus the hold term on where the joint is, held for the cycle."""
        mujoco.mj_copyData(self.data, self.model, self.start)
        steps = int(round(PERIOD / self.model.opt.timestep))
        h = self.model.opt.timestep
        energy = 0.0
        out = []
        setpoint = self.data.qpos[self.rms_qpos].copy()
        rate = np.zeros(len(self.rms_actuators))
        for u in np.concatenate([rates, np.zeros(int(tail_s / PERIOD))]):
            rate[self.joint] = u
            setpoint += rate * PERIOD
            self.data.ctrl[self.rms_actuators] = rate_servo_command(rate, setpoint, self.data.qpos[self.rms_qpos],
                                                                    self.hold_gain, PERIOD)
            for _ in range(steps):
                mujoco.mj_step(self.model, self.data)
                energy += float(np.abs(self.data.actuator_force[self.rms_actuators]
                                       * self.data.qvel[self.rms_dofs]).sum()) * h
            out.append(self.data.sensordata[self.accel].copy() if self.accel_measure else self.deflection())
        return np.array(out), energy


def residual(trace: np.ndarray, from_index: int, accel: bool) -> float:
    """The largest reading after ``from_index``: of the acceleration itself, or of the deflection's distance from
    where it ends up."""
    after = trace[from_index:]
    return float(np.max(np.linalg.norm(after - (0.0 if accel else after[-1]), axis=1)))


def settling_s(trace: np.ndarray, from_index: int, level: float) -> float:
    after = np.linalg.norm(trace[from_index:] - trace[-1], axis=1)
    outside = np.flatnonzero(after > level)
    return 0.0 if len(outside) == 0 else (outside[-1] + 1) * PERIOD


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--move", type=float, default=3.0, help="seconds at the maximum rate")
    parser.add_argument("--measure", choices=("accel", "deflection"), default="deflection",
                        help="residual from the tip accelerometer or the tip deflection")
    args = parser.parse_args()
    accel = args.measure == "accel"
    unit = "mm/s2" if accel else "mm"
    step = np.full(int(round(args.move / PERIOD)), RATE)
    tail_s = 8.0
    print(f"velocity step: {JOINT} at {RATE} rad/s for {args.move:.1f} s, then 0 (servo period {PERIOD} s); "
          f"shoulder pitch {math.degrees(SHOULDER):.0f} deg, shoulder yaw 0, wrist straight; flex on")
    print(f"{'payload':<7} {'elbow':>6} {'mode Hz':>7} {'zeta':>6} {'shaper':<8} {'resid ' + unit:>11} {'% unsh':>7} "
          f"{'x less':>7} {'settle s':>8} {'+time s':>7} {'energy':>7}")
    sweep_case = None
    for payload in ("none", "fts"):
        model = resonance.payload_model(payload)
        for elbow in ELBOWS:
            q = [0.0, SHOULDER, math.radians(elbow), 0.0, 0.0, 0.0]
            run = Run(model, q, accel)
            mode = resonance.first_modes(model, run.data, q, n=1)[0]
            end = len(step) + 1
            plain_trace, plain_energy = run.drive(step, tail_s)
            # Measured from the end of the longest shaped command, so every case is judged on the same span.
            longest = max(shaping.design(s, mode.freq_hz, mode.zeta, PERIOD).duration_s for s in SHAPERS)
            judge = end + int(math.ceil(longest / PERIOD)) + 1
            plain = residual(plain_trace, judge, accel)
            print(f"{payload:<7} {elbow:6.0f} {mode.freq_hz:7.3f} {mode.zeta:6.3f} {'none':<8} {plain * 1000:11.2f} "
                  f"{100.0:7.1f} {1.0:7.1f} {settling_s(plain_trace, end, 0.05 * plain):8.2f} {0.0:7.2f} {1.0:7.2f}")
            for name in SHAPERS:
                sh = shaping.design(name, mode.freq_hz, mode.zeta, PERIOD)
                trace, energy = run.drive(excitation.shaped_rates(step, sh, PERIOD), tail_s - sh.duration_s)
                r = residual(trace, judge, accel)
                print(f"{'':<7} {'':>6} {'':>7} {'':>6} {name:<8} {r * 1000:11.2f} {100 * r / plain:7.2f} "
                      f"{plain / max(r, 1e-12):7.1f} {settling_s(trace, end, 0.05 * plain):8.2f} "
                      f"{sh.duration_s:7.2f} {energy / plain_energy:7.2f}")
            if payload == "none" and elbow == ELBOWS[1]:
                sweep_case = (run, mode, plain, judge)
    assert sweep_case is not None
    run, mode, plain, judge = sweep_case
    errors = (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3)
    print(f"\ndesign-frequency error, unloaded, elbow {ELBOWS[1]:.0f} deg (mode {mode.freq_hz:.3f} Hz): residual as "
          "% of unshaped (the shaper designed for mode x (1 + error))")
    print(f"{'shaper':<8} " + " ".join(f"{e * 100:+6.0f}%" for e in errors))
    for name in SHAPERS:
        cells = []
        for e in errors:
            sh = shaping.design(name, mode.freq_hz * (1 + e), mode.zeta, PERIOD)
            trace, _ = run.drive(excitation.shaped_rates(step, sh, PERIOD), tail_s - sh.duration_s + 1.0)
            cells.append(100 * residual(trace, judge + int(round(max(0.0, sh.duration_s - 1.76) / PERIOD)), accel)
                         / plain)
        print(f"{name:<8} " + " ".join(f"{c:7.2f}" for c in cells))
    print("\nexpected (issue 15): digital >= 25x less than unshaped at the design frequency unloaded, >= 10x over "
          "+-20 % error; the seed: 25x (SS-08), 20 % less energy (SS-11)")


if __name__ == "__main__":
    main()
