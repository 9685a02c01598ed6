"""Screenshots of the scene for the docs (issue 20 item 2): the whole page at 1600x1000 and each monitor's picture.

The browser test of the scene (``test_browser_scene.py``) takes the AFTER set on its page; run as a script it starts
the embedded default itself and takes a set under any tag (the BEFORE set was taken this way from the code before the
scene's visuals):

    MUJOCO_GL=egl .venv/bin/python -m tests.test_integration.scene_shots before
"""

from __future__ import annotations

import base64
import io
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IMAGES = ROOT / "docs" / "images"
VIEWPORT = {"width": 1600, "height": 1000}
MONITORS = ("primary", "sec1", "sec2")


def _small_png(png: bytes, path: Path, colours: int = 192) -> None:
    """Writes a screenshot as a palette PNG: a tenth of the bytes of the full-colour one, legible still."""
    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    image.quantize(colors=colours, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def wait_for_video(page, timeout_ms: float = 60000) -> None:  # noqa: ANN001 - a playwright Page
    """Until every monitor's caption says a frame arrived (so the pictures are not the NO CAMERA blanks)."""
    page.wait_for_function(
        "() => (document.body.innerText.match(/frame age/g) || []).length >= 3", timeout=timeout_ms)


def save_shots(page, tag: str, out: Path = IMAGES) -> list[Path]:  # noqa: ANN001
    """The page and each monitor's picture as ``scene-<tag>-page.png`` and ``scene-<tag>-<monitor>.png``."""
    out.mkdir(parents=True, exist_ok=True)
    wait_for_video(page)
    page.wait_for_timeout(2500)  # the 3-D scene's meshes arrive after the GUI; let it settle
    paths = [out / f"scene-{tag}-page.png"]
    _small_png(page.screenshot(), paths[0])
    # The pictures themselves (the robot side's JPEGs as the page holds them): an element screenshot would wait for
    # a still element, and a monitor's picture changes 15 times a second; SEC 2 may also lie below the fold.
    pictures = page.evaluate(_PICTURES)
    for name, data in zip(MONITORS, pictures, strict=True):
        path = out / f"scene-{tag}-{name}.png"
        _small_png(base64.b64decode(data), path, colours=256)
        paths.append(path)
    return paths


_PICTURES = """async () => {
  const out = [];
  for (const img of [...document.querySelectorAll('img[src^="blob:"]')].slice(0, 3)) {
    const bytes = new Uint8Array(await (await fetch(img.src)).arrayBuffer());
    let text = "";
    for (const b of bytes) text += String.fromCharCode(b);
    out.push(btoa(text));
  }
  return out;
}"""


def main(argv: list[str]) -> int:
    tag = argv[0] if argv else "before"
    if not re.fullmatch(r"[a-z0-9-]+", tag):
        print(f"tag {tag!r}: lower-case letters, digits and '-' only", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    from server.protocol.client import Client
    from tests.conftest import free_port
    from tests.test_integration.conftest import CHROMIUM, CHROMIUM_ARGS
    from tests.test_integration.procs import EMBEDDED, running

    endpoint, port = f"tcp/127.0.0.1:{free_port()}", free_port()
    log = Path("/tmp") / f"scene-shots-{port}.log"
    with running([*EMBEDDED, "--port", str(port), "--zenoh-listen", endpoint], log), \
            Client(connect=[endpoint], timeout=3.0) as client:
        client.wait_for_state(timeout=60.0)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(f"http://127.0.0.1:{port}", wait_until="load")
            for path in save_shots(page, tag):
                print(path.relative_to(ROOT), path.stat().st_size)
            browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
