"""The command line (issue 21): a text box and SAY, the parsed meaning (or the refusal, or the next words) under it
as the operator types, a history, the motion waiting for "execute", and the replies spoken by the browser.

Speaking: viser puts an HTML element's content in with ``innerHTML``, which runs no ``<script>``; an ``<img>``'s
``onerror`` handler does run, so each new reply is an image that fails to load and whose handler hands the text to
the browser's ``speechSynthesis`` (where the browser has voices; headless chromium has none and only records it in
``window.ftsSpoken``, which the browser test reads). No microphone button: docs/voice.md says why.
"""

from __future__ import annotations

import html
import json
from collections.abc import Callable
from typing import Any

import viser

from workstation_ui.model.features.voice import Voice

SPEAK_JS = ("(window.ftsSpoken=window.ftsSpoken||[]).push({text});"
            "if(window.speechSynthesis&&window.SpeechSynthesisUtterance){{"
            "window.speechSynthesis.speak(new SpeechSynthesisUtterance({text}));}}")


def speak_html(serial: int, text: str) -> str:
    """An element that, once in the page, speaks ``text`` (its serial makes each one new content)."""
    handler = SPEAK_JS.format(text=json.dumps(text))
    return (f'<img alt="" data-said="{serial}" src="data:image/png;base64,AA==" style="display:none" '
            f'onerror="{html.escape(handler, quote=True)}">')


class VoiceView:
    """Thin: the controls post to the model, :meth:`refresh` shows it."""

    def __init__(self, server: viser.ViserServer, voice: Voice, post: Callable[[Callable[[], Any]], None]) -> None:
        self._voice = voice
        self._post = post
        gui = server.gui
        with gui.add_folder("Command line"):
            self.text = gui.add_text("Say", initial_value="",
                                     hint="a command of the voice language (docs/voice.md): 'camera two left wrist', "
                                          "'freeze left', 'flex right elbow 10 degrees', then 'execute'")
            self.say = gui.add_button("SAY", hint="run the command: a motion is echoed and waits for 'execute'")
            self.execute = gui.add_button_group("Confirm", ("EXECUTE", "CANCEL"))
            self.meaning = gui.add_markdown("")
            self.history = gui.add_dropdown("History", ("--",), initial_value="--",
                                            hint="pick an earlier command to say it again")
        self.speaker = gui.add_html("")
        self.text.on_update(lambda _: self._post(self._show))
        self.say.on_click(lambda _: self._say(self.text.value))
        self.execute.on_click(lambda ev: self._say("execute" if ev.target.value == "EXECUTE" else "cancel"))
        self.history.on_update(lambda ev: self._pick(str(ev.target.value)))
        self._history_shown: tuple[str, ...] = ()
        self._spoken = voice.to_speak[-1][0] if voice.to_speak else 0
        self._meaning = ""
        self._key: tuple[object, ...] = ()

    def _say(self, text: str) -> None:
        # Taken now, on viser's thread: the box is cleared by the refresh that runs the post.
        self._post(lambda: self._heard(text))

    def _heard(self, text: str) -> None:
        if text.strip():
            self._voice.hear(text)
            if text == self.text.value:
                self.text.value = ""

    def _pick(self, text: str) -> None:
        if text != "--":
            self.text.value = text

    def _show(self) -> None:
        """The parsed meaning of what is typed (or why it would be refused, or the next words), and what waits."""
        v = self._voice
        typed = self.text.value
        key = (typed, v.preview_key())
        if key == self._key:
            return
        self._key = key
        lines = []
        if typed.strip():
            lines.append(f"**{html.escape(v.preview(typed))}**")
        else:
            lines.append("next: " + " ".join(w for w in v.complete("")[:14] if w))
        pending = v.pending_text()
        if pending:
            lines.append(f"WAITING: {html.escape(pending)}")
        if v.last is not None and v.last.replies:
            lines.append(f"last: {html.escape(v.last.replies[-1].text)}")
        content = "  \n".join(lines)
        if content != self._meaning:
            self._meaning = content
            self.meaning.content = content

    def refresh(self) -> None:
        v = self._voice
        self._show()
        history = tuple(reversed(v.history))
        if history and history != self._history_shown:
            self._history_shown = history
            self.history.options = ("--", *history)
        new = [(serial, text) for serial, text in v.to_speak if serial > self._spoken]
        if new:
            self._spoken = new[-1][0]
            self.speaker.content = "".join(speak_html(serial, text) for serial, text in new)
