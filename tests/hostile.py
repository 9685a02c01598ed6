"""Hostile values for every field of every verb, input device and station topic (issue 13): valid payloads to
start from, the values to put in their place, and helpers to do it. Shared by tests/test_server/test_fuzz.py
(the robot side's node in memory) and tests/test_integration/test_fuzz_zenoh.py (the robot side over Zenoh)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

VALID: dict[str, dict[str, Any]] = {
    "estop": {"station": "afd"},
    "reset": {"station": "afd"},
    "joint_target": {"joint": "fts_head_pan", "q": 0.1, "station": "afd"},
    "camera_ptz": {"camera": "bay_aft_port", "pan": 10.0, "tilt": 1.0, "fovy": 30.0},
    "light": {"light": "fts_worklight_left", "level": 0.3},
    "video_request": {"cameras": ["fts_head"], "ttl_s": 5.0},
    "discretes": {"discretes": {"direct_drive_enable": True}},
    "mode": {"arm": "fts_left", "mode": "cartesian"},
    "hand_controller": {"arm": "fts_right", "frame": "tool", "camera": "fts_head", "scale": "vernier"},
    "input_source": {"source": "afd/spacemouse", "devices": ["thc", "rhc"]},
    "shaping": {"shaper": "zvd", "freq_hz": 0.5, "auto": False, "zeta": 0.02, "option": "joint"},
    "fly_to": {"position": [-8.0, 0.0, 1.0], "quat": [1.0, 0.0, 0.0, 0.0]},
    "authority": {"station": "afd", "action": "request"},
    "link": {"delay_up_s": 0.5, "delay_down_s": 0.5, "jitter_s": 0.0, "loss": 0.0, "video_bps": 0.0},
    "move_tool": {"arm": "fts_left", "position": [0.0, 0.0, 1.0], "quat": [1.0, 0.0, 0.0, 0.0], "frame": "world",
                  "until_contact": 1.0, "max_speed": 0.05,
                  "comply": {"stiffness": [300.0, 300.0, 1000.0, 30.0, 30.0, 30.0],
                             "damping": [300.0, 300.0, 600.0, 15.0, 15.0, 15.0]}},
    "grasp": {"arm": "fts_left", "object": "oru"},
    "release": {"arm": "fts_left", "object": "oru"},
    "tare": {"sensor": "fts_left"},
    "comply": {"arm": "fts_left", "on": True, "stiffness": [300.0, 300.0, 1000.0, 30.0, 30.0, 30.0],
               "damping": [300.0, 300.0, 600.0, 15.0, 15.0, 15.0]},
}
"""One payload per robot-served verb with every field it takes, each a decodable value."""
VALID_INPUTS: dict[str, dict[str, Any]] = {
    "minimaster/left": {"q": [0.0] * 7, "freeze": False, "grip": "open", "station": "afd", "source": "onscreen"},
    "minimaster/right": {"q": [0.0] * 7, "freeze": True, "grip": "close", "station": "afd", "source": "onscreen"},
    "thc": {"v": [0.0, 0.0, 0.1], "station": "afd", "source": "onscreen"},
    "rhc": {"w": [0.1, 0.0, 0.0], "station": "afd", "source": "onscreen"},
    "rms_joint": {"joint": "rms_wrist_roll", "rate": 0.01, "station": "afd", "source": "onscreen"},
}
VALID_PANEL: dict[str, Any] = {"station": "afd", "page": "main", "switches": [[{"legend": ["CAM"], "state": "lit"}]],
                               "monitors": {"primary": "fts_head", "secondary_1": None}, "master_alarm": False,
                               "seq": 1, "wall_time": 1.7e9}

HUGE = "1" + "0" * 400  # 10**400: beyond the float range and 64 bits, still a JSON integer
# Raw JSON in place of one value: (what, JSON text). The numbers are written raw: json.dumps cannot write 1e400.
NUMBERS = [("an integer too large for a float", HUGE), ("a negative one", "-" + HUGE),
           ("a float literal beyond the range", "1e400")]
OTHERS = [("deep nesting", "[" * 20_000 + "]" * 20_000), ("nesting", "[" * 30 + "0" + "]" * 30),
          ("unicode with control and bidi characters", json.dumps("\u2603\U0001f600\u202e\u0000\n\u00e9")),
          ("a lone surrogate", '"\\ud800"')]
MEGABYTE = json.dumps("\u00e9" * 500_000, ensure_ascii=False)  # 1 MB of UTF-8
ANY_STRING = {("release", ("object",))}
"""Fields where any string is accepted: release lets go of whatever the arm holds, whatever it is called."""
RAW_CONTROL = ("\u0000", "\n", "\u202e")  # must appear escaped in errors and logs, never raw


def leaves(body: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    """Every value in ``body`` with its path: each field, each list item, each dict value."""
    if isinstance(body, dict):
        for key, value in body.items():
            yield from leaves(value, (*path, key))
    elif isinstance(body, list):
        for i, value in enumerate(body):
            yield from leaves(value, (*path, i))
    if path:
        yield path, body


def with_raw(body: dict[str, Any], path: tuple[Any, ...], raw: str) -> bytes:
    """``body`` as JSON with the value at ``path`` replaced by the raw JSON text ``raw``."""
    copy = json.loads(json.dumps(body))
    here = copy
    for step in path[:-1]:
        here = here[step]
    here[path[-1]] = "@@HOSTILE@@"
    return json.dumps(copy).replace('"@@HOSTILE@@"', raw, 1).encode()


def field_name(path: tuple[Any, ...]) -> str:
    """How an error names the value at ``path``: ``q``, ``position[2]``, ``discretes.direct_drive_enable``."""
    out = ""
    for step in path:
        out += f"[{step}]" if isinstance(step, int) else f".{step}" if out else str(step)
    return out


def clean(text: str) -> bool:
    return not any(c in text for c in RAW_CONTROL)


def json_bytes(body: object) -> bytes:
    """``body`` as a JSON payload, for hypothesis strategies' ``.map``. A named function, not a lambda: hypothesis
    describes a lambda by parsing its source with ``ast``, and after the deeply nested payloads of the fuzz tests
    CPython 3.11's AST validator can raise "SystemError: AST constructor recursion depth mismatch" (a CPython
    bug), which hypothesis then reports as the test failing."""
    return json.dumps(body).encode()
