"""``fts-workstation replay FILE...``: a station that shows a recording (docs/recording.md, "Replay").

The composition: an in-process bus, a :class:`~recording.player.Player` on it as the robot side (the recording's
state, video, panels and procedure status at their times, its info, the ``replay`` verb, every other verb
refused), and a :class:`~workstation_ui.app.Station` on the same bus, whose replay feature shows the timeline and
routes the monitors as the recorded station did. Nothing goes on a network but the page.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from recording.player import Player
from recording.reader import Recording, RecordingError, open_recording
from server.protocol import messages as msg
from server.protocol.bus import MemoryBus
from server.protocol.keys import DEFAULT_PREFIX, Keys, check_chunk

if TYPE_CHECKING:
    from workstation_ui.app import Station  # viser and MuJoCo: imported when a replay starts

DEFAULT_STATION_ID = "replay"
"""The replay station's own id: the recorded stations' panels are replayed on their own keys beside it."""


@dataclass
class ReplaySession:
    """A replay station and its player on their bus; :meth:`stop` ends both."""

    bus: MemoryBus
    player: Player
    station: Station

    def stop(self) -> None:
        self.player.stop()
        self.station.stop()
        self.bus.close()


def recorded_stations(recording: Recording, keys: Keys) -> list[str]:
    """The stations whose panels the recording holds, in the order they first appear."""
    out: list[str] = []
    for topic in recording.channels:
        if topic.startswith(f"{keys.prefix}/station/") and topic.endswith("/panel"):
            station = keys.station_of(topic)
            if station and station not in out:
                out.append(station)
    return out


def check_station_id(recording: Recording, keys: Keys, station_id: str) -> str:
    """``station_id`` if it is a key chunk and no recorded station's.

    Raises:
        ValueError: Naming the option and the recorded stations.
    """
    try:
        check_chunk(station_id, "station id")
    except ValueError as exc:
        raise ValueError(f"--station-id {station_id!r}: {exc}") from None
    recorded = recorded_stations(recording, keys)
    if station_id in recorded:
        raise ValueError(f"--station-id {station_id}: the recording has that station's panel (recorded stations: "
                         f"{', '.join(recorded)}); give the replay station another id")
    return station_id


def start_replay(recording: Recording, *, port: int = 8080, station_id: str = DEFAULT_STATION_ID,
                 speed: float = 1.0, paused: bool = False, follow_station: str | None = None,
                 prefix: str = DEFAULT_PREFIX, name: str | None = None) -> ReplaySession:
    """Starts a player and a replay station on a new in-process bus.

    Raises:
        ValueError: For a station id, speed or followed station that cannot be (naming the option).
    """
    keys = Keys(prefix)
    check_station_id(recording, keys, station_id)
    if speed not in msg.REPLAY_SPEEDS:
        raise ValueError(f"--speed {speed:g}: one of {', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}")
    recorded = recorded_stations(recording, keys)
    if follow_station is not None and follow_station not in recorded:
        raise ValueError(f"--follow-station {follow_station}: the recording has no panel of that station "
                         f"(recorded stations: {', '.join(recorded) or 'none'})")
    from workstation_ui.app import Station, StationSettings

    bus = MemoryBus()
    # No video overlay: the phantom predicts this station's own commands, and a replay sends none to the robot.
    station = Station(bus, StationSettings(station_id, port=port, prefix=prefix, video_overlay=False))
    station.model.replay.follow = follow_station or (recorded[0] if recorded else None)
    player = Player(bus, recording, keys, speed=speed, playing=not paused, name=name)
    player.start()
    station.start()
    return ReplaySession(bus, player, station)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fts-workstation replay",
        description="Serve a station that shows a recording (MCAP files or a directory of them), with a timeline: "
                    "play, pause, speed, scrub, jump to C&W events and procedure steps.")
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE",
                        help="MCAP files or directories of them (a rotated recording), played as one")
    parser.add_argument("--port", type=int, default=8080, help="web port (default %(default)s; the page is on "
                                                                  "127.0.0.1)")
    parser.add_argument("--station-id", default=DEFAULT_STATION_ID,
                        help="the replay station's own id (default %(default)s; not one of the recorded stations)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help=f"start at this speed ({', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}; default 1)")
    parser.add_argument("--paused", action="store_true", help="start paused at the beginning")
    parser.add_argument("--follow-station", default=None, metavar="ID",
                        help="route the monitors as this recorded station did (default the first recorded)")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="the recording's key prefix (default %(default)s)")
    return parser


def main(argv: Sequence[str], *, wait: Callable[[], None], freeze: Callable[[], None], log_format: str) -> int:
    """The role's entry; ``fts_workstation.cli`` hands in how the process waits, freezes its heap and logs
    (its own helpers: this module does not import it back)."""
    args = build_parser().parse_args(list(argv))
    try:
        recording = open_recording(args.files)
    except (RecordingError, OSError) as exc:
        print(f"fts-workstation replay: {exc}", file=sys.stderr)
        return 2
    if not recording.messages:
        print(f"fts-workstation replay: {', '.join(map(str, args.files))}: no messages to replay", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format=log_format)
    try:
        session = start_replay(recording, port=args.port, station_id=args.station_id, speed=args.speed,
                               paused=args.paused, follow_station=args.follow_station, prefix=args.prefix)
    except ValueError as exc:
        print(f"fts-workstation replay: {exc}", file=sys.stderr)
        return 2
    freeze()
    for path in recording.truncated:
        print(f"note: {path} ended without its summary (its writer died); replayed up to its last whole chunk",
              flush=True)
    print(f"FTS replay of {session.player.name} ({recording.duration_s:.1f} s, {len(recording.messages)} messages) "
          f"at {session.station.url}", flush=True)
    try:
        wait()
    finally:
        session.stop()
    return 0
