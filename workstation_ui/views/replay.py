"""The replay's timeline in the page (docs/recording.md, "Replay"): play/pause, speed, a scrub slider, where the
replay is, and its events to jump to. Hidden until a player is heard, so a live station shows none of it."""

from __future__ import annotations

import html
import time

import viser

from server.protocol import messages as msg
from workstation_ui.model.features.replay import Replay

NO_EVENT = "jump to an event…"
"""The events dropdown's resting choice: choosing an event jumps there and the dropdown comes back to this."""
HANDS_OFF_S = 1.0
"""The slider follows the replay again this long after the operator last moved it (or its seek was answered)."""


def speed_label(speed: float) -> str:
    return f"{speed:g}x"


class ReplayView:
    """The timeline's widgets over the :class:`Replay` feature; every action goes through the station's inbox."""

    def __init__(self, server: viser.ViserServer, replay: Replay) -> None:
        self._replay = replay
        post = replay.core.post
        gui = server.gui
        self.folder = gui.add_folder("Replay", visible=False)
        with self.folder:
            self.title = gui.add_markdown("")
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, hint="play or pause the recording")
            self.speed = gui.add_dropdown("Speed", tuple(speed_label(s) for s in msg.REPLAY_SPEEDS),
                                          initial_value=speed_label(1.0))
            self.slider = gui.add_slider("Position (s)", min=0.0, max=1.0, step=0.1, initial_value=0.0)
            self.events = gui.add_dropdown("Events", (NO_EVENT,), initial_value=NO_EVENT,
                                           hint="C&W onsets, procedure steps and run ends: choose one to go there")
        self.play.on_click(lambda _: post(replay.toggle))
        self.speed.on_update(self._on_speed)
        self.slider.on_update(self._on_slider)
        self.events.on_update(self._on_event)
        self._touched = 0.0
        self._event_options: tuple[str, ...] = (NO_EVENT,)

    # --- from the page (viser's threads) ---------------------------------------------------------------

    def _on_speed(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # the refresh showing the player's speed
        value = str(event.target.value)
        speed = next((s for s in msg.REPLAY_SPEEDS if speed_label(s) == value), None)
        if speed is not None:
            self._replay.core.post(lambda: self._replay.set_speed(speed))

    def _on_slider(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        self._touched = time.monotonic()
        t = float(event.target.value)  # taken now: by the time the post runs the refresh may have moved it
        self._replay.core.post(lambda: self._replay.scrub(t))

    def _on_event(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        value = str(event.target.value)
        options = self._event_options
        if value in options[1:]:
            index = options.index(value) - 1
            self._replay.core.post(lambda: self._jump(index))

    def _jump(self, index: int) -> None:
        try:
            self._replay.jump(index)
        except IndexError:
            pass  # the events changed under the choice (another recording): nothing to jump to
        self._touched = time.monotonic()

    # --- the refresh (the station loop's thread) ----------------------------------------------------------

    def refresh(self, text: bool = True) -> None:
        """Redraws what changed; the position's text and the slider only when ``text`` (the text rate): they
        change all the time while playing."""
        replay = self._replay
        replay.tick()
        status = replay.status
        if status is None:
            return
        if not self.folder.visible:
            self.folder.visible = True
        state = "PLAYING" if status.playing else "PAUSED"
        title = (f"**REPLAY** {html.escape(status.file)} · {replay.position_label()} · {state} "
                 f"{speed_label(status.speed)} · read-only, the robot is not live")
        if text and self.title.content != title:
            self.title.content = title
        label, icon = ("Pause", viser.Icon.PLAYER_PAUSE) if status.playing else ("Play", viser.Icon.PLAYER_PLAY)
        if self.play.label != label:
            self.play.label, self.play.icon = label, icon
        if self.speed.value != speed_label(status.speed):
            self.speed.value = speed_label(status.speed)
        duration = max(status.duration_s, 0.1)
        if self.slider.max != duration:
            self.slider.max = duration
        # Not while the operator drags it, or the page would pull the handle back under the mouse.
        if text and not replay.seek_pending and time.monotonic() - self._touched > HANDS_OFF_S:
            position = round(min(replay.position_s(), duration), 1)
            if abs(self.slider.value - position) >= 0.05:
                self.slider.value = position
        options = (NO_EVENT, *replay.event_labels())
        if options != self._event_options:
            self._event_options = options
            self.events.options = options
        if self.events.value != NO_EVENT:
            self.events.value = NO_EVENT
