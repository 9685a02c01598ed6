"""``fts-client``: a headless command-line client of the bus (watch, info, cmd, feedback).

The subcommands here need only the contract. Layers above it add theirs from outside as :class:`Subcommand`
values passed to :func:`build_parser` and :func:`main` (``fts_workstation/client.py`` is the ``fts-client``
entry point that does), so this module imports none of them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from fnmatch import fnmatch
from typing import TYPE_CHECKING

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.errors import BusTimeout, ProtocolError
from server.protocol.keys import DEFAULT_PREFIX

if TYPE_CHECKING:
    from server.protocol.bus import Sample
    from server.protocol.client import Client

Runner = Callable[["Client"], int]
"""The part of a subcommand that runs on the bus: gets the connected client, returns the exit code."""


@dataclass(frozen=True)
class Subcommand:
    """A subcommand added from outside this module.

    Attributes:
        name: Its name on the command line.
        help: One line for ``fts-client --help``.
        configure: Adds its arguments to its subparser.
        start: Called with the parsed arguments before any bus is opened: checks them and either finishes on its
            own (returns the exit code: a listing, a usage error, which then needs no workstation) or returns
            the :data:`Runner` to call with the connected client.
    """

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    start: Callable[[argparse.Namespace], int | Runner]


def format_state(state: msg.State, joint_glob: str = "*") -> str:
    """One line per state: sequence, times, e-stop, modes, C&W ids and the selected joints in degrees."""
    modes = ",".join(f"{arm}={mode}" for arm, mode in state.mode.items())
    joints = " ".join(
        f"{name}={sample.q:+.4f}" for name, sample in state.joints.items() if fnmatch(name, joint_glob)
    )
    cw = ",".join(a.id for a in state.cw) or "-"
    return (f"seq={state.seq} sim_time={state.sim_time:.3f} estop={str(state.estop).lower()} "
            f"mode[{modes}] cw[{cw}] {joints}").rstrip()


def build_parser(extra: Sequence[Subcommand] = ()) -> argparse.ArgumentParser:
    from server.protocol.zenoh_bus import add_zenoh_arguments

    parser = argparse.ArgumentParser(prog="fts-client", description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--prefix", default=DEFAULT_PREFIX)
    parser.add_argument("--station", default=None,
                        help="station to speak as: commands and inputs go on its keys (fts/station/<id>/...); "
                             "default the user of --zenoh-config, else an anonymous client id")
    parser.add_argument("--timeout", type=float, default=3.0,
                        help="seconds to wait for replies or state; replies wait longer under a delayed link "
                             "(its round trip from fts/state, + 2 s)")
    add_zenoh_arguments(parser, default_connect=("tcp/127.0.0.1:7447",))
    sub = parser.add_subparsers(dest="command", required=True)
    watch = sub.add_parser("watch", help="print one line per state")
    watch.add_argument("--count", type=int, default=0, help="stop after N lines (0: until interrupted)")
    watch.add_argument("--rate", type=float, default=0.0, help="print at most this many lines per second")
    watch.add_argument("--joints", default="*", help="glob of joint names to print (default all)")
    watch.add_argument("--json", action="store_true", help="print each state as JSON")
    sub.add_parser("info", help="print the robot side's self-description as JSON")
    cmd = sub.add_parser("cmd", help="send one command and print its reply")
    cmd.add_argument("verb")
    cmd.add_argument("payload", nargs="?", default="{}", help="JSON object, e.g. '{\"joint\": ..., \"q\": 0.1}'")
    rep = sub.add_parser("replay", help="play a recorded input file onto this station's input keys with its timing")
    rep.add_argument("file")
    rep.add_argument("--speed", type=float, default=1.0, help="time scale (2 plays twice as fast)")
    rep.add_argument("--source", default="replay",
                     help="source id the samples carry (fts/state inputs shows STATION/SOURCE as the owner)")
    run = sub.add_parser("run-procedure", help="run a procedure on the procedure service and follow it")
    run.add_argument("name", nargs="?", help="procedure name (omit with --list)")
    run.add_argument("--list", action="store_true", help="list the procedures and their steps")
    run.add_argument("--yes", action="store_true", help="confirm every confirmation point (scripts, tests)")
    run.add_argument("--max-seconds", type=float, default=600.0, help="give up (and abort) after this long")
    for command in extra:
        command.configure(sub.add_parser(command.name, help=command.help, description=command.help))
    return parser


def config_user(config: object) -> str | None:
    """The ``transport/auth/usrpwd/user`` of a Zenoh config, None if it has none: the station a script
    authenticated as is the one whose keys the ACL lets it send on."""
    try:
        user = json.loads(config.get_json("transport/auth/usrpwd/user"))  # type: ignore[attr-defined]
    except Exception:  # no such setting: zenoh raises for an unset path
        return None
    return user if isinstance(user, str) and user else None


def main(argv: list[str] | None = None, extra: Sequence[Subcommand] = ()) -> int:
    """Runs one ``fts-client`` command line; ``extra`` adds subcommands (see :class:`Subcommand`)."""
    from server.protocol.client import Client
    from server.protocol.zenoh_bus import ZenohBus, settings_from_args

    args = build_parser(extra).parse_args(argv)
    runner: Runner | None = None
    for command in extra:
        if args.command == command.name:
            started = command.start(args)
            if isinstance(started, int):
                return started
            runner = started
    settings = settings_from_args(args)
    if args.station is None and args.zenoh_config:
        args.station = config_user(settings.to_config())
    bus = ZenohBus(settings)
    try:
        with Client(bus=bus, prefix=args.prefix, station=args.station, timeout=args.timeout) as client:
            if runner is not None:
                return runner(client)
            if args.command == "replay":
                from server.protocol.replay import check_source, load_recording, replay

                try:
                    events = load_recording(args.file)
                    check_source(args.source)
                except (OSError, ProtocolError) as exc:
                    print(f"fts-client: {exc}", file=sys.stderr)
                    return 2
                time.sleep(0.5)  # let the subscription reach the robot side (early puts can be lost)
                sent = replay(bus, events, client.keys, speed=args.speed, station=client.sender, source=args.source)
                print(f"replayed {sent} samples", flush=True)
                return 0
            if args.command in ("info", "cmd", "run-procedure"):
                _learn_link(client, args.timeout)
            if args.command == "run-procedure":
                return _run_procedure(client, args)
            if args.command == "info":
                print(json.dumps(codec.to_data(client.info()), indent=2))
                return 0
            if args.command == "cmd":
                try:
                    body = codec.loads(args.payload)
                except ProtocolError as exc:
                    print(f"fts-client: payload: {exc}", file=sys.stderr)
                    return 2
                if args.station is not None and isinstance(body, dict):
                    body.setdefault("station", args.station)
                reply = client.request(args.verb, codec.dumps(body))
                print(json.dumps(reply.to_data()))
                return 0 if reply.ok else 1
            return _watch(client, args)
    except BusTimeout as exc:
        # "Is it running?" only when nothing was heard: a robot side whose state arrives is running, and the
        # message already says how long was waited and why (issue 20).
        hint = "" if "state arrives" in str(exc) else " (is the workstation running and reachable?)"
        print(f"fts-client: {exc}{hint}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        return 130
    finally:
        bus.close()


def _learn_link(client, timeout: float) -> None:  # noqa: ANN001 - Client, imported lazily
    """Waits for a first state (at most ``timeout``), whose ``link`` sets how long replies are waited for; a
    robot side that publishes none leaves the default, and the request says so if it times out."""
    try:
        client.wait_for_state(timeout=timeout)
    except BusTimeout:
        pass


def _run_procedure(client, args: argparse.Namespace) -> int:  # noqa: ANN001 - Client, imported lazily
    """Starts ``args.name`` on the procedure service, prints each step as it goes, confirms if ``--yes``;
    0 when it completes, 1 when it fails, is refused or aborted."""
    if args.list or not args.name:
        reply = client.request("procedure", codec.dumps({"action": "list"}))
        for proc in reply.data.get("procedures", []):
            print(f"{proc['name']}: {proc['title']} ({len(proc['steps'])} steps) - {proc['purpose']}")
        return 0 if reply.ok else 1
    reply = client.request("procedure", codec.dumps({"action": "start", "name": args.name, "station": args.station}),
                           timeout=max(args.timeout, 15.0))
    if not reply.ok:
        print(f"fts-client: {reply.error}", file=sys.stderr)
        return 1
    deadline = time.monotonic() + args.max_seconds
    last = None
    while time.monotonic() < deadline:
        state = client.wait_for_state(timeout=args.timeout)
        p = state.procedure
        if p is None or p.name != args.name:
            continue
        line = (p.step, p.state, p.message)
        if line != last:
            last = line
            print(f"[{p.step}/{p.steps}] {p.state}: {p.emove} / {p.step_title} {p.message}".rstrip(), flush=True)
        if p.state == "confirm" and args.yes:
            client.request("procedure", codec.dumps({"action": "confirm", "station": args.station}))
        if p.state in ("done", "failed", "aborted"):
            return 0 if p.state == "done" else 1
        time.sleep(0.05)
    client.request("procedure", codec.dumps({"action": "abort", "station": args.station}))
    print(f"fts-client: {args.name} did not finish within {args.max_seconds} s: aborted", file=sys.stderr)
    return 1


def _watch(client, args: argparse.Namespace) -> int:  # noqa: ANN001 - Client, imported lazily
    printed, last_seq, last_print = 0, -1, 0.0
    min_gap = 1.0 / args.rate if args.rate > 0 else 0.0
    while args.count == 0 or printed < args.count:
        state = client.wait_for_state(timeout=args.timeout, newer_than=last_seq)
        last_seq = state.seq
        now = time.monotonic()
        if now - last_print < min_gap:
            continue
        last_print = now
        line = json.dumps(codec.to_data(state)) if args.json else format_state(state, args.joints)
        print(line, flush=True)
        printed += 1
    return 0


FEEDBACK_DEVICES = ("minimaster/left", "minimaster/right", "thc", "rhc")
"""The force-reflecting devices of ``<prefix>/feedback/<device>`` (``messages.ForceFeedback``)."""


@dataclass
class _Heard:
    latest: msg.ForceFeedback
    received: float  # unix s
    arrivals: deque[float] = field(default_factory=deque)  # monotonic s, the last second's


class FeedbackMonitor:
    """What ``fts-client feedback`` shows of each device's stream: its rate over the last second, the age of its
    newest message (now minus its ``wall_time``: the link's delay is in it) and that message's force and torque.
    Bus threads offer samples, the printing thread reads lines: a lock guards the table."""

    def __init__(self, prefix: str, devices: Sequence[str] = FEEDBACK_DEVICES, window_s: float = 1.0) -> None:
        self._strip = f"{prefix}/feedback/"
        self.devices = tuple(devices)
        self.window_s = window_s
        self.heard: dict[str, _Heard] = {}
        self.undecodable = 0
        self._lock = threading.Lock()

    def on_sample(self, sample: Sample) -> None:
        self.offer(sample.key.removeprefix(self._strip), sample.payload, time.time(), time.monotonic())

    def offer(self, device: str, payload: bytes, wall: float, mono: float) -> None:
        try:
            message = codec.decode(msg.ForceFeedback, payload)
        except ProtocolError:
            with self._lock:
                self.undecodable += 1
            return
        with self._lock:
            h = self.heard.get(device)
            if h is None:
                h = self.heard[device] = _Heard(message, wall)
            h.latest, h.received = message, wall
            h.arrivals.append(mono)

    def lines(self, wall: float, mono: float) -> list[str]:
        """One line per device, the contract's four first, then any other heard (a newer robot side's)."""
        with self._lock:
            names = [*self.devices, *sorted(set(self.heard) - set(self.devices))]
            out = []
            for device in names:
                h = self.heard.get(device)
                if h is None:
                    out.append(f"{device:<17} no feedback heard")
                    continue
                while h.arrivals and h.arrivals[0] < mono - self.window_s:
                    h.arrivals.popleft()
                out.append(format_feedback(h.latest, len(h.arrivals) / self.window_s, wall - h.latest.wall_time))
            return out


def format_feedback(fb: msg.ForceFeedback, rate_hz: float, age_s: float) -> str:
    """``thc  99.0 Hz  age 0.012 s  fts_left  F [+3.600 -1.500 -9.000] N  T [...] N m``; ``-`` for no sensor
    (the device drives nothing: zeros), ``SATURATED`` when the device's maximum clipped it."""
    def vec(v: tuple[float, float, float]) -> str:
        return " ".join(f"{x:+7.3f}" for x in v)

    return (f"{fb.device:<17} {rate_hz:6.1f} Hz  age {age_s:6.3f} s  {fb.sensor or '-':<9} "
            f"F [{vec(fb.force)}] N  T [{vec(fb.torque)}] N m{'  SATURATED' if fb.saturated else ''}")


def _fail_feedback(message: str) -> int:
    print(f"fts-client feedback: {message}", file=sys.stderr)
    return 2


def _configure_feedback(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", default=None, metavar="D",
                        help=f"only this device's stream ({', '.join(FEEDBACK_DEVICES)}; default all)")
    parser.add_argument("--seconds", type=float, default=5.0, help="how long to listen (default 5)")
    parser.add_argument("--interval", type=float, default=1.0, help="seconds between printouts (default 1)")


def _start_feedback(args: argparse.Namespace) -> int | Runner:
    if args.device is not None and args.device not in FEEDBACK_DEVICES:
        return _fail_feedback(f"--device {args.device!r}: not a force-reflecting device; devices: "
                              f"{', '.join(FEEDBACK_DEVICES)}")
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        return _fail_feedback(f"--seconds {args.seconds:g}: must be a positive number of seconds")
    if not (math.isfinite(args.interval) and 0.05 <= args.interval <= 60):
        return _fail_feedback(f"--interval {args.interval:g}: must be 0.05 to 60 s")

    def run(client: Client) -> int:
        return _feedback(client, args)

    return run


def _feedback(client, args: argparse.Namespace) -> int:  # noqa: ANN001 - Client, imported lazily
    """Listens for ``args.seconds``, printing each device's line every ``args.interval``; exit 3 when nothing was
    heard (no robot side, or one that publishes none)."""
    rate = client.info().feedback_rate_hz  # no robot side: BusTimeout, exit 3
    key = client.keys.feedback(args.device) if args.device else client.keys.feedback_any
    if rate <= 0:
        print("fts-client feedback: the robot side publishes no force feedback (fts/info feedback_rate_hz 0)",
              file=sys.stderr)
        return 3
    devices = (args.device,) if args.device else FEEDBACK_DEVICES
    monitor = FeedbackMonitor(client.keys.prefix, devices)
    sub = client.bus.subscribe(key, monitor.on_sample)
    print(f"feedback: {key} at {rate:g} Hz (fts/info); age = now - wall_time (the link delay is in it)", flush=True)
    try:
        start = time.monotonic()
        end = start + args.seconds
        next_print = start + min(args.interval, args.seconds)
        while True:
            now = time.monotonic()
            if now >= next_print:
                print(f"t={now - start:.1f} s", flush=True)
                for line in monitor.lines(time.time(), now):
                    print(f"  {line}", flush=True)
                if now >= end:
                    break
                next_print = min(next_print + args.interval, end)
            time.sleep(max(0.0, min(next_print - time.monotonic(), 0.1)))
    finally:
        sub.close()
    if monitor.undecodable:
        print(f"fts-client feedback: {monitor.undecodable} messages did not decode as ForceFeedback", file=sys.stderr)
    if not monitor.heard:
        print(f"fts-client feedback: nothing heard on {key} in {args.seconds:g} s", file=sys.stderr)
        return 3
    return 0


FEEDBACK = Subcommand("feedback", "show the force-reflection streams (fts/feedback/<device>): each device's rate, "
                      "age and latest force and torque (docs/devices.md)", _configure_feedback, _start_feedback)


if __name__ == "__main__":
    raise SystemExit(main(extra=(FEEDBACK,)))
