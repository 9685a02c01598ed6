"""The man-in-the-loop tracking experiment of McLaughlin and Staunton (seed MS-05) with a scripted operator,
with and without the predictive display (MS-07), plus the predictor's free-space accuracy.

Task: the left FTS tool, in Cartesian rate control (body frame), follows a target that moves side to side
(body y) at 0.03 Hz, the frequency at which the seed's operators rated 0, 2 and 4 s of loop delay
satisfactory, marginal and unsatisfactory. The target is at the robot, so the operator sees it through
the downlink like everything else.

Operator model: a compensatory tracker with a 0.3 s reaction time and gain K (1/s): it commands a tool
rate of K times the error it sees, clipped to full THC deflection. Without the predictor it sees the
delayed telemetry; with it, the phantom (the robot as it will be when its commands arrive).

Loop delay T = T_up + T_down, split evenly (only the total matters, MS-03). Printed per case: RMS error
of the tool against the target ``raw`` (at the same instant) and ``lag-removed`` (against the target T
earlier: no display can beat causality, MS-02, so this is the error the operator's loop adds), the
fraction of time the THC sat at full deflection, and whether the loop was stable (lag-removed RMS over
the last third under half the target amplitude, and the THC at its limit less than 10 % of the time:
an unstable operator loop swings into saturation). Then the predictor's tool-position error
one delay ahead during free-space motion. Run: ``python bench/delay_tracking.py [--seconds 70]``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections import deque

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
import numpy as np

from server.sim import SimLoop
from workstation_ui.delay_study import DelayedRobot

TARGET_HZ = 0.03
AMPLITUDE_M = 0.08
REACTION_S = 0.3
DT = 0.01
TICK_HZ = round(1 / DT)


def body_y(state_pose: dict, tool: str = "fts_left_tool") -> float:
    """The tool's y in the FTS body frame, from world poses (x, y, z, qw, qx, qy, qz)."""
    body, tl = state_pose["fts_body"], state_pose[tool]
    r = np.empty(9)
    mujoco.mju_quat2Mat(r, np.asarray(body[3:], float))
    return float((r.reshape(3, 3).T @ (np.asarray(tl[:3]) - np.asarray(body[:3])))[1])


def predicted_y(h: DelayedRobot) -> float:
    r_body, p_body = h.pred.pose("fts_body")
    _, p_tool = h.pred.pose("fts_left_tool")
    return float((r_body.T @ (p_tool - p_body))[1])


def run_case(world, loop_delay: float, gain: float, use_predictor: bool, seconds: float) -> dict:  # noqa: ANN001
    h = DelayedRobot(world, loop_delay / 2, loop_delay / 2)
    h.command("mode", {"arm": "fts_left", "mode": "cartesian"})
    h.command("hand_controller", {"arm": "fts_left", "frame": "body", "scale": "coarse"})
    h.run(loop_delay + 1.0)
    v_max = h.robot.rate_modes.fts.max_linear
    y0 = body_y(h.delayed.poses)
    t0 = h.t
    seen: deque[tuple[float, float]] = deque()  # (station time, error the operator sees)
    log: list[tuple[float, float, float]] = []  # robot time, true tool y, deflection
    saturated = 0
    steps = 0

    def target(t_robot: float) -> float:
        return y0 + AMPLITUDE_M * math.sin(2 * math.pi * TARGET_HZ * (t_robot - t0))

    def operator() -> None:
        nonlocal saturated, steps
        # What the display shows now: the target as telemetry brings it, the tool delayed or predicted.
        target_seen = target(h.t - h.d_down)
        tool_seen = predicted_y(h) if use_predictor else body_y(h.delayed.poses)
        seen.append((h.t, target_seen - tool_seen))
        while len(seen) > 1 and seen[1][0] <= h.t - REACTION_S:
            seen.popleft()
        deflection = float(np.clip(gain * seen[0][1] / v_max, -1.0, 1.0))
        saturated += abs(deflection) >= 0.999
        steps += 1
        h.send_input("thc", {"v": [0.0, deflection, 0.0]})
        h.send_input("rhc", {"w": [0.0, 0.0, 0.0]})
        log.append((h.t, body_y(h.robot.snapshot().poses), deflection))

    wall = time.perf_counter()
    h.run(seconds, operator, DT, predict=use_predictor)
    wall = time.perf_counter() - wall
    t = np.array([r[0] for r in log])
    y = np.array([r[1] for r in log])
    keep = t - t0 > 10.0  # past the start-up transient
    raw = y[keep] - np.array([target(tt) for tt in t[keep]])
    lagged = y[keep] - np.array([target(tt - loop_delay) for tt in t[keep]])
    last_third = float(np.sqrt(np.mean(np.square(np.array_split(lagged, 3)[2]))))
    stable = last_third < 0.5 * AMPLITUDE_M and saturated / max(1, steps) < 0.10
    return {"raw": float(np.sqrt(np.mean(np.square(raw)))), "lagged": float(np.sqrt(np.mean(np.square(lagged)))),
            "saturated": saturated / max(1, steps), "stable": stable, "resyncs": h.pred.resyncs, "wall": wall}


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=70.0, help="tracking time per case (2 target periods)")
    parser.add_argument("--gain", type=float, default=1.0, help="operator gain K, 1/s (works at 0 s delay)")
    parser.add_argument("--delays", default="0,2,4", help="loop delays T = up + down, s")
    args = parser.parse_args()
    world = SimLoop().world
    delays = [float(x) for x in args.delays.split(",")]
    print(f"target {TARGET_HZ} Hz, amplitude {AMPLITUDE_M * 100:.0f} cm (FTS left tool, body y); operator gain "
          f"{args.gain} /s, reaction {REACTION_S} s; {args.seconds:.0f} s per case")
    print(f"{'loop delay':>10} {'display':>10} {'RMS raw':>9} {'RMS lag-removed':>16} {'THC at limit':>13} "
          f"{'stable':>7} {'re-syncs':>9} {'wall':>7}")
    results = {}
    for delay in delays:
        for use_predictor in (False, True):
            r = run_case(world, delay, args.gain, use_predictor, args.seconds)
            results[(delay, use_predictor)] = r
            print(f"{delay:>8.1f} s {'predictor' if use_predictor else 'delayed':>10} {r['raw'] * 100:>7.2f} cm "
                  f"{r['lagged'] * 100:>14.2f} cm {r['saturated'] * 100:>11.0f} % {'yes' if r['stable'] else 'NO':>7} "
                  f"{r['resyncs'] if use_predictor else '-':>9} {r['wall']:>5.1f} s")
    base = results[(delays[0], False)]["lagged"]
    for delay in delays[1:]:
        without, with_ = results[(delay, False)]["lagged"], results[(delay, True)]["lagged"]
        print(f"T = {delay:.0f} s: lag-removed RMS / the {delays[0]:.0f} s case: without predictor "
              f"{without / base:.2f}, with predictor {with_ / base:.2f}")
    for delay in delays[1:]:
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
