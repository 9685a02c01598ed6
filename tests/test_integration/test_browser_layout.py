"""The page's layout at the two window sizes issue 20 names, measured in headless Debian chromium, and what the
keyboard and the tooltips give a first-time operator: one workstation and one page for the module."""

from __future__ import annotations

import re
import time

import pytest

from tests.test_integration.pdp_page import click, face
from tests.test_integration.procs import wait_for

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]

# Each element's box, and whether it shows without scrolling: inside the window and what the pointer hits at its
# centre and near its four corners (a scrolled-off or covered part would hit something else).
MEASURE = """() => {
  const box = e => { if (!e) return null; const b = e.getBoundingClientRect();
    return {x: b.left, y: b.top, w: b.width, h: b.height}; };
  const shown = e => { if (!e) return false; const b = e.getBoundingClientRect();
    if (b.width < 2 || b.height < 2 || b.left < 0 || b.top < 0) return false;
    if (b.right > innerWidth + 0.5 || b.bottom > innerHeight + 0.5) return false;
    return [[0.5, 0.5], [0.03, 0.03], [0.97, 0.03], [0.03, 0.97], [0.97, 0.97]].every(([fx, fy]) => {
      const hit = document.elementFromPoint(b.left + fx * b.width, b.top + fy * b.height);
      return hit && e.contains(hit); }); };
  const column = e => { let best = null; for (let a = e; a && a !== document.body; a = a.parentElement)
      if (a.getBoundingClientRect().width < innerWidth / 2) best = a; return best; };  // a docked column
  const size = c => c.clientWidth * c.clientHeight;
  const canvas = [...document.querySelectorAll('canvas')].sort((a, b) => size(b) - size(a))[0];  // the 3-D view
  const monitors = [...document.querySelectorAll('img[src^="blob:"]')].slice(0, 3);
  const button = text => [...document.querySelectorAll('button')].find(b => b.textContent.trim() === text);
  const cw = document.querySelector('.fts-master-alarm')?.parentElement;
  const rows = [...document.querySelectorAll('.fts-pdp-row')];
  return {canvas: box(canvas), control: box(column(button('E-STOP'))), left: box(column(monitors[0])),
          monitors: monitors.map(box),
          shown: {primary: shown(monitors[0]), sec1: shown(monitors[1]), sec2: shown(monitors[2]),
                  estop: shown(button('E-STOP')), pdp: rows.length === 4 && rows.every(shown), cw: shown(cw),
                  ack: shown(button('C&W ACK'))}};
}"""


def _disjoint(a: dict, b: dict) -> bool:
    return a["x"] + a["w"] <= b["x"] + 1 or b["x"] + b["w"] <= a["x"] + 1 or a["y"] + a["h"] <= b["y"] + 1 \
        or b["y"] + b["h"] <= a["y"] + 1


def _area(b: dict) -> float:
    return b["w"] * b["h"]


@pytest.mark.parametrize("size, min_canvas", [((1280, 800), 400), ((1600, 1000), 600)])
def test_canvas_and_columns_side_by_side_and_every_required_element_shows_without_scrolling(
        workstation, page, artifacts, size, min_canvas) -> None:
    width, height = size
    page.set_viewport_size({"width": width, "height": height})

    def settled() -> bool:  # the docked columns placed, the 3-D view resized to the window, three pictures in
        nonlocal seen
        seen = page.evaluate(MEASURE)
        return (len(seen["monitors"]) == 3 and all(seen["shown"].values())
                and None not in (seen["control"], seen["left"])
                and seen["canvas"]["x"] + seen["canvas"]["w"] <= seen["control"]["x"] + 1)
    seen: dict = {}
    deadline = time.monotonic() + 120.0  # the first page load on a busy machine
    while not settled() and time.monotonic() < deadline:
        page.wait_for_timeout(500)
    page.screenshot(path=str(artifacts / f"layout_{width}x{height}.png"), timeout=120000)
    assert all(seen["shown"].values()), seen
    canvas, control, left = seen["canvas"], seen["control"], seen["left"]
    assert _disjoint(canvas, control) and _disjoint(canvas, left) and _disjoint(left, control), seen
    assert canvas["w"] >= min_canvas and canvas["h"] >= 0.9 * height, seen
    primary, sec1, sec2 = seen["monitors"]
    assert _area(primary) >= 2 * _area(sec1) and _area(primary) >= 2 * _area(sec2), seen
    assert _disjoint(sec1, sec2) and abs(sec1["y"] - sec2["y"]) < 2, seen  # side by side
    print(f"{width}x{height}: canvas {canvas['w']:.0f} x {canvas['h']:.0f}, primary {primary['w']:.0f} x "
          f"{primary['h']:.0f}, secondaries {sec1['w']:.0f} x {sec1['h']:.0f}")


def test_tooltips_faces_help_page_and_keyboard_shortcuts(workstation, page, artifacts) -> None:
    _, client = workstation
    page.set_viewport_size({"width": 1280, "height": 800})
    camera = face(page, 0, 0)
    camera.wait_for(timeout=60000)
    title = camera.get_attribute("title") or ""
    assert title.startswith("camera select, routing, pan/tilt/zoom") and "Seed: WH-22 a" in title, title
    assert "PDP 4,4" not in title
    styles = page.evaluate("""() => Object.fromEntries(['unlit', 'disabled', 'latched'].map(s => {
        const f = document.querySelector(`.fts-pdp-face[data-state="${s}"]`);
        if (!f) return [s, null];
        const c = getComputedStyle(f);
        return [s, [c.color, c.backgroundColor, c.borderTopStyle, c.borderTopColor, c.opacity]]; }))""")
    assert None not in styles.values() and len({tuple(v) for v in styles.values()}) == 3, styles
    assert styles["disabled"][2] == "dashed" and float(styles["disabled"][4]) < 0.6 <= float(styles["unlit"][4])

    def key(name: str) -> None:
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press(name)

    def on_page(name: str) -> None:
        page.get_by_text(f"page {name}").first.wait_for(timeout=30000)

    key("h")
    on_page("HELP")
    help_box = page.locator(".fts-pdp-help")
    help_box.wait_for(state="visible", timeout=30000)
    assert help_box.locator(".fts-help-shortcut").count() >= 10
    assert help_box.locator('table[data-page="CAMERA"] .fts-help-key').count() == 20
    # The list sits below C&W: with HELP up at 1280 x 800, E-STOP, the PDP's keys and C&W are all still in sight.
    shown = page.evaluate(MEASURE)["shown"]
    assert shown["estop"] and shown["pdp"] and shown["cw"] and shown["ack"], shown
    page.screenshot(path=str(artifacts / "pdp_help_page.png"), timeout=120000)
    key("m")
    on_page("MAIN")
    help_box.wait_for(state="hidden", timeout=30000)  # the list goes with the page (its own update, after the label)

    # Typing in a field never fires a shortcut: a mini-master's number box takes the keys. Escape typed there would
    # have been queued before the C pressed after it, so once the CAMERA page shows, a dozen new states (0.2 s of
    # telemetry) say whether an E-STOP reached the robot.
    click(page.get_by_text("Mini-master LEFT", exact=True))
    field = page.locator("input[inputmode=decimal]:visible").first
    field.wait_for(timeout=30000)
    field.focus()
    page.keyboard.press("Escape")
    page.keyboard.press("h")
    key("c")
    on_page("CAMERA")
    seq = client.wait_for_state().seq
    assert not client.wait_until(lambda s: s.seq > seq + 12, timeout=30.0).estop
    assert page.get_by_text("page CAMERA").count() > 0  # and "h" in the field did not show HELP
    key("m")
    on_page("MAIN")
    key("c")
    on_page("CAMERA")
    key("Escape")
    state = client.wait_until(lambda s: s.estop, timeout=30.0)
    assert state.cw[0].id == "estop"
    client.cmd("reset")
    client.wait_until(lambda s: not s.estop, timeout=30.0)
    key("m")
    on_page("MAIN")
    wait_for(lambda: page.get_by_text(re.compile(r"E-stop:\s*clear")).count() > 0, 30.0, "the panel to show clear")
