"""The PDP as the browser tests reach it on the workstation page: a switch face by row and column, and waiting for
its state (unlit, lit, latched, ...)."""

from __future__ import annotations


def face(page, row: int, col: int):  # noqa: ANN001, ANN201 - playwright types
    return page.locator(f'.fts-pdp-face[data-row="{row}"][data-col="{col}"]')


def wait_state(page, row: int, col: int, state: str) -> None:  # noqa: ANN001
    page.wait_for_function(f"document.querySelector('.fts-pdp-face[data-row=\"{row}\"][data-col=\"{col}\"]')"
                           f".dataset.state === '{state}'", timeout=30000)
