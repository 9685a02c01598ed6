"""Print joint angles as they arrive: ``python examples/watch_joints.py --count 10 --joints rms_``."""

from __future__ import annotations

import math

from _args import parser

from server.protocol.client import Client


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--count", type=int, default=10, help="states to print")
    p.add_argument("--joints", default="rms_", help="print joints whose name starts with this")
    args = p.parse_args()
    with Client(connect=[args.connect]) as fts:
        seq = None
        for _ in range(args.count):
            state = fts.wait_for_state(newer_than=seq)
            seq = state.seq
            angles = "  ".join(f"{name.removeprefix(args.joints)}={math.degrees(j.q):7.2f}"
                               for name, j in state.joints.items() if name.startswith(args.joints))
            print(f"seq {state.seq:6d}  t={state.sim_time:8.3f} s  {angles}", flush=True)


if __name__ == "__main__":
    main()
