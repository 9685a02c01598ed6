"""PanelView on a real ViserServer, no browser: clicks reach the model, refresh shows its state."""

from __future__ import annotations

import msgspec
import pytest
import viser
from viser._gui_handles import GuiEvent

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from tests.conftest import free_port
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.station import StationModel
from workstation_ui.views.panel import PanelView, command_log, joint_table


def click(button: viser.GuiButtonHandle) -> None:
    # viser has no test client; fire the registered callbacks as its event loop would.
    for cb in button._impl.update_cb:
        cb(GuiEvent(client=None, client_id=None, target=button))


@pytest.fixture
def panel():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    bus = MemoryBus()
    verbs: list[str] = []

    def serve(req) -> None:
        verbs.append(Keys().verb_of(req.key))
        req.reply(codec.dumps({"ok": True}))

    bus.serve("fts/station/*/cmd/*", serve)
    model = StationModel("afd", BusCommandSink(bus))
    view = PanelView(server, model)
    yield model, view, verbs
    server.stop()


def state(estop: bool) -> m.State:
    return m.State(seq=3, sim_time=2.0, wall_time=1.0, joints={"rms_wrist_roll": m.JointSample(0.5, 0.0)},
                   mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=estop)


def test_estop_click_is_sent_on_the_next_poll(panel) -> None:
    model, view, verbs = panel
    click(view.estop)
    assert verbs == []  # the click only queued an action
    model.poll()
    assert verbs == ["estop"]
    click(view.reset)
    model.poll()
    assert verbs == ["estop", "reset"]


def test_refresh_shows_estop_joints_and_the_command_log(panel) -> None:
    model, view, _ = panel
    view.refresh()
    assert "waiting for telemetry" in view.status.content
    model.apply_state(state(estop=True))
    model.press_estop().result(1.0)
    model.poll()
    view.refresh()
    assert "EMERGENCY STOP" in view.status.content and "rms `hold`" in view.status.content
    assert view.reset.color == "orange"
    assert "rms_wrist_roll" in joint_table(model) and "+28.6 deg" in joint_table(model)
    assert "ESTOP: ok" in command_log(model)
    model.apply_state(msgspec.structs.replace(state(estop=False), seq=4, wall_time=2.0))
    view.refresh()
    assert "clear" in view.status.content and view.reset.color == "gray"
