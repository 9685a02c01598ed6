"""Record one joint while it moves and plot it to a PNG:
``python examples/plot_joint.py --joint fts_head_pan --seconds 4 --out pan.png``.

Commands the joint 20 deg away and back, records ``q`` from ``fts/state`` and draws angle against time
with Pillow (no plotting library needed).
"""

from __future__ import annotations

import math
import threading
import time

from _args import parser
from PIL import Image, ImageDraw

from server.protocol.client import Client


def plot(samples: list[tuple[float, float]], path: str, title: str) -> None:
    w, h, pad = 640, 360, 40
    img = Image.new("RGB", (w, h), "white")
    draw = ImageDraw.Draw(img)
    t0, t1 = samples[0][0], samples[-1][0]
    qs = [math.degrees(q) for _, q in samples]
    lo, hi = min(qs) - 1.0, max(qs) + 1.0
    pts = [(pad + (t - t0) / max(t1 - t0, 1e-9) * (w - 2 * pad), h - pad - (q - lo) / (hi - lo) * (h - 2 * pad))
           for (t, _), q in zip(samples, qs, strict=True)]
    draw.rectangle((pad, pad, w - pad, h - pad), outline="black")
    draw.line(pts, fill="navy", width=2)
    draw.text((pad, 10), f"{title}: {lo:.1f}..{hi:.1f} deg over {t1 - t0:.1f} s", fill="black")
    img.save(path)


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--joint", default="fts_head_pan")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--out", default="joint.png")
    args = p.parse_args()
    samples: list[tuple[float, float]] = []
    lock = threading.Lock()
    with Client(connect=[args.connect], station=args.station) as fts:
        def on_state(state) -> None:  # noqa: ANN001
            with lock:
                samples.append((state.sim_time, state.joints[args.joint].q))

        start = fts.wait_for_state().joints[args.joint].q
        fts.on_state(on_state)
        fts.cmd("joint_target", joint=args.joint, q=start + math.radians(20))
        time.sleep(args.seconds / 2)
        fts.cmd("joint_target", joint=args.joint, q=start)
        time.sleep(args.seconds / 2)
    with lock:
        plot(samples, args.out, args.joint)
    print(f"{len(samples)} samples of {args.joint} plotted to {args.out}")


if __name__ == "__main__":
    main()
