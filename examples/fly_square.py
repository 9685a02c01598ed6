"""Fly the left FTS tool around a square with the Cartesian rate controller, closing the loop on
``fts/state`` poses: ``python examples/fly_square.py --side 0.1 --speed 0.05``.

The square lies in the FTS body's y-z plane (left and up), starting and ending where the tool is. The THC
deflection points at the next corner, scaled to ``--speed`` and eased near it, like a steady operator.
"""

from __future__ import annotations

import time

import numpy as np
from _args import parser

from server.protocol import messages as m
from server.protocol.client import Client
from server.protocol.poses import pose_rp


def tool_in_body(state: m.State) -> np.ndarray:
    """The left tool's position in the FTS body frame (the frame the rates are commanded in)."""
    r_body, p_body = pose_rp(state.poses["fts_body"])
    return r_body.T @ (pose_rp(state.poses["fts_left_tool"])[1] - p_body)


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--side", type=float, default=0.1, help="square side, m")
    p.add_argument("--speed", type=float, default=0.05, help="tool speed, m/s")
    p.add_argument("--tolerance", type=float, default=0.004, help="corner reached within this, m")
    args = p.parse_args()
    with Client(connect=[args.connect], station=args.station, timeout=5.0) as fts:
        full_scale = fts.info().cartesian["fts_left"].max_linear
        fts.cmd("mode", arm="fts_left", mode="cartesian")
        fts.cmd("hand_controller", arm="fts_left", frame="body", scale="coarse")
        start = tool_in_body(fts.wait_for_state())
        corners = [start + np.array([0.0, dy, dz]) * args.side for dy, dz in ((1, 0), (1, 1), (0, 1), (0, 0))]
        errors = []
        for corner in corners:
            deadline = time.monotonic() + 4 * args.side / args.speed + 10.0
            while True:
                error = corner - tool_in_body(fts.wait_for_state())
                dist = float(np.linalg.norm(error))
                if dist < args.tolerance or time.monotonic() > deadline:
                    break
                speed = min(args.speed, 2.0 * dist)  # ease in over the last few cm
                fts.send_input("thc", m.TranslationInput(v=tuple(error / dist * speed / full_scale)))
                fts.send_input("rhc", m.RotationInput(w=(0.0, 0.0, 0.0)))
                time.sleep(0.02)
            errors.append(dist)
            print(f"corner {len(errors)}: reached within {dist * 1000:.1f} mm", flush=True)
        for _ in range(10):  # release: zero deflection, then hold
            fts.send_input("thc", m.TranslationInput(v=(0.0, 0.0, 0.0)))
            time.sleep(0.02)
        fts.cmd("mode", arm="fts_left", mode="hold")
        closing = float(np.linalg.norm(tool_in_body(fts.wait_for_state()) - start))
        print(f"square closed within {closing * 1000:.1f} mm of the start")
        raise SystemExit(0 if max(errors) < args.tolerance * 1.5 else 1)


if __name__ == "__main__":
    main()
