"""PDP actions as objects: the registry the feature models are assembled into, the panel file checked against
it, the layering (the parser and the faces know no StationModel), and a feature of a test's own that adds an
action kind without touching any other module."""

from __future__ import annotations

import ast
import copy
import tomllib
from pathlib import Path
from typing import ClassVar

import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from workstation_ui.model.actions import Action, ActionRegistry, Feature
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.cameras import Cameras
from workstation_ui.model.features.lights import Lights
from workstation_ui.model.panel_config import DEFAULT_PATH, load_panel_config, parse_panel_config
from workstation_ui.model.panel_types import PanelConfigError, PanelFacts
from workstation_ui.model.registry import FEATURES, REGISTRY
from workstation_ui.model.station import StationModel

MODEL_DIR = Path(__file__).resolve().parents[2] / "workstation_ui" / "model"


def panel_data() -> dict:
    with open(DEFAULT_PATH, "rb") as f:
        return copy.deepcopy(tomllib.load(f))


def with_switch(data: dict, action: str, legend: tuple[str, ...] = ("X",), page: str = "MAIN") -> dict:
    target = next(p for p in data["pages"] if p["name"] == page)
    target["switches"].append({"row": 3, "col": 4, "legend": list(legend), "action": action})
    return data


def test_every_action_kind_of_the_shipped_panel_resolves_to_a_feature_that_binds_it() -> None:
    config = load_panel_config()
    used = {sw.action.kind for page in config.pages.values() for sw in page.switches.values()}
    assert used <= set(REGISTRY.kinds)
    model = StationModel("afd", BusCommandSink(MemoryBus()), config=config)
    assert set(model.actions.actions) == set(REGISTRY.kinds), "every registered kind is bound on a station"
    for kind, action in model.actions.actions.items():
        owner = next(f for f in FEATURES if type(action) in f.ACTIONS)
        assert isinstance(action.feature, owner) and action.kind == kind


@pytest.mark.parametrize(("action", "fragment"), [
    ("warp:9", "page 'MAIN' switch 3,4: unknown action 'warp' in 'warp:9'; known: page, estop"),
    ("camera:nope", "page 'MAIN' switch 3,4: unknown camera 'nope'"),
    ("light", "page 'MAIN' switch 3,4: action 'light' takes 1 argument"),
    ("page:NOPE", "page 'MAIN' switch 3,4: no page 'NOPE'"),
])
def test_a_panel_file_with_an_unknown_kind_or_a_bad_argument_is_refused_naming_page_and_switch(
        action: str, fragment: str) -> None:
    with pytest.raises(PanelConfigError) as err:
        parse_panel_config(with_switch(panel_data(), action))
    assert str(err.value).startswith(fragment)


def test_two_features_cannot_claim_one_kind() -> None:
    class Copycat(Feature):
        ACTIONS = Lights.ACTIONS

    with pytest.raises(ValueError, match="action kind 'light' is claimed by both Lights and Copycat"):
        REGISTRY.extended(Copycat)


def _imports(path: Path) -> set[str]:
    """Every module a file imports (module level, in functions, under TYPE_CHECKING), ``from a import b`` as
    both ``a`` and ``a.b``."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def _closure(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        rel = name.removeprefix("workstation_ui.model").lstrip(".").replace(".", "/")
        path = MODEL_DIR / f"{rel}.py"
        if rel and path.is_file():
            todo.extend(i for i in _imports(path) if i.startswith("workstation_ui.model."))
    return seen


@pytest.mark.parametrize("module", ["workstation_ui.model.panel_config", "workstation_ui.model.pdp",
                                    "workstation_ui.model.registry"])
def test_the_panel_parser_and_the_faces_import_no_station_model(module: str) -> None:
    reached = _closure(module)
    assert "workstation_ui.model.station" not in reached, sorted(reached)


# --- a feature of the test's own: beacons, one new action kind ---------------------------------------------


class Beacons(Feature):
    """A toy feature: beacon lights the station switches on and off, with a legend field of its own."""

    ACTIONS: ClassVar[tuple[type[Action[Beacons]], ...]]
    COLOURS = ("amber", "red")

    def __init__(self, core: StationCore) -> None:
        self.core = core
        self.on: set[str] = set()

    def legend_fields(self) -> dict[str, str]:
        return {"beacons": str(len(self.on))}


class Beacon(Action[Beacons]):
    kind, arity = "beacon", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in Beacons.COLOURS else f"unknown beacon {args[0]!r}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.core.state is not None

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if args[0] in self.feature.on else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.on ^= {args[0]}
        level = 1.0 if args[0] in self.feature.on else 0.0
        self.feature.core.send("light", {"light": f"beacon_{args[0]}", "level": level})


Beacons.ACTIONS = (Beacon,)


def test_a_new_feature_adds_an_action_kind_that_loads_shows_and_presses_end_to_end() -> None:
    data = with_switch(panel_data(), "beacon:amber", legend=("BEACON", "{beacons} ON"))
    with pytest.raises(PanelConfigError, match="unknown action 'beacon'"):
        parse_panel_config(copy.deepcopy(data))  # the shipped registry does not know it
    registry = REGISTRY.extended(Beacons)
    with pytest.raises(PanelConfigError, match="page 'MAIN' switch 3,4: unknown beacon 'blue'"):
        parse_panel_config(with_switch(panel_data(), "beacon:blue"), registry)
    config = parse_panel_config(data, registry)
    with pytest.raises(ValueError, match=r"action kind\(s\) \['beacon'\] that no feature"):
        StationModel("afd", BusCommandSink(MemoryBus()), config=config)

    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:  # noqa: ANN001
        sent.append((Keys().verb_of(req.key), codec.loads(req.payload)))
        req.reply(b'{"ok": true}')

    bus.serve("fts/station/*/cmd/*", serve)
    model = StationModel("afd", BusCommandSink(bus), config=config, extra_features=[Beacons])
    beacons = model.extra[0]
    assert isinstance(beacons, Beacons)
    face = model.panel_state().switches[3][4]
    assert face.legend == ("BEACON", "0 ON") and face.state == "disabled", "no telemetry yet"
    assert "disabled" in (model.press(3, 4) or "")
    model.apply_state(m.State(seq=1, sim_time=0.0, wall_time=1.0, joints={}, mode={}, estop=False))
    assert model.panel_state().switches[3][4].state == "unlit"
    assert model.press(3, 4) is None
    face = model.panel_state().switches[3][4]
    assert face.legend == ("BEACON", "1 ON") and face.state == "latched" and beacons.on == {"amber"}
    verb, body = sent[-1]
    assert verb == "light" and body["light"] == "beacon_amber" and body["level"] == 1.0 and body["station"] == "afd"


def test_the_registry_is_assembled_from_the_feature_classes_alone() -> None:
    # A kind added to a feature's ACTIONS is in the registry with no list of kinds to edit elsewhere.
    class MoreCameras(Cameras):
        pass

    registry = ActionRegistry(f for f in FEATURES if f is not Cameras)
    assert "camera" not in registry.kinds and "camera_selected" not in registry.conditions
    assert "camera_feed_lost" in REGISTRY.station_conditions and REGISTRY.kinds["ptz"].arity == 2
    assert registry.extended(MoreCameras).kinds["camera"] is REGISTRY.kinds["camera"]
