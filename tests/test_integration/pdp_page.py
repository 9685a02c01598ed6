"""The PDP as the browser tests reach it on the workstation page: a switch face by row and column, pressing it, and
waiting for its state (unlit, lit, latched, ...)."""

from __future__ import annotations

# A press in one script turn, so the face cannot be re-rendered between finding and clicking it: the face is in the
# page, has a size, and is what the pointer would hit at its centre (as playwright's click checks); then the events a
# click makes. Playwright's own click also waits for the face to hold still over two animation frames and for the
# renderer to acknowledge real input: on this page (a software-rendered 3-D scene, PDP rows re-rendered as the panel
# changes) that took 2-20 s a click and sometimes timed out after the click was dispatched.
_PRESS = """([row, col]) => {
  const face = document.querySelector(`.fts-pdp-face[data-row="${row}"][data-col="${col}"]`);
  if (!face) return false;
  face.scrollIntoView({block: "nearest", inline: "nearest"});
  const box = face.getBoundingClientRect();
  if (box.width === 0 || box.height === 0) return false;
  const x = box.left + box.width / 2, y = box.top + box.height / 2;
  const hit = document.elementFromPoint(x, y);
  if (!hit || !face.contains(hit)) return false;
  for (const type of ["pointerdown", "mousedown", "pointerup", "mouseup", "click"])
    face.dispatchEvent(new MouseEvent(type, {bubbles: true, cancelable: true, clientX: x, clientY: y, view: window}));
  return true;
}"""


def face(page, row: int, col: int):  # noqa: ANN001, ANN201 - playwright types
    return page.locator(f'.fts-pdp-face[data-row="{row}"][data-col="{col}"]')


_WHY_NOT = """([row, col]) => {
  const face = document.querySelector(`.fts-pdp-face[data-row="${row}"][data-col="${col}"]`);
  if (!face) return "no such face";
  const box = face.getBoundingClientRect();
  const hit = document.elementFromPoint(box.left + box.width / 2, box.top + box.height / 2);
  return `box ${JSON.stringify(box)}, the pointer would hit ${hit ? hit.outerHTML.slice(0, 300) : "nothing"}`;
}"""


def press(page, row: int, col: int) -> None:  # noqa: ANN001
    """Clicks the face at ``row``, ``col`` once it is in the page and would take the pointer."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.wait_for_function(_PRESS, arg=[row, col], polling=50, timeout=30000)
    except PlaywrightTimeout:
        raise AssertionError(f"PDP {row},{col} could not be pressed: {page.evaluate(_WHY_NOT, [row, col])}") from None


def wait_state(page, row: int, col: int, state: str) -> None:  # noqa: ANN001
    page.wait_for_function(f"document.querySelector('.fts-pdp-face[data-row=\"{row}\"][data-col=\"{col}\"]')"
                           f".dataset.state === '{state}'", timeout=30000)
