"""``fts-client resonance``: the RMS's resonance test and shaper calibration (issue 15 item 5).

Over a grid of shoulder pitch x elbow pitch (shoulder yaw 0, wrist straight: the seed's Fig. 5, SS-05) it
finds the first mode twice, by linearisation (``server/sim/resonance.py``) and measured, from the tip
accelerometer's free decay after a rate pulse through the servos (``server/sim/excitation.py``), prints both side
by side with their difference, and optionally writes the mode table the AUTO shaper reads and draws PNG plots.
It runs the stand models in this process: no workstation, no bus.

Everything a user can get wrong (a payload, an empty or repeated grid, an angle outside the joint's limits, an
unwritable path) is reported as one line naming the option, with exit code 2, before anything is computed.
Heavy imports (MuJoCo, scipy, matplotlib) wait until the command runs, so ``fts-client`` itself stays light.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from server.protocol.cli import Subcommand

if TYPE_CHECKING:
    import mujoco
    import numpy as np

    from server.sim.excitation import MeasuredMode
    from server.sim.resonance import Mode, ModeTable, Payload

PAYLOADS = ("none", "fts")
METHODS = ("measured", "linear")
SHAPERS = ("zv", "zvd", "ei", "digital")
QUICK_SHOULDER_DEG = (40.0, 100.0)
QUICK_ELBOW_DEG = (-120.0, -40.0)
"""``--quick``: 2 x 2, the smallest grid a mode table can be (and a few seconds per payload)."""
THEORY_ERRORS = tuple(e / 40.0 for e in range(-12, 13))
"""Design-frequency errors of the theoretical residual curves: -30 % to +30 % in steps of 2.5 %."""
SIM_ERRORS = (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3)
"""The errors ``--sim-residual`` measures in the sim (each a velocity step per shaper)."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--payload", choices=(*PAYLOADS, "both"), default="both",
                        help="the arm alone on its stand, with the FTS on its end effector, or both (default)")
    parser.add_argument("--shoulder-pitch", type=float, nargs="+", metavar="DEG", default=None,
                        help="shoulder pitches of the grid in degrees (default the committed table's: "
                             "10 40 70 100 130)")
    parser.add_argument("--elbow-pitch", type=float, nargs="+", metavar="DEG", default=None,
                        help="elbow pitches of the grid in degrees (default the committed table's: "
                             "-150 -120 -90 -60 -40 -20)")
    parser.add_argument("--quick", action="store_true",
                        help=f"a 2 x 2 grid (shoulder {' '.join(f'{v:g}' for v in QUICK_SHOULDER_DEG)}, elbow "
                             f"{' '.join(f'{v:g}' for v in QUICK_ELBOW_DEG)} deg) unless the grid is given")
    parser.add_argument("--method", choices=METHODS, default="measured",
                        help="which table --write writes and the plots lead with (both are always printed)")
    parser.add_argument("--write", nargs="?", const="", default=None, metavar="FILE",
                        help="write the mode table (robots/spar_srms/first_modes.json unless FILE is given; the "
                             "payloads not run are kept from the file)")
    parser.add_argument("--plots", metavar="DIR", default=None,
                        help="draw PNGs into DIR: first_mode_<payload>.png, residual_<payload>.png")
    parser.add_argument("--at", type=float, nargs=2, metavar=("SHOULDER", "ELBOW"), default=None,
                        help="the configuration of the residual plot (default the grid's middle point)")
    parser.add_argument("--sim-residual", action="store_true",
                        help="also measure the residual of a shaped velocity step in the sim at --at, for the plot")
    parser.add_argument("--step-rate", type=float, default=None, metavar="RAD_S",
                        help="the step's rate for --sim-residual (default the shoulder pitch's rate limit, loaded "
                             "with the FTS)")


def _fail(message: str) -> int:
    print(f"fts-client resonance: {message}", file=sys.stderr)
    return 2


def _grid(option: str, values: Sequence[float], limits: tuple[float, float]) -> tuple[list[float], str | None]:
    """The grid's angles ascending, or the error naming ``option``."""
    lo, hi = limits
    if not all(math.isfinite(v) for v in values):
        return list(values), f"{option}: every angle must be a finite number of degrees"
    out = sorted(values)
    repeated = sorted({v for v in out if out.count(v) > 1})
    if repeated:
        return out, f"{option}: {', '.join(f'{v:g}' for v in repeated)} given twice"
    if len(out) < 2:
        return out, f"{option}: a mode table needs at least 2 angles, got {len(out)}"
    outside = [v for v in out if not lo <= v <= hi]
    if outside:
        return out, (f"{option}: {', '.join(f'{v:g}' for v in outside)} deg outside the joint's limits "
                     f"({lo:.1f} to {hi:.1f} deg)")
    return out, None


def _limits_deg(joints: Sequence[str]) -> list[tuple[float, float]]:
    import robots

    model = robots.load_model("spar_srms")
    return [(math.degrees(float(model.jnt_range[model.joint(j).id][0])),
             math.degrees(float(model.jnt_range[model.joint(j).id][1]))) for j in joints]


def start(args: argparse.Namespace) -> int:
    """Checks the command line, then runs the whole test here (it needs no bus)."""
    from server.sim import resonance

    payloads: list[Payload] = ["none", "fts"] if args.payload == "both" else [args.payload]
    shoulder = args.shoulder_pitch or (list(QUICK_SHOULDER_DEG) if args.quick else list(resonance.TABLE_SHOULDER_DEG))
    elbow = args.elbow_pitch or (list(QUICK_ELBOW_DEG) if args.quick else list(resonance.TABLE_ELBOW_DEG))
    sp_limits, ep_limits = _limits_deg(("rms_shoulder_pitch", "rms_elbow_pitch"))
    shoulder, error = _grid("--shoulder-pitch", shoulder, sp_limits)
    if error:
        return _fail(error)
    elbow, error = _grid("--elbow-pitch", elbow, ep_limits)
    if error:
        return _fail(error)
    at = (float(args.at[0]), float(args.at[1])) if args.at else (shoulder[len(shoulder) // 2], elbow[len(elbow) // 2])
    for option, value, (lo, hi) in (("--at shoulder", at[0], sp_limits), ("--at elbow", at[1], ep_limits)):
        if not (math.isfinite(value) and lo <= value <= hi):
            return _fail(f"{option} {value:g} deg: outside the joint's limits ({lo:.1f} to {hi:.1f} deg)")
    if args.sim_residual and args.plots is None:
        return _fail("--sim-residual draws into the residual plot: give --plots DIR too")
    if args.step_rate is not None and not (math.isfinite(args.step_rate) and 0 < args.step_rate <= 1.0):
        return _fail(f"--step-rate {args.step_rate:g}: must be a rate in rad/s above 0 and at most 1")
    write = None
    if args.write is not None:
        write = Path(args.write) if args.write else resonance_table_path()
        if not write.parent.is_dir():
            return _fail(f"--write {write}: no such directory {write.parent}")
        if write.exists():
            try:
                _read_tables(write)
            except ValueError as exc:
                return _fail(f"--write {write}: the file there is not a mode table ({exc}); not overwritten")
    plots = None
    if args.plots is not None:
        plots = Path(args.plots)
        try:
            plots.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return _fail(f"--plots {plots}: {exc.strerror or exc}")
    return _run(payloads, shoulder, elbow, args.method, write, plots, at, args.sim_residual, args.step_rate)


def resonance_table_path() -> Path:
    """Where the AUTO shaper reads its mode tables (``server.sim.resonance.TABLE_FILE``)."""
    import robots
    from server.sim import resonance

    return robots.robot_dir("spar_srms") / resonance.TABLE_FILE


def _read_tables(path: Path) -> dict[str, ModeTable]:
    from server.sim.resonance import ModeTable

    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(raw, dict):
            raise ValueError("not a JSON object of tables by payload")
        return {str(p): ModeTable.from_dict(t) for p, t in raw.items()}
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(str(exc)) from None


def write_tables(path: Path, tables: dict[str, ModeTable]) -> None:
    """Writes ``tables`` in ``server.sim.resonance.write_tables``'s format, keeping the file's other payloads (the
    AUTO shaper needs both)."""
    merged = _read_tables(path) if path.exists() else {}
    merged.update(tables)
    ordered = {p: merged[p] for p in (*PAYLOADS, *sorted(set(merged) - set(PAYLOADS))) if p in merged}
    text = json.dumps({p: t.to_dict() for p, t in ordered.items()}, indent=1) + "\n"
    path.write_text(text, encoding="utf-8")


def _run(payloads: list[Payload], shoulder: list[float], elbow: list[float], method: str, write: Path | None,
         plots: Path | None, at: tuple[float, float], sim_residual: bool, step_rate: float | None) -> int:
    import mujoco
    import numpy as np

    from server.sim import excitation, resonance

    sp, ep = np.radians(shoulder), np.radians(elbow)
    tables: dict[str, ModeTable] = {}
    began = time.perf_counter()
    print(f"first mode over shoulder pitch {', '.join(f'{v:g}' for v in shoulder)} x elbow pitch "
          f"{', '.join(f'{v:g}' for v in elbow)} deg (shoulder yaw 0, wrist straight); linearised (servos holding) "
          f"and measured (tip accelerometer, free decay after a {excitation.PULSE_S:g} s pulse of "
          f"{excitation.PULSE_RATE:g} rad/s on {' and '.join(excitation.EXCITE_JOINTS)}, the lower mode)", flush=True)
    for payload in payloads:
        t0 = time.perf_counter()
        model = resonance.payload_model(payload)
        linear = resonance.mode_table(sp, ep, payload, model=model)
        print(f"\npayload {payload}")
        print(f"{'shoulder':>8} {'elbow':>7} {'linear Hz':>9} {'zeta':>6} {'measured Hz':>11} {'zeta':>6} "
              f"{'diff Hz':>8} {'diff %':>7} {'zeta diff %':>11}  pulsed", flush=True)

        def row(i: int, k: int, found: MeasuredMode | None, linear: ModeTable = linear) -> None:
            lf, lz = float(linear.freq_hz[i, k]), float(linear.zeta[i, k])
            if found is None:
                print(f"{shoulder[i]:8.1f} {elbow[k]:7.1f} {lf:9.4f} {lz:6.3f}  no mode measured", flush=True)
                return
            print(f"{shoulder[i]:8.1f} {elbow[k]:7.1f} {lf:9.4f} {lz:6.3f} {found.freq_hz:11.4f} {found.zeta:6.3f} "
                  f"{found.freq_hz - lf:+8.4f} {100 * (found.freq_hz / lf - 1):+7.2f} "
                  f"{100 * (found.zeta / lz - 1):+11.1f}  {found.joint}", flush=True)

        measured = excitation.measured_table(sp, ep, payload, model=model, progress=row)
        diff = 100 * np.abs(measured.freq_hz / linear.freq_hz - 1)
        print(f"{payload}: measured {np.nanmin(measured.freq_hz):.3f}-{np.nanmax(measured.freq_hz):.3f} Hz "
              f"(spread {measured.spread:.2f}x), linearised {np.nanmin(linear.freq_hz):.3f}-"
              f"{np.nanmax(linear.freq_hz):.3f} Hz (spread {linear.spread:.2f}x); largest frequency difference "
              f"{np.nanmax(diff):.2f} %; {time.perf_counter() - t0:.1f} s", flush=True)
        chosen = measured if method == "measured" else linear
        tables[payload] = chosen
        if plots is not None:
            path = plots / f"first_mode_{payload}.png"
            plot_first_mode(path, measured, linear, method)
            print(f"wrote {path}")
            q = (0.0, math.radians(at[0]), math.radians(at[1]), 0.0, 0.0, 0.0)
            if method == "measured":
                found = excitation.measure_first_mode(model, q)
                mode = resonance.Mode(found.freq_hz, found.zeta)
            else:
                modes = resonance.first_modes(model, mujoco.MjData(model), q, n=1)
                if not modes:
                    print(f"no linearised RMS mode at shoulder {at[0]:g} / elbow {at[1]:g} deg: no residual plot")
                    continue
                mode = modes[0]
            rate = step_rate if step_rate is not None else excitation.max_rate(loaded=payload != "none")
            sim = sim_residuals(model, q, mode, rate) if sim_residual else None
            path = plots / f"residual_{payload}.png"
            plot_residuals(path, payload, at, mode, method, sim, rate)
            print(f"wrote {path}")
    if write is not None:
        write_tables(write, tables)
        print(f"\nwrote the {method} table{'s' if len(tables) > 1 else ''} ({', '.join(tables)}) to {write}")
    print(f"\ntotal {time.perf_counter() - began:.1f} s")
    return 0


def sim_residuals(model: mujoco.MjModel, q: Sequence[float], mode: Mode, rate: float) -> dict[str, list[float]]:
    """The first mode's residual after a velocity step (``rate`` for 3 s, SS-08) through each shaper designed for
    ``mode`` x (1 + error), for each of :data:`SIM_ERRORS`, as a fraction of the unshaped step's
    (``excitation.step_residuals``)."""
    from server.sim import excitation, shaping

    designs = [shaping.design(name, mode.freq_hz * (1 + e), mode.zeta, excitation.PERIOD_S)
               for name in SHAPERS for e in SIM_ERRORS]
    values = excitation.step_residuals(model, q, [None, *designs], mode=mode, rate=rate)
    plain = max(values[0], 1e-12)
    out = {}
    for n, name in enumerate(SHAPERS):
        chunk = values[1 + n * len(SIM_ERRORS) : 1 + (n + 1) * len(SIM_ERRORS)]
        out[name] = [v / plain for v in chunk]
    return out


def theory_residuals(mode: Mode, errors: Sequence[float] = THEORY_ERRORS) -> dict[str, np.ndarray]:
    """``Shaper.residual`` at the mode of each shaper designed for ``mode`` x (1 + error): what a design-frequency
    error leaves, by the seed's Eq. 1 (SS-02)."""
    import numpy as np

    from server.sim import excitation, shaping

    f, z = mode.freq_hz, mode.zeta
    return {name: np.array([float(shaping.design(name, f * (1 + e), z, excitation.PERIOD_S).residual(f))
                            for e in errors]) for name in SHAPERS}


def plot_first_mode(path: Path, measured: ModeTable, linear: ModeTable, method: str) -> None:
    """The seed's Fig. 5 for one payload: the first-mode frequency over shoulder pitch x elbow pitch as a filled
    contour (of ``method``'s table), and as curves over elbow pitch, one per shoulder pitch, measured against
    linearised."""
    import numpy as np
    from matplotlib.figure import Figure

    lead = measured if method == "measured" else linear
    sp, ep = np.degrees(lead.shoulder_pitch), np.degrees(lead.elbow_pitch)
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    left, right = fig.subplots(1, 2)
    filled = left.contourf(ep, sp, lead.freq_hz, levels=12, cmap="viridis")
    left.contour(ep, sp, lead.freq_hz, levels=filled.levels, colors="k", linewidths=0.4)
    e, s = np.meshgrid(ep, sp)
    left.plot(e.ravel(), s.ravel(), "k.", markersize=3)
    fig.colorbar(filled, ax=left, label="first mode (Hz)")
    left.set_xlabel("elbow pitch (deg)")
    left.set_ylabel("shoulder pitch (deg)")
    left.set_title(f"{method} first mode, payload {lead.payload}")
    colours = [f"C{i % 10}" for i in range(len(sp))]
    for i, pitch in enumerate(sp):
        right.plot(ep, measured.freq_hz[i], "o-", color=colours[i], label=f"measured, shoulder {pitch:g}")
        right.plot(ep, linear.freq_hz[i], "x--", color=colours[i], alpha=0.7, label=f"linearised, shoulder {pitch:g}")
    right.set_xlabel("elbow pitch (deg)")
    right.set_ylabel("first mode (Hz)")
    right.set_title("per shoulder pitch (linearised dashed)")
    right.grid(True, alpha=0.3)
    right.legend(fontsize="x-small", ncols=2)
    fig.suptitle(f"RMS first mode over the workspace (seed SS-05, Fig. 5), shoulder yaw "
                 f"{math.degrees(lead.shoulder_yaw):g} deg, spread {lead.spread:.2f}x")
    fig.savefig(path, dpi=100)


def plot_residuals(path: Path, payload: str, at: tuple[float, float], mode: Mode, method: str,
                   sim: dict[str, list[float]] | None = None, rate: float | None = None) -> None:
    """Residual vibration against design-frequency error, -30 % to +30 %, for each shaper: theory
    (:func:`theory_residuals`) as lines, the sim's measured velocity steps (:func:`sim_residuals`) as markers."""
    import numpy as np
    from matplotlib.figure import Figure

    errors = 100 * np.array(THEORY_ERRORS)
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    for n, (name, values) in enumerate(theory_residuals(mode).items()):
        ax.plot(errors, 100 * values, "-", color=f"C{n}", label=f"{name} (theory)")
        if sim is not None:
            ax.plot(100 * np.array(SIM_ERRORS), 100 * np.array(sim[name]), "o", color=f"C{n}",
                    label=f"{name} (sim)")
    ax.axhline(5.0, color="grey", linestyle=":", linewidth=1, label="5 % (settled, SS-02)")
    ax.set_xlabel("design-frequency error (%): shaper designed for mode x (1 + error)")
    ax.set_ylabel("residual vibration (% of unshaped)")
    ax.set_xlim(errors[0], errors[-1])
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    title = (f"payload {payload}, shoulder {at[0]:g} / elbow {at[1]:g} deg: {method} mode {mode.freq_hz:.3f} Hz, "
             f"zeta {mode.zeta:.3f}")
    if sim is not None and rate is not None:
        title += f"\nsim: the mode's amplitude after a {rate:g} rad/s shoulder-pitch step of 3 s, of unshaped"
    ax.set_title(title, fontsize="medium")
    fig.savefig(path, dpi=100)


RESONANCE = Subcommand("resonance", "the RMS's resonance test: first modes over a grid, linearised and measured; "
                       "--write the AUTO shaper's mode table, --plots PNGs (runs here, needs no workstation)",
                       configure, start)
