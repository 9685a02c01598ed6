"""Voice and typed commands on the embedded workstation over Zenoh, one workstation for the module (issue 21 item 5):
a command typed on the page's command line routes a camera to a monitor (its meaning shown before it is sent, its
reply in the log and handed to the browser's speech synthesis); then the whole spoken path without a microphone:
espeak-ng WAVs -> pocketsphinx with the language's JSGF -> the station's ``say`` verb -> the robot, with the
recognition rate printed."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from server.protocol import messages as m
from server.protocol.client import Client
from tests.test_integration.pdp_page import click, face
from tests.test_integration.procs import wait_for
from voice import cli
from voice.language import Language
from voice.vocabulary import Vocabulary

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]

SPOKEN = [  # a dozen commands; what each must do once recognised and run
    "camera two bay aft port",
    "freeze left",
    "lights work light right off",
    "close right hand",
    "rms elbow pitch minus five degrees",
    "mode rms orbiter unloaded",
    "monitor three head",
    "pan aft port left twenty degrees",
    "take authority",
    "flex right elbow ten degrees",
    "rotate left wrist clockwise",
    "all stop",
]


# Typed in one script turn, as pdp_page.click clicks: playwright's fill waits for the box to hold still, and on a
# loaded machine the panel re-renders often enough that it timed out. React hears the native setter's input event.
_TYPE = """(el, text) => {
  Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set.call(el, text);
  el.dispatchEvent(new Event("input", {bubbles: true}));
}"""


def type_into(box, text: str) -> None:  # noqa: ANN001 - a playwright Locator
    box.evaluate(_TYPE, text, timeout=60000)


def shows(page, text: str) -> None:  # noqa: ANN001
    page.wait_for_function("t => document.body.innerText.includes(t)", arg=text, timeout=90000)


def monitor_label(page, index: int):  # noqa: ANN001, ANN201 - playwright types
    # viser draws an image element's label just above the picture (tests/test_integration/test_browser.py).
    return page.locator('img[src^="blob:"]').nth(index).locator("xpath=../preceding-sibling::*[1]")


def test_a_typed_command_shows_its_meaning_then_routes_the_camera(workstation, page) -> None:  # noqa: ANN001
    from playwright.sync_api import expect

    face(page, 0, 0).wait_for(timeout=60000)  # a loaded machine takes a while to serve the first page
    # viser's label is not tied to its text box (Mantine gives the input its own id): the first input after it.
    box = page.locator('label:text-is("Say")').locator("xpath=following::input[1]")
    box.wait_for(timeout=60000)
    type_into(box, "flex right elbow 10 degrees")
    shows(page, "flex right elbow 10 degrees (waits for execute)")
    type_into(box, "camera two bay aft port")
    shows(page, "monitor two aft port")  # the preview (the camera by its shortest name): nothing else says it yet
    click(page.get_by_role("button", name="SAY"))
    expect(monitor_label(page, 1)).to_have_text("AFT P", timeout=60000)  # SEC 1 shows the bay camera now
    page.wait_for_function("(window.ftsSpoken || []).includes('monitor two aft port')", timeout=60000)
    expect(box).to_have_value("", timeout=10000)


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is installed by .ci/system-deps.sh --browser")
def test_spoken_commands_are_recognised_and_run_on_the_robot(workstation, tmp_path: Path) -> None:  # noqa: ANN001
    from voice.speech import Recogniser, read_wav, synthesize

    client: Client = workstation[1]
    info = client.info()
    language = Language(Vocabulary.of(info))
    recogniser = Recogniser(language, tmp_path)
    heard: list[str] = []
    t0 = time.perf_counter()
    for i, text in enumerate(SPOKEN):
        heard.append(recogniser.decode(read_wav(synthesize(text, tmp_path / f"{i:02d}.wav"))))
    decode_s = (time.perf_counter() - t0) / len(SPOKEN)
    right = [h == t for h, t in zip(heard, SPOKEN, strict=True)]
    print(f"\nrecognised {sum(right)} of {len(SPOKEN)} ({100 * sum(right) / len(SPOKEN):.0f} %), "
          f"{decode_s:.2f} s an utterance (synthesis and decoding)")
    for h, t in zip(heard, SPOKEN, strict=True):
        print(f"  {'ok ' if h == t else 'MISS'} {t!r} -> {h!r}")

    lines: list[str] = []
    codes = {}
    logged: list[m.CommandLogEntry] = []  # the station's replies, as another station hears them (item 4)
    sub = client.on_command_log(lambda e: logged.append(e) if e.verb == "voice" else None)
    for text, got in zip(SPOKEN, heard, strict=True):
        if got == text:
            codes[text] = cli.say(client, "afd", got, execute=True, max_seconds=30.0, out=lines.append)
    print("\n".join(f"  | {line}" for line in lines))
    # Every reply the script printed is on fts/log/cmd too, as a voice entry of station afd.
    wait_for(lambda: set(lines) <= {e.args["reply"] for e in logged if e.args}, 10.0, "each reply on log/cmd")
    sub.close()
    assert lines and all(e.station == "afd" for e in logged)
    state = client.wait_for_state()
    if "camera two bay aft port" in codes:
        wait_for(lambda: _panel_monitor(client, "secondary_1") == "bay_aft_port", 10.0, "SEC 1 to show the bay camera")
    if "lights work light right off" in codes:
        assert client.wait_until(lambda s: s.lights.get("fts_worklight_right") == 0.0, 10.0)
    if "all stop" in codes:
        assert client.wait_until(lambda s: s.estop, 10.0)
        assert codes["all stop"] == 0
    assert all(code == 0 for text, code in codes.items() if text != "take authority"), codes
    assert state is not None
    assert sum(right) >= 0.9 * len(SPOKEN), heard  # the goal; 12 of 12 measured (docs/voice.md)


def _panel_monitor(client: Client, monitor: str) -> str | None:
    raw = client.bus.request("fts/station/afd/health", b"", 3.0)
    import json

    return json.loads(raw)["monitors"].get(monitor)
