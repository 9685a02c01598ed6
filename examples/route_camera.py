"""Ask for a camera's video and save one frame: ``python examples/route_camera.py --camera bay_aft_port
--out frame.jpg``. Optionally pans the camera first (``--pan 20``)."""

from __future__ import annotations

import threading

from _args import parser

from server.protocol.client import Client


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--camera", default="bay_aft_port")
    p.add_argument("--pan", type=float, default=None, help="pan to this many degrees first (PTZ cameras)")
    p.add_argument("--out", default="frame.jpg")
    p.add_argument("--timeout", type=float, default=20.0)
    args = p.parse_args()
    got = threading.Event()
    frame: dict[str, object] = {}
    with Client(connect=[args.connect], station=args.station, timeout=5.0) as fts:
        if args.pan is not None:
            fts.cmd("camera_ptz", camera=args.camera, pan=args.pan)

        def on_frame(meta, jpeg: bytes) -> None:  # noqa: ANN001
            if not got.is_set():
                frame.update(meta=meta, jpeg=jpeg)
                got.set()

        fts.on_video(args.camera, on_frame)
        reply = fts.request_video(args.camera, ttl_s=10.0)
        if not got.wait(args.timeout):
            raise SystemExit(f"no frame of {args.camera} within {args.timeout} s (video at {reply['rate_hz']} Hz)")
    meta = frame["meta"]
    with open(args.out, "wb") as f:
        f.write(frame["jpeg"])  # type: ignore[arg-type]
    print(f"saved {args.camera} frame {meta.seq} ({meta.width}x{meta.height}, sim t={meta.sim_time:.2f} s) "
          f"to {args.out}")


if __name__ == "__main__":
    main()
