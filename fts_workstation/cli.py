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
from typing import TYPE_CHECKING

from server.bridge.authority import AuthorityConfig
from server.bridge.video import VideoSettings, parse_size
from server.link import LinkParams
from server.protocol.keys import DEFAULT_PREFIX

ROLES = ("embedded", "sim", "station", "certs", "replay")
LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"

if TYPE_CHECKING:
    from recording.recorder import Recorder, RecordSettings
    from server.protocol.bus import Bus

_log = logging.getLogger(__name__)

FOXGLOVE_PORT = 8765
"""``--foxglove`` without a port: the Foxglove app's default WebSocket port."""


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
    parser.add_argument("--experiment-dir", type=Path, default=Path("experiment-sessions"), metavar="DIR",
                        help="where the EXPERIMENT page writes its sessions, a folder each, made on the first "
                             "(default: %(default)s in the working directory)")
    add_recording_arguments(parser)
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
    add_recording_arguments(parser)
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


def add_recording_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("recording and live Foxglove (docs/recording.md)")
    group.add_argument("--record", type=Path, default=None, metavar="DIR",
                       help="record every bus message to MCAP files in DIR (default: not recorded)")
    group.add_argument("--record-max-mb", type=float, default=512.0, metavar="N",
                       help="start a new file after N MiB (default %(default)s; 0: no limit)")
    group.add_argument("--record-max-minutes", type=float, default=10.0, metavar="M",
                       help="start a new file after M minutes (default %(default)s; 0: no limit)")
    group.add_argument("--record-no-video", action="store_true", help="leave the camera frames out of the files")
    group.add_argument("--foxglove", type=int, nargs="?", const=FOXGLOVE_PORT, default=None, metavar="PORT",
                       help=f"serve the same channels live to Foxglove on ws://127.0.0.1:PORT "
                            f"(default port {FOXGLOVE_PORT}; loopback only)")


def record_settings_from_args(args: argparse.Namespace, stem: str) -> RecordSettings | None:
    """The ``--record`` settings, None without ``--record``.

    Raises:
        ValueError: For a size or age out of range, naming the option.
    """
    if args.record is None:
        return None
    from recording.recorder import MIB, RecordSettings

    mb, minutes = args.record_max_mb, args.record_max_minutes
    if not (mb == 0 or 0.0625 <= mb):
        raise ValueError(f"--record-max-mb {mb:g}: at least 0.0625 (64 KiB), or 0 for no limit")
    if not (minutes == 0 or 1 / 60 <= minutes):
        raise ValueError(f"--record-max-minutes {minutes:g}: at least 1/60 (one second), or 0 for no limit")
    return RecordSettings(directory=args.record, stem=stem, max_bytes=int(mb * MIB) if mb else None,
                          max_seconds=minutes * 60.0 if minutes else None, video=not args.record_no_video)


def check_recording_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exits through ``parser.error`` for a recording option out of range, before anything starts."""
    try:
        record_settings_from_args(args, "fts")
    except ValueError as exc:
        parser.error(str(exc))
    if args.foxglove is not None and not 0 <= args.foxglove <= 65535:
        parser.error(f"--foxglove {args.foxglove}: a TCP port, 0..65535 (0: any free port)")


def start_recorder(bus: Bus, args: argparse.Namespace, stem: str) -> Recorder | None:
    """The ``--record``/``--foxglove`` recorder on ``bus``, started, or None if neither was asked for or it
    could not start: a recording that cannot be written is reported (one line, stderr and the log) and the
    workstation carries on without it."""
    record = record_settings_from_args(args, stem)
    if record is None and args.foxglove is None:
        return None
    from recording.recorder import Recorder, RecorderError
    from server.protocol.keys import Keys

    try:
        recorder = Recorder(bus, Keys(args.prefix), record=record, foxglove_port=args.foxglove).start()
    except RecorderError as exc:
        _log.error("not recording: %s", exc)
        print(f"fts-workstation: not recording: {exc}", file=sys.stderr, flush=True)
        return None
    status = recorder.status()
    if status.path is not None:
        print(f"recording to {status.path}", flush=True)
    if recorder.live_port is not None:
        print(f"Foxglove: ws://127.0.0.1:{recorder.live_port}", flush=True)
    return recorder


def stop_recorder(recorder: Recorder | None) -> None:
    if recorder is not None:
        status = recorder.stop()
        if status.files:
            _log.info("recorded %d messages to %s", status.messages, ", ".join(str(f) for f in status.files))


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
    check_recording_args(parser, args)
    logging.basicConfig(level=logging.INFO, format=LOG_FORMAT)
    bus = ZenohBus(settings_from_args(args))  # exits with the reason first if it would listen insecurely
    side = build_robot_side(bus, RobotSideSettings(state_rate_hz=args.state_rate, prefix=args.prefix, video=video,
                                                   authority=authority_from_args(args), link=link)).start()
    recorder = start_recorder(bus, args, "fts-sim")
    freeze_heap()
    _log.info("robot side running; zenoh listen=%s connect=%s", bus.settings.listen, bus.settings.connect)
    try:
        wait_for_signal()
    finally:
        stop_recorder(recorder)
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
    check_recording_args(parser, args)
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
                                           log_dir=args.log_dir, experiment_dir=args.experiment_dir)).start()
    recorder = start_recorder(bus, args, f"fts-{args.station_id}")
    freeze_heap()
    print(f"FTS workstation '{args.station_id}' at {station.url}  (zenoh: listen {list(bus.settings.listen)} "
          f"connect {list(bus.settings.connect)})", flush=True)
    if station.command_file is not None:
        print(f"command log: {station.command_file.path}", flush=True)
    try:
        wait_for_signal()
    finally:
        stop_recorder(recorder)
        station.stop()
        if side is not None:
            side.stop()
        bus.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
