"""Composition root of one workstation: viser server, bus subscriptions, model, views, refresh loop."""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import viser  # noqa: E402

import robots  # noqa: E402
from server.protocol import codec  # noqa: E402
from server.protocol import messages as msg  # noqa: E402
from server.protocol.bus import Bus, Sample  # noqa: E402
from server.protocol.errors import ProtocolError  # noqa: E402
from server.protocol.keys import DEFAULT_PREFIX, Keys  # noqa: E402
from workstation_ui.model.commands import BusCommandSink  # noqa: E402
from workstation_ui.model.station import StationModel  # noqa: E402
from workstation_ui.views.panel import PanelView  # noqa: E402
from workstation_ui.views.scene3d import RobotSceneView  # noqa: E402

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StationSettings:
    station_id: str = "afd"
    host: str = "127.0.0.1"  # viser's own default is 0.0.0.0; we never expose the page by default
    port: int = 8080
    refresh_hz: float = 30.0
    prefix: str = DEFAULT_PREFIX


class Station:
    """One operator workstation on a bus.

    Args:
        bus: The bus; the caller owns it and closes it after :meth:`stop`.
        settings: Station id, web address, refresh rate.
    """

    def __init__(self, bus: Bus, settings: StationSettings | None = None) -> None:
        self.settings = s = settings or StationSettings()
        self.bus = bus
        self.keys = Keys(s.prefix)
        self.model = StationModel(s.station_id, BusCommandSink(bus, self.keys))
        self.server = viser.ViserServer(host=s.host, port=s.port, verbose=False)
        if self.server.get_port() != s.port:
            # viser silently moves to the next free port; say so rather than serve somewhere unexpected.
            _log.warning("port %d was taken; the workstation is on port %d", s.port, self.server.get_port())
        self.server.gui.configure_theme(show_share_button=False, control_width="large",
                                        titlebar_content=None)
        self.server.scene.set_up_direction("+z")
        # From above the crew cabin on the starboard side, looking aft down the bay: the whole RMS, the
        # FTS and the worksite in one view.
        self.server.initial_camera.position = (1.0, -8.5, 7.5)
        self.server.initial_camera.look_at = (-7.5, 2.5, 0.0)
        self.server.initial_camera.up_direction = (0.0, 0.0, 1.0)
        self.scene = RobotSceneView(self.server, robots.load_scene_model(), root="/bay")
        self.panel = PanelView(self.server, self.model)
        self._latest: tuple[bytes, float] | None = None
        self._latest_lock = threading.Lock()
        self.bad_states = 0
        self._sub = bus.subscribe(self.keys.state, self._on_state)
        self._info_future = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{self.settings.host}:{self.server.get_port()}"

    def start(self) -> Station:
        self._thread = threading.Thread(target=self._run, name=f"station-{self.settings.station_id}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._sub.close()
        self.server.stop()

    def __enter__(self) -> Station:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _on_state(self, sample: Sample) -> None:
        # Latest wins: the refresh loop decodes only what it will draw.
        with self._latest_lock:
            self._latest = (sample.payload, time.monotonic())

    def refresh_once(self) -> None:
        """One refresh: apply queued operator actions, the newest state, then redraw."""
        self._poll_info()
        self.model.poll()
        with self._latest_lock:
            latest, self._latest = self._latest, None
        if latest is not None:
            try:
                state = codec.decode(msg.State, latest[0])
            except ProtocolError:
                self.bad_states += 1
            else:
                self.model.apply_state(state, received_at=latest[1])
                self.scene.update({name: j.q for name, j in state.joints.items()})
        self.panel.refresh()

    def _poll_info(self) -> None:
        if self.model.info is not None:
            return
        if self._info_future is None:
            self._info_future = self.bus.request_async(self.keys.info, b"", 1.0)
        elif self._info_future.done():
            try:
                self.model.apply_info(codec.decode(msg.Info, self._info_future.result()))
            except Exception as exc:  # not up yet, or a bad reply: ask again next refresh
                _log.debug("info not available yet: %s", exc)
            self._info_future = None

    def _run(self) -> None:
        period = 1.0 / self.settings.refresh_hz
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.refresh_once()
            except Exception:
                _log.exception("station refresh failed")
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))
