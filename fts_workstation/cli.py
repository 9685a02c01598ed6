"""``fts-workstation``: the embedded default (the robot side and one station in one process), or one role:
``sim`` (the robot side only) or ``station`` (a workstation only); ``certs`` makes TLS certificates
(:mod:`fts_workstation.certs`)."""

from __future__ import annotations

import argparse
import gc
import logging
import signal
import sys
import threading
from pathlib import Path

from server.bridge.authority import AuthorityConfig
from server.bridge.video import VideoSettings, parse_size
from server.link import LinkParams
from server.protocol.keys import DEFAULT_PREFIX

ROLES = ("embedded", "sim", "station", "certs", "replay")
LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"

_log = logging.getLogger(__name__)


def build_parser(role: str) -> argparse.ArgumentParser:
    """The options of one role (``embedded``, ``sim`` or ``station``)."""
    if role == "sim":
        return build_sim_parser()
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
        add_authority_arguments(parser)
        add_link_arguments(parser)
        add_zenoh_arguments(parser, default_listen=(DEFAULT_ENDPOINT,))
    return parser


def build_sim_parser() -> argparse.ArgumentParser:
    from server.protocol.zenoh_bus import DEFAULT_ENDPOINT, add_zenoh_arguments

    parser = argparse.ArgumentParser(prog="fts-workstation sim", description="Run the robot side only.")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="key prefix (default %(default)s)")
    parser.add_argument("--state-rate", type=float, default=60.0, help="telemetry rate in Hz")
    defaults = VideoSettings()
    parser.add_argument("--video-rate", type=float, default=defaults.rate_hz,
                        help="frames per second per routed camera; 0 turns video off (default %(default)s)")
    parser.add_argument("--video-size", default=f"{defaults.width}x{defaults.height}", metavar="WxH",
                        help="video image size (default %(default)s)")
    parser.add_argument("--video-quality", type=int, default=defaults.jpeg_quality,
                        help="JPEG quality 1-95 (default %(default)s)")
    add_authority_arguments(parser)
    add_link_arguments(parser)
    add_zenoh_arguments(parser, default_listen=(DEFAULT_ENDPOINT,))
    return parser


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("space-ground link (fts/cmd/link changes it at run time)")
    group.add_argument("--delay", type=float, default=None, metavar="S", help="one-way delay each way, s (0..10)")
    group.add_argument("--delay-up", type=float, default=None, metavar="S", help="uplink delay, s (overrides --delay)")
    group.add_argument("--delay-down", type=float, default=None, metavar="S",
                       help="downlink delay, s (overrides --delay)")
    group.add_argument("--jitter", type=float, default=0.0, metavar="S", help="added uniform 0..S per message")
    group.add_argument("--loss", type=float, default=0.0, metavar="P", help="message loss probability [0, 1)")
    group.add_argument("--video-bps", type=float, default=0.0, metavar="BPS", help="video bandwidth cap (0: none)")


def link_from_args(args: argparse.Namespace) -> LinkParams:
    """Raises LinkError for out-of-range values."""
    both = args.delay or 0.0
    up = args.delay_up if args.delay_up is not None else both
    down = args.delay_down if args.delay_down is not None else both
    return LinkParams(up, down, args.jitter, args.loss, args.video_bps).validated()


def add_authority_arguments(parser: argparse.ArgumentParser) -> None:
    d = AuthorityConfig()
    group = parser.add_argument_group("command authority")
    group.add_argument("--require-authority", action="store_true",
                       help="refuse every command (but estop) while no station holds authority")
    group.add_argument("--takeover-timeout", type=float, default=d.takeover_timeout_s, metavar="S",
                       help="an unanswered takeover succeeds after S seconds (default %(default)s)")
    group.add_argument("--holder-timeout", type=float, default=d.holder_timeout_s, metavar="S",
                       help="a holder silent for S seconds loses authority and the arms hold (default %(default)s)")


def authority_from_args(args: argparse.Namespace) -> AuthorityConfig:
    return AuthorityConfig(takeover_timeout_s=args.takeover_timeout, holder_timeout_s=args.holder_timeout,
                           required=args.require_authority)


def freeze_heap() -> None:
    """Moves everything built at start-up (viser, the scene, the models, mujoco and mink) out of the collected
    generations: it lives as long as the process, and left there every full collection walks it, about 80 ms
    with every thread stopped, bus callbacks included (the p99 of state delivery in bench/fanout.py's stations
    phase: 60.9 ms, 4.0 ms frozen). Only the composition root does this: it is a whole-process decision, and a
    test process that builds many stations must keep collecting them."""
    gc.freeze()


def check_web_host(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exits through ``parser.error`` if the station's web page would be served beyond loopback without
    ``--insecure``: viser has no authentication, and the page commands the robot."""
    from server.protocol.zenoh_bus import is_loopback_host

    if is_loopback_host(args.host):
        return
    if args.insecure:
        _log.warning("serving the web page on %s without authentication (--insecure): anyone who reaches it can "
                     "command the robot", args.host)
        return
    parser.error(f"refusing to serve the web page on --host {args.host}: not a loopback address, and the page "
                 "(viser) has no authentication, so anyone who reaches it could command the robot. Serve it on "
                 "127.0.0.1 and reach it through an SSH tunnel (ssh -L 8080:127.0.0.1:8080 HOST; docs/deploy.md), "
                 "or pass --insecure to serve it anyway.")


def wait_for_signal() -> None:
    """Blocks until SIGINT or SIGTERM."""
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    done.wait()


def sim_main(argv: list[str]) -> int:
    """``fts-workstation sim``: the robot side only, with its procedure service."""
    from fts_workstation.robot import build_robot_side
    from server.app import RobotSideSettings
    from server.protocol.zenoh_bus import ZenohBus, settings_from_args

    parser = build_sim_parser()
    args = parser.parse_args(argv)
    try:
        width, height = parse_size(args.video_size)
        video = VideoSettings(rate_hz=args.video_rate, width=width, height=height, jpeg_quality=args.video_quality)
        link = link_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    logging.basicConfig(level=logging.INFO, format=LOG_FORMAT)
    bus = ZenohBus(settings_from_args(args))  # exits with the reason first if it would listen insecurely
    side = build_robot_side(bus, RobotSideSettings(state_rate_hz=args.state_rate, prefix=args.prefix, video=video,
                                                   authority=authority_from_args(args), link=link)).start()
    freeze_heap()
    _log.info("robot side running; zenoh listen=%s connect=%s", bus.settings.listen, bus.settings.connect)
    try:
        wait_for_signal()
    finally:
        side.stop()
        bus.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    role = argv.pop(0) if argv and argv[0] in ROLES else "embedded"
    if role == "sim":
        return sim_main(argv)
    if role == "certs":
        from fts_workstation.certs import main as certs_main

        return certs_main(argv)
    if role == "replay":
        from fts_workstation.replay import main as replay_main

        return replay_main(argv, wait=wait_for_signal, freeze=freeze_heap, log_format=LOG_FORMAT)

    parser = build_parser(role)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=LOG_FORMAT)
    check_web_host(parser, args)
    from server.protocol.zenoh_bus import ZenohBus, settings_from_args
    from workstation_ui.app import Station, StationSettings

    settings = settings_from_args(args)  # before the slow imports' work: a refusal comes at once
    bus = ZenohBus(settings)
    side = None
    if role == "embedded":
        from fts_workstation.robot import build_robot_side
        from server.app import RobotSideSettings

        # One Zenoh session serves both: Zenoh delivers a session's own puts and queries locally, so
        # the station talks to the robot side through exactly the contract a remote client uses.
        side = build_robot_side(bus, RobotSideSettings(prefix=args.prefix, authority=authority_from_args(args),
                                                       link=link_from_args(args))).start()
    station = Station(bus, StationSettings(args.station_id, args.host, args.port, prefix=args.prefix,
                                           log_dir=args.log_dir)).start()
    freeze_heap()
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
