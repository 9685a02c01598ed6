"""The workstation page as the browser tests reach it: clicking a control, a PDP switch face by row and column,
pressing it, and waiting for its state (unlit, lit, latched, ...)."""

from __future__ import annotations

import time

# A click in one script turn, so the element cannot be re-rendered between finding and clicking it: it has a size and
# is what the pointer would hit at its centre (as playwright's click checks); then the events a click makes.
# Playwright's own click also waits for the element to hold still over two animation frames and for the renderer to
# acknowledge real input: on this page (a software-rendered 3-D scene, PDP rows re-rendered as the panel changes)
# that took 2-20 s a click and at times timed out after the click was dispatched.
_CLICK = """el => {
  el.scrollIntoView({block: "nearest", inline: "nearest"});
  const box = el.getBoundingClientRect();
  if (box.width === 0 || box.height === 0) return "it has no size";
  const x = box.left + box.width / 2, y = box.top + box.height / 2;
  const hit = document.elementFromPoint(x, y);
  if (!hit || !el.contains(hit)) return `the pointer would hit ${hit ? hit.outerHTML.slice(0, 300) : "nothing"}`;
  for (const type of ["pointerdown", "mousedown", "pointerup", "mouseup", "click"])
    el.dispatchEvent(new MouseEvent(type, {bubbles: true, cancelable: true, clientX: x, clientY: y, view: window}));
  return "";
}"""


def click(locator, timeout_s: float = 30.0) -> None:  # noqa: ANN001 - a playwright Locator
    """Clicks ``locator``'s element once it is in the page and would take the pointer."""
    deadline = time.monotonic() + timeout_s
    while True:
        why_not = locator.evaluate(_CLICK, timeout=timeout_s * 1000)
        if not why_not:
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"{locator} could not be clicked: {why_not}")
        time.sleep(0.05)


def face(page, row: int, col: int):  # noqa: ANN001, ANN201 - playwright types
    return page.locator(f'.fts-pdp-face[data-row="{row}"][data-col="{col}"]')


def press(page, row: int, col: int) -> None:  # noqa: ANN001
    click(face(page, row, col))


def wait_state(page, row: int, col: int, state: str) -> None:  # noqa: ANN001
    page.wait_for_function(f"document.querySelector('.fts-pdp-face[data-row=\"{row}\"][data-col=\"{col}\"]')"
                           f".dataset.state === '{state}'", timeout=30000)
