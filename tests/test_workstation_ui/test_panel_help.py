"""What a first-time operator reads off the panel (issue 20 items 4 and 5): every key's tooltip from its hint and
seed IDs, faces whose states differ at a glance, the HELP page generated from the panel file, and the keyboard
shortcuts pressing the same actions as PDP keys. Pure model and view functions, no browser."""

from __future__ import annotations

import copy
import html
import re
import tomllib
from pathlib import Path

import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.panel_config import DEFAULT_PATH, load_panel_config, parse_panel_config
from workstation_ui.model.panel_types import PanelConfigError, PanelFacts, seed_ids
from workstation_ui.model.pdp import help_lines, tooltip
from workstation_ui.model.registry import REGISTRY
from workstation_ui.model.shortcuts import SHORTCUTS, VIEW_KEYS, Shortcut, ShortcutTable, shortcut_table_markdown
from workstation_ui.model.station import StationModel
from workstation_ui.views.pdp import STYLES, face_html, help_html

ROOT = Path(__file__).resolve().parents[2]
DIGEST = ROOT.parent / "shared" / "seeds" / "DIGEST.md"  # the seed's digest, beside the checkouts (robots/README.md)


@pytest.fixture
def served():
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:
        body = codec.loads(req.payload)
        body.pop("discretes", None)
        sent.append((Keys().verb_of(req.key), body))
        req.reply(b'{"ok": true}')

    bus.serve("fts/station/*/cmd/*", serve)
    return StationModel("afd", BusCommandSink(bus)), sent


def test_every_switch_and_backup_switch_has_a_hint_and_well_formed_seed_ids() -> None:
    config = load_panel_config()
    missing = [f"{page.name} {r},{c} {' '.join(sw.legend)}: {'no hint' if not sw.hint else 'no seed'}"
               for page in config.pages.values() for (r, c), sw in page.switches.items() if not (sw.hint and sw.seed)]
    missing += [f"backup {b.name}" for b in config.backup_switches if not (b.hint and b.seed)]
    assert not missing, missing  # the parser checked each seed's form when it loaded


@pytest.mark.skipif(not DIGEST.exists(), reason=f"the seed digest is not at {DIGEST}")
def test_every_seed_id_a_switch_or_shortcut_cites_is_an_item_of_the_digest() -> None:
    digest = DIGEST.read_text()
    config = load_panel_config()
    seeds = [sw.seed for page in config.pages.values() for sw in page.switches.values()]
    seeds += [b.seed for b in config.backup_switches] + [s.seed for s in SHORTCUTS]
    cited = {item[:5] for seed in seeds for item in seed_ids(seed)}  # "WH-22 a" is part (a) of WH-22
    unknown = sorted(i for i in cited if not re.search(rf"\b{i}\b", digest))
    assert cited and not unknown, unknown


@pytest.mark.parametrize("seed, error", [("WH22", "not an ID: ['WH22']"), ("none:", "needs a reason"),
                                         ("WH-22, ", None), ("", None)])
def test_a_malformed_seed_is_refused_naming_the_switch(seed: str, error: str | None) -> None:
    with open(DEFAULT_PATH, "rb") as f:
        data = copy.deepcopy(tomllib.load(f))
    data["pages"][0]["switches"][0]["seed"] = seed
    if error is None:
        parse_panel_config(data)  # a trailing comma, or no seed at all (another helper's switch), still loads
        return
    with pytest.raises(PanelConfigError, match=rf"page 'MAIN' switch 0,0: .*{re.escape(error)}"):
        parse_panel_config(data)


def test_a_face_tooltip_is_its_hint_and_seed_not_its_position(served) -> None:
    model, _ = served
    faces = model.panel_state().switches
    for (r, c), sw in model.config.pages["MAIN"].switches.items():
        title = re.search(r'title="([^"]*)"', face_html(r, c, faces[r][c], sw)).group(1)
        assert title.startswith(html.escape(sw.hint)), (r, c, title)
        assert f"Seed: {sw.seed}" in title and f"PDP {r},{c}" in title
    no_seed = next(sw for page in model.config.pages.values() for sw in page.switches.values()
                   if sw.seed.startswith("none:"))
    assert tooltip(no_seed).endswith(f"Seed: none ({no_seed.seed.removeprefix('none:').strip()})")


def test_lit_unlit_and_disabled_faces_differ_in_colour_border_and_opacity() -> None:
    lit, unlit, disabled, latched = (STYLES[s] for s in ("lit", "unlit", "disabled", "latched"))
    for a, b in ((lit, unlit), (unlit, disabled), (lit, disabled), (latched, lit)):
        assert a.text != b.text and a.background != b.background and a.border != b.border
    assert disabled.opacity <= 0.5 < unlit.opacity and "dashed" in disabled.border and "solid" in unlit.border
    assert disabled.cursor == "not-allowed" and latched.glow != "none" == lit.glow


def test_the_help_page_is_on_main_and_lists_every_key_and_shortcut_from_the_data(served) -> None:
    model, _ = served
    main = model.config.pages["MAIN"].switches
    help_key = next(pos for pos, sw in main.items() if sw.action.kind == "page" and sw.action.args == ("HELP",))
    assert model.press(*help_key) is None and model.page == "HELP"
    text = help_html(model)
    lines = help_lines(model.config)
    assert len(lines) == sum(len(p.switches) for p in model.config.pages.values())
    assert lines[0].page == "MAIN" and lines[-1].page == "HELP"
    for line in lines:
        assert f"<td>{line.key}</td>" in text
    for page in model.config.pages.values():
        assert f'data-page="{html.escape(page.name)}"' in text
        for sw in page.switches.values():
            assert html.escape(sw.hint) in text
    assert text.count('class="fts-help-shortcut"') == len(SHORTCUTS) and "<b>Esc</b>" in text


def test_shortcuts_press_the_same_actions_as_the_pdp_keys(served) -> None:
    model, sent = served
    assert model.press_shortcut("C") is None and model.page == "CAMERA"
    refused = model.press_shortcut("2")
    assert refused and "disabled" in refused and model.log[-1].text.endswith(refused)  # no camera selected yet
    model.cameras.selected_camera = "bay_aft_port"
    assert model.press_shortcut("2") is None and model.cameras.monitors["secondary_1"] == "bay_aft_port"
    assert model.press_shortcut("H") is None and model.page == "HELP"
    model.apply_state(m.State(seq=1, sim_time=1.0, wall_time=1000.0, joints={}, estop=False,
                              mode={"fts_left": "teleop", "fts_right": "hold", "rms": "hold"}))
    model.press_shortcut("F")  # HOLD ALL, as MAIN's key
    model.press_shortcut("escape")
    model.poll()
    verbs = [verb for verb, _ in sent]
    assert "mode" in verbs and verbs[-1] == "estop"
    assert "no shortcut" in (model.press_shortcut("Z") or "")


def test_the_shortcut_table_checks_its_keys_and_leaves_out_what_a_panel_lacks() -> None:
    facts = PanelFacts({}, ("MAIN", "CAMERA"))
    table = ShortcutTable(REGISTRY, facts, SHORTCUTS[:1] + (Shortcut("M", "page:MAIN", "MAIN", "main", "WH-22"),
                                                            Shortcut("L", "page:LIGHTS", "LIGHTS", "x", "WH-22 d")))
    assert set(table.switches) == {"escape", "M"} and "no page 'LIGHTS'" in table.skipped["L"]
    for bad, error in ((Shortcut("W", "page:MAIN", "x", "x", "WH-22"), "3-D view moves"),
                       (Shortcut("escape", "ack", "x", "x", "WH-29"), "key used twice"),
                       (Shortcut("B", "warp", "x", "x", "WH-22"), "unknown action"),
                       (Shortcut("B", "ack", "x", "x", "W-1"), "not an ID")):
        with pytest.raises(PanelConfigError, match=error):
            ShortcutTable(REGISTRY, facts, (SHORTCUTS[0], bad))
    full = ShortcutTable(REGISTRY, PanelFacts(load_panel_config().camera_labels, tuple(load_panel_config().pages)))
    assert not full.skipped and not VIEW_KEYS & set(full.switches)


def test_docs_panel_md_carries_the_shortcut_table() -> None:
    assert shortcut_table_markdown() in (ROOT / "docs" / "panel.md").read_text()
