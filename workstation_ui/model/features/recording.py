"""The recorders on the bus, as the station shows them (docs/recording.md, "Recording"): each one's file and size
from its ``<prefix>/recorder/<id>/status``, and the REC FAIL caution when one has stopped on an error (a full
disk, a directory gone): the recording is the debrief's evidence, so losing it must not go unnoticed in the page,
while the sim carries on."""

from __future__ import annotations

from dataclasses import dataclass

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore

SILENT_AFTER_S = 5.0
"""A recorder not heard for this long (it puts its status once a second) is shown as silent and raises nothing:
its process has ended, or the link has; the station's own TLM STALE covers the second."""


@dataclass(frozen=True)
class Heard:
    status: msg.RecordingStatus
    at: float
    """The station's wall clock when it arrived."""


class Recordings(Feature):
    """What every recorder on the bus says it is doing."""

    STATION_CONDITIONS = ("recording_failed",)

    def __init__(self, core: StationCore) -> None:
        self.core = core
        self.recorders: dict[str, Heard] = {}
        self.bad_status = 0

    def apply_status(self, payload: bytes) -> None:
        """One ``RecordingStatus`` heard (on the refresh thread); a malformed one is counted and changes nothing."""
        try:
            status = codec.decode(msg.RecordingStatus, payload)
        except ProtocolError:
            self.bad_status += 1
            return
        before = self.recorders.get(status.recorder)
        if status.error is not None and (before is None or before.status.error != status.error):
            self.core.note(f"REC FAIL {status.recorder}: {status.error}", ok=False)
        self.recorders[status.recorder] = Heard(status, self.core.wall_clock())
        self.core.bump()

    def live(self) -> dict[str, msg.RecordingStatus]:
        """The recorders heard within :data:`SILENT_AFTER_S`."""
        now = self.core.wall_clock()
        return {rid: h.status for rid, h in self.recorders.items() if now - h.at <= SILENT_AFTER_S}

    def station_conditions(self) -> list[str]:
        return ["recording_failed"] if any(s.error is not None for s in self.live().values()) else []

    def rows(self) -> list[tuple[str, str]]:
        """(label, value) per recorder, for the Run metrics folder: ``REC fts-afd``, ``12.3 MiB in 2 files: ...``."""
        now = self.core.wall_clock()
        out = []
        for rid, h in sorted(self.recorders.items()):
            s = h.status
            label = f"REC {rid}"
            if now - h.at > SILENT_AFTER_S:
                out.append((label, f"silent for {now - h.at:.0f} s"))
            elif s.error is not None:
                out.append((label, f"STOPPED: {s.error}"))
            else:
                size = f"{s.bytes / (1024 * 1024):.1f} MiB in {s.files} file{'s' if s.files != 1 else ''}"
                what = [size, s.path.rsplit("/", 1)[-1]] if s.recording and s.path else [
                    "not recording" if not s.recording else size]
                if s.live_port is not None:
                    what.append(f"Foxglove ws://127.0.0.1:{s.live_port}")
                if s.dropped:
                    what.append(f"{s.dropped} dropped")
                out.append((label, ", ".join(what)))
        return out
