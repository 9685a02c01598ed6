"""``fts-workstation``: the embedded default (sim + one station), or one role (``sim``, ``station``)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from server.protocol.keys import DEFAULT_PREFIX


def build_parser(role: str) -> argparse.ArgumentParser:
    from server.protocol.zenoh_bus import DEFAULT_ENDPOINT, add_zenoh_arguments

    parser = argparse.ArgumentParser(
        prog=f"fts-workstation{'' if role == 'embedded' else ' ' + role}",
        description="FTS Orbiter Workstation. Roles: (default) sim + station in one process; "
        "`sim` robot side only; `station` a workstation only.",
    )
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="bus key prefix (default %(default)s)")
    parser.add_argument("--station-id", default="afd", help="this station's id (default %(default)s)")
    parser.add_argument("--host", default="127.0.0.1", help="web address to bind (default %(default)s)")
    parser.add_argument("--port", type=int, default=8080, help="web port (default %(default)s)")
    parser.add_argument("--log-dir", type=Path, default=None, metavar="DIR",
                        help="store every command the robot side handles (fts/log/cmd, any station) in "
                             "DIR/cmdlog-<station>-<time>.jsonl (default: not stored)")
    if role == "station":
        add_zenoh_arguments(parser, default_connect=(DEFAULT_ENDPOINT,))
    else:
        from server.app import add_authority_arguments, add_link_arguments

        add_authority_arguments(parser)
        add_link_arguments(parser)
        add_zenoh_arguments(parser, default_listen=(DEFAULT_ENDPOINT,))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    role = argv.pop(0) if argv and argv[0] in ("sim", "station", "embedded") else "embedded"
    if role == "sim":
        from server.app import main as sim_main

        return sim_main(argv)

    args = build_parser(role).parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from server.app import wait_for_signal
    from server.protocol.zenoh_bus import ZenohBus, settings_from_args
    from workstation_ui.app import Station, StationSettings

    bus = ZenohBus(settings_from_args(args))
    side = None
    if role == "embedded":
        from server.app import RobotSide, RobotSideSettings, authority_from_args, link_from_args

        # One Zenoh session serves both: Zenoh delivers a session's own puts and queries locally, so
        # the station talks to the robot side through exactly the contract a remote client uses.
        side = RobotSide(bus, RobotSideSettings(prefix=args.prefix, authority=authority_from_args(args),
                                                link=link_from_args(args))).start()
    station = Station(bus, StationSettings(args.station_id, args.host, args.port, prefix=args.prefix,
                                           log_dir=args.log_dir)).start()
    print(f"FTS workstation '{args.station_id}' at {station.url}  (zenoh: listen {list(bus.settings.listen)} "
          f"connect {list(bus.settings.connect)})", flush=True)
    if station.command_file is not None:
        print(f"command log: {station.command_file.path}", flush=True)
    try:
        wait_for_signal()
    finally:
        station.stop()
        if side is not None:
            side.stop()
        bus.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
