"""A replay's timeline in the station (docs/recording.md, "Replay"): what the player says on
``<prefix>/replay/status``, and play, pause, speed, scrub and jump sent as the ``replay`` verb.

The feature is there only once a ReplayStatus was heard, so a live station shows no timeline. While it is, the
station shows the recording "as it was": its monitors follow the recorded station's routing (its
``<prefix>/station/<id>/panel``), a seek back in time lets the earlier state in, and a paused replay does not
read as lost telemetry or lost video.
"""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.cameras import Cameras

SEEK_INTERVAL_S = 0.25
"""A scrub sends at most one seek this often (and never while one is unanswered): the latest position wins."""
BACK_TOLERANCE_S = 1e-3
"""A position this much earlier than the last one heard is a jump back (a seek, or play again from the end)."""


def clock_label(seconds: float) -> str:
    """``m:ss.s`` on the timeline."""
    seconds = max(0.0, seconds)
    return f"{int(seconds // 60)}:{seconds % 60:04.1f}"


class Replay(Feature):
    """The timeline of the replay this station shows, if it shows one.

    Args:
        core: The station's shared core.
        cameras: Its monitors, routed as the followed station's were.
        follow: The recorded station whose monitor routing to follow; None: the first one heard.
    """

    def __init__(self, core: StationCore, cameras: Cameras, follow: str | None = None) -> None:
        self.core = core
        self.cameras = cameras
        self.follow = follow
        self.status: msg.ReplayStatus | None = None
        self.heard_at: float | None = None
        self.bad_statuses = 0
        self._panels: dict[str, bytes] = {}  # station -> newest panel payload, decoded only in a replay
        self._routing: dict[str, str | None] | None = None
        self._seek_wanted: float | None = None
        self._seek_sent_at: float | None = None
        self._seek_in_flight = False

    @property
    def active(self) -> bool:
        """A player is heard: this station shows a recording."""
        return self.status is not None

    # --- from the bus (the station loop's thread) -------------------------------------------------------

    def apply_status(self, payload: bytes) -> None:
        """Takes one ``<prefix>/replay/status``; a malformed one is counted and changes nothing."""
        try:
            status = codec.decode(msg.ReplayStatus, payload)
        except ProtocolError:
            self.bad_statuses += 1
            return
        last, first = self.status, self.status is None
        if last is not None and status.seq and last.seq and status.seq < last.seq and status.file == last.file:
            return  # a late one
        if last is not None and status.position_s < last.position_s - BACK_TOLERANCE_S:
            # The core keeps the newest state and takes an older one for a late duplicate; after a jump back
            # the player's next state is the replay's new moment.
            self.core.state = None
        self.status = status
        self.heard_at = self.core.clock()
        if not status.playing:
            self._hold_fresh()
        if first:
            for station in list(self._panels):
                self._take_panel(station)
        self.core.bump()

    def apply_panel(self, station: str, payload: bytes) -> None:
        """Takes a station's ``<prefix>/station/<id>/panel``: in a replay, the followed station's routing goes
        onto this station's monitors."""
        if station == self.core.station_id:
            return
        self._panels[station] = payload
        if self.active:
            self._take_panel(station)

    def _take_panel(self, station: str) -> None:
        if self.follow is None:
            self.follow = station
        if station != self.follow:
            return
        try:
            panel = codec.decode(msg.PanelState, self._panels[station])
        except ProtocolError:
            return
        self._routing = dict(panel.monitors)
        for monitor, camera in panel.monitors.items():
            if monitor in self.cameras.monitors:
                self.cameras.route(monitor, camera)

    def _hold_fresh(self) -> None:
        # Paused, the player sends nothing but its status: the last state and frames are the recording's
        # moment, not telemetry or video that stopped coming.
        now = self.core.clock()
        if self.core.state is not None:
            self.core.state_received_at = now
        for camera, (seq, sim_time, _) in list(self.cameras.frames.items()):
            self.cameras.frames[camera] = (seq, sim_time, now)

    @property
    def routing(self) -> dict[str, str | None] | None:
        """The followed station's monitor routing, once heard in a replay."""
        return dict(self._routing) if self._routing is not None else None

    # --- what the timeline shows ----------------------------------------------------------------------

    def position_s(self) -> float:
        """Where the replay is now: the last status's position, advanced at its speed while it plays."""
        s = self.status
        if s is None:
            return 0.0
        if not s.playing or self.heard_at is None:
            return s.position_s
        return min(s.duration_s, s.position_s + (self.core.clock() - self.heard_at) * s.speed)

    def position_label(self) -> str:
        s = self.status
        if s is None:
            return ""
        return f"{clock_label(self.position_s())} / {clock_label(s.duration_s)}"

    def event_labels(self) -> list[str]:
        """One line per event, ``m:ss.s KIND label``, in the order of :attr:`ReplayStatus.events`."""
        s = self.status
        return [f"{clock_label(e.t)} {e.kind.upper()} {e.label}" for e in (s.events if s else ())]

    # --- operator actions (the station loop's thread) -----------------------------------------------------

    def play(self) -> Future[msg.Reply]:
        return self._send({"action": "play"})

    def pause(self) -> Future[msg.Reply]:
        return self._send({"action": "pause"})

    def toggle(self) -> Future[msg.Reply]:
        """PLAY while paused, PAUSE while playing."""
        return self.pause() if self.status is not None and self.status.playing else self.play()

    def set_speed(self, speed: float) -> Future[msg.Reply]:
        """Raises ValueError for a speed not in :data:`messages.REPLAY_SPEEDS` (nothing is sent)."""
        if speed not in msg.REPLAY_SPEEDS:
            raise ValueError(f"speed {speed!r}: one of {', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}")
        return self._send({"action": "speed", "speed": speed})

    def jump(self, index: int) -> Future[msg.Reply]:
        """Seeks to event ``index`` of the status's events at once.

        Raises:
            IndexError: For an event the status does not list.
        """
        events = self.status.events if self.status is not None else ()
        if not 0 <= index < len(events):
            raise IndexError(f"event {index}: the replay lists {len(events)} events")
        self._seek_wanted = None
        return self._send({"action": "seek", "t": events[index].t})

    def scrub(self, t: float) -> None:
        """Asks for position ``t``: sent now, or by :meth:`tick` once the last seek was answered and
        :data:`SEEK_INTERVAL_S` has passed, so dragging the slider sends a few seeks a second, the last one
        where it stopped."""
        self._seek_wanted = float(t)
        self.tick()

    def tick(self) -> None:
        """Sends a scrub's pending seek when it may (the view calls this every refresh)."""
        if self._seek_wanted is None or self._seek_in_flight or not self.active:
            return
        now = self.core.clock()
        if self._seek_sent_at is not None and now - self._seek_sent_at < SEEK_INTERVAL_S:
            return
        t, self._seek_wanted = self._seek_wanted, None
        self._seek_sent_at = now
        self._seek_in_flight = True
        future = self._send({"action": "seek", "t": t})
        future.add_done_callback(lambda _: self.core.post(self._seek_answered))

    def _seek_answered(self) -> None:
        self._seek_in_flight = False

    @property
    def seek_pending(self) -> bool:
        return self._seek_wanted is not None or self._seek_in_flight

    def _send(self, body: dict[str, Any]) -> Future[msg.Reply]:
        return self.core.send("replay", body)
