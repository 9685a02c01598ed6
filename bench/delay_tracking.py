"""The man-in-the-loop tracking experiment of McLaughlin and Staunton (seed MS-05) with two scripted operators,
with and without the predictive display (MS-07), plus the predictor's free-space accuracy.

Task: the ``ms05`` protocol's (``experiments/protocols/ms05.toml``): the left FTS tool, in Cartesian rate control
(body frame, coarse), follows a target moving side to side along body y with random peak amplitudes under a
0.03 Hz cap (``experiments.target.Motion``, the protocol's first run's seed: the same target in every case). The
target is at the robot, so the operator sees it through the downlink like everything else; without the predictor
it sees the delayed tool, with it the phantom (the robot as it will be when its commands arrive).

Operators (``experiments/subjects.py``), each with a 0.3 s reaction time: ``fixed-gain``, a continuous
compensatory tracker (a tool rate of K times the error it sees, clipped at full deflection: the bench's only
operator until issue 19), and ``move-and-wait``, the strategy the seed's operators fell back to at 2 and 4 s: one
push sized to the error it sees, then hands off for the display's lag (the loop delay without the predictor, none
with it) before it looks again.

Loop delay T = T_up + T_down, split evenly (only the total matters, MS-03). Scored by
``experiments.metrics.tracking_metrics`` over the protocol's scored part: RMS error (tool against target at the
same instant), lag-removed error (against the target ``lag`` earlier, the least over lags up to T + 3 s: no display
beats causality, MS-02, so this is what the operator's loop adds), the move-and-wait fraction and the time at the
controller's limit. A case is bounded while its lag-removed error stays under half the target's mean peak amplitude
and the command is at full deflection less than 10 % of the time (an unstable loop swings into saturation). The
bench then says which operator reproduces the seed's ordering (bounded at every delay without the predictor, RMS
error growing with the delay), and prints the MS-04 bound at each delay beside the target's frequency and the
fixed-gain loop's bandwidth K / 2 pi. Last, the predictor's tool-position error one delay ahead during free-space
motion. Run: ``python bench/delay_tracking.py [--seconds 120] [--delays 0,2,4]``.
"""

from __future__ import annotations

import argparse
import math
import time

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
import numpy as np

from experiments import bound, protocol, subjects
from experiments.metrics import Trace, tracking_metrics
from experiments.target import Motion
from server.protocol import messages as msg
from server.sim import SimLoop
from workstation_ui.delay_study import DelayedRobot
from workstation_ui.model.features.experiment import body_frame_tool

DT = 0.01
TICK_HZ = round(1 / DT)
BOUNDED_ERROR = 0.5
"""A bounded case's lag-removed error is under this fraction of the target's mean peak amplitude."""
BOUNDED_LIMIT = 0.10
"""... and its command at full deflection less than this fraction of the scored time."""


def body_y(state_pose: dict) -> float:
    """The left tool's y in the FTS body frame, from world poses, as the EXPERIMENT page reads it."""
    tool = body_frame_tool(state_pose, "fts_left")
    assert tool is not None
    return tool[1]


def predicted_y(h: DelayedRobot) -> float:
    r_body, p_body = h.pred.pose("fts_body")
    _, p_tool = h.pred.pose("fts_left_tool")
    return float((r_body.T @ (p_tool - p_body))[1])


def run_case(world, task: protocol.Protocol, motion: Motion, operator: subjects.OperatorName,  # noqa: ANN001
             loop_delay: float, use_predictor: bool, gain: float) -> dict:
    h = DelayedRobot(world, loop_delay / 2, loop_delay / 2)
    h.command("mode", {"arm": "fts_left", "mode": "cartesian"})
    h.command("hand_controller", {"arm": "fts_left", "frame": "body", "scale": "coarse"})
    h.run(loop_delay + 1.0)
    v_max = h.robot.rate_modes.fts.max_linear
    if operator == "fixed-gain":
        op: subjects.Operator = subjects.FixedGain(v_max, gain)
    else:
        op = subjects.make_operator(operator, v_max, loop_delay, use_predictor)
    y0 = body_y(h.delayed.poses)
    t0 = h.t
    trace = Trace()

    def step() -> None:
        t = h.t - t0
        # What the display shows now: the target as telemetry brings it, the tool delayed or predicted.
        target_seen = motion.position(t - h.d_down)
        tool_seen = (predicted_y(h) if use_predictor else body_y(h.delayed.poses)) - y0
        deflection = op.command(t, target_seen - tool_seen)
        h.send_input("thc", {"v": [0.0, deflection, 0.0]})
        h.send_input("rhc", {"w": [0.0, 0.0, 0.0]})
        trace.append(t, motion.position(t), body_y(h.robot.snapshot().poses) - y0, deflection, target_seen,
                     tool_seen)

    wall = time.perf_counter()
    h.run(motion.duration_s, step, DT, predict=use_predictor)
    wall = time.perf_counter() - wall
    metrics = tracking_metrics(trace, loop_delay, task.scored_from_s, motion.duration_s)
    assert metrics is not None
    lo, hi = task.target.amplitude_m
    bounded = (metrics.lag_removed_error_m < BOUNDED_ERROR * 0.5 * (lo + hi)
               and metrics.limit_fraction < BOUNDED_LIMIT)
    return {"metrics": metrics, "bounded": bounded, "resyncs": h.pred.resyncs, "wall": wall}


def reproduces(results: dict, operator: str, delays: list[float]) -> tuple[bool, str]:
    """Whether ``operator``'s cases without the predictor show the seed's ordering, and why (from the numbers)."""
    cases = [results[(operator, d, False)] for d in delays]
    unbounded = [d for d, r in zip(delays, cases, strict=True) if not r["bounded"]]
    rms = [r["metrics"].rms_error_m for r in cases]
    growing = all(b > a for a, b in zip(rms, rms[1:], strict=False))
    rms_text = " < ".join(f"{100 * e:.1f}" for e in rms) if growing else ", ".join(f"{100 * e:.1f}" for e in rms)
    if unbounded:
        return False, f"unbounded at {', '.join(f'{d:g} s' for d in unbounded)} without the predictor"
    if not growing:
        return False, f"bounded, but its RMS error does not grow with the delay ({rms_text} cm)"
    return True, f"bounded at every delay without the predictor, RMS error growing with it ({rms_text} cm)"


def free_space_prediction(world, loop_delay: float) -> dict[str, float]:  # noqa: ANN001
    """A 3 s THC push, then release: the predictor's tool position for robot time t + T_up, made at t,
    against where the tool really was then. Returns max, RMS and travel in metres, and what a predictor
    step costs without and with a re-sync (mean and max, s)."""
    h = DelayedRobot(world, loop_delay / 2, loop_delay / 2)
    h.command("mode", {"arm": "fts_left", "mode": "cartesian"})
    h.run(loop_delay + 1.0)
    predictions: list[tuple[float, np.ndarray]] = []
    start = h.t

    def operator() -> None:
        push = 0.5 if h.t - start < 3.0 else 0.0
        h.send_input("thc", {"v": [0.0, push, 0.3 * push]})
        h.send_input("rhc", {"w": [0.0, 0.0, 0.0]})
        predictions.append((h.t + h.d_up, h.pred.pose("fts_left_tool")[1]))

    h.run(6.0 + loop_delay, operator)
    model = h.robot.world.model
    data = mujoco.MjData(model)
    data.qpos[:] = h.robot.world.data.qpos
    adr = h.robot.world.qpos_adr
    sid = model.site("fts_left_tool").id
    errors, positions = [], []
    for t_robot, p_pred in predictions:
        if t_robot > h.t:
            break
        data.qpos[adr] = h.truth_at(t_robot)
        mujoco.mj_kinematics(model, data)
        errors.append(float(np.linalg.norm(p_pred - data.site_xpos[sid])))
        positions.append(data.site_xpos[sid].copy())
    travel = float(np.linalg.norm(positions[-1] - positions[0]))
    return {"max": max(errors), "rms": float(np.sqrt(np.mean(np.square(errors)))), "travel": travel,
            "step_mean": float(np.mean(h.step_s)), "step_max": max(h.step_s),
            "resync_mean": float(np.mean(h.resync_s)) if h.resync_s else math.nan,
            "resync_max": max(h.resync_s, default=math.nan), "resyncs": len(h.resync_s)}


def _row(operator: str, delay: float, use_predictor: bool, r: dict) -> str:
    m: msg.TrackingMetrics = r["metrics"]
    mw = "--" if m.move_and_wait_fraction is None else f"{100 * m.move_and_wait_fraction:.0f} %"
    return (f"{operator:>13} {delay:>5.1f} s {'predictor' if use_predictor else 'delayed':>9} "
            f"{100 * m.rms_error_m:>7.2f} cm {100 * m.lag_removed_error_m:>7.2f} cm {m.lag_s:>5.1f} s {mw:>6} "
            f"{100 * m.limit_fraction:>6.0f} % {'yes' if r['bounded'] else 'NO':>7} "
            f"{r['resyncs'] if use_predictor else '-':>8} {r['wall']:>6.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=None,
                        help="tracking time per case (default the ms05 protocol's run, 120 s)")
    parser.add_argument("--gain", type=float, default=1.0, help="fixed-gain operator's K, 1/s (works at 0 s delay)")
    parser.add_argument("--delays", default="0,2,4", help="loop delays T = up + down, s")
    parser.add_argument("--operators", default=",".join(subjects.OPERATORS), help="which operators to run")
    parser.add_argument("--no-free-space", action="store_true", help="skip the predictor's free-space accuracy")
    args = parser.parse_args()
    task = protocol.load(protocol.library()["ms05"])
    duration = task.duration_s if args.seconds is None else args.seconds
    motion = Motion(task.target, duration, task.plan()[0].motion_seed)
    world = SimLoop().world
    delays = [float(x) for x in args.delays.split(",")]
    operators: list[subjects.OperatorName] = [o for o in subjects.OPERATORS if o in args.operators.split(",")]
    lo, hi = task.target.amplitude_m
    print(f"ms05 target: cap {task.target.max_hz} Hz, peaks {100 * lo:.0f} to {100 * hi:.0f} cm at random, peak "
          f"speed {100 * motion.peak_speed_m_s():.1f} cm/s (FTS left tool, body y); {duration:.0f} s per case, scored "
          f"from {task.scored_from_s:.0f} s; reaction {subjects.REACTION_S} s; fixed-gain K {args.gain} /s")
    print(f"{'operator':>13} {'delay':>7} {'display':>9} {'RMS':>10} {'lag-rm':>10} {'lag':>7} {'m&w':>6} "
          f"{'limit':>8} {'bounded':>7} {'re-syncs':>8} {'wall':>8}")
    results: dict[tuple[str, float, bool], dict] = {}
    for operator in operators:
        for delay in delays:
            for use_predictor in (False, True):
                r = run_case(world, task, motion, operator, delay, use_predictor, args.gain)
                results[(operator, delay, use_predictor)] = r
                print(_row(operator, delay, use_predictor, r), flush=True)
    print()
    for operator in operators:
        ok, why = reproduces(results, operator, delays)
        print(f"{operator}: {'reproduces' if ok else 'does not reproduce'} the seed's ordering (MS-05): {why}")
        with_pred = [results[(operator, d, True)] for d in delays if d > 0]
        if with_pred:
            fixed = all(r["bounded"] for r in with_pred)
            print(f"  with the predictor: {'bounded' if fixed else 'NOT bounded'} at every delay; lag-removed "
                  + ", ".join(f"{100 * r['metrics'].lag_removed_error_m:.1f}" for r in with_pred) + " cm")
    print()
    fg = subjects.FixedGain(1.0, args.gain)
    print(f"MS-04 bound (experiments.bound) against the target's {task.target.max_hz} Hz and the fixed-gain loop's "
          f"K / 2 pi = {fg.bandwidth_hz:.3f} Hz:")
    for delay in delays:
        if delay <= 0.0:
            print(f"  T = {delay:.0f} s: no bound")
            continue
        family = ", ".join(f"zeta {z}: {bound.bound_hz(delay, z):.3f}" for z in bound.ZETA_FAMILY)
        b = bound.bound_hz(delay, task.zeta)
        print(f"  T = {delay:.0f} s: bound {family} Hz; the target is {'below' if task.target.max_hz < b else 'ABOVE'} "
              f"it at zeta {task.zeta} ({task.target.max_hz / b:.2f} of it), the fixed-gain loop "
              f"{'below' if fg.bandwidth_hz < b else 'above'} it ({fg.bandwidth_hz / b:.2f})")
    if args.no_free_space:
        return
    print()
    for delay in delays:
        if delay <= 0.0:
            continue
        f = free_space_prediction(world, delay)
        print(f"predictor tool-position error one delay ahead (T = {delay:.0f} s, free-space push of "
              f"{f['travel'] * 100:.0f} cm): max {f['max'] * 1000:.1f} mm, RMS {f['rms'] * 1000:.1f} mm "
              f"(goal at 2 s: <= 10 mm max, <= 5 mm RMS)")
        print(f"  predictor cost: a step of {1000 // TICK_HZ} ms (the station's 30 Hz step covers 33 ms) "
              f"{f['step_mean'] * 1e3:.2f} ms mean, "
              f"{f['step_max'] * 1e3:.2f} ms max; re-sync with its replay of one round trip "
              f"{f['resync_mean'] * 1e3:.1f} ms mean, {f['resync_max'] * 1e3:.1f} ms max ({f['resyncs']} re-syncs)")


if __name__ == "__main__":
    main()
