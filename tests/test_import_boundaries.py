"""The layering of ARCHITECTURE.md section 2, checked by importing each layer in a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

CASES = [
    ("server.sim", ("zenoh", "viser", "server.protocol", "server.bridge", "workstation_ui", "procedures")),
    ("server.protocol", ("zenoh", "viser", "mujoco", "mink", "server.sim", "workstation_ui")),
    ("server.protocol.client", ("zenoh", "viser", "mujoco", "server.sim")),  # zenoh only once connected
    ("server.bridge", ("zenoh", "viser", "workstation_ui")),
    ("server.app", ("viser", "workstation_ui")),
    ("workstation_ui.model", ("viser", "zenoh", "mujoco", "server.sim", "server.bridge")),
    ("robots", ("mujoco", "numpy", "server", "workstation_ui")),
    # Procedures drive the robot through the contract only, as an operator or a script does.
    ("procedures", ("zenoh", "viser", "mujoco", "mink", "server.sim", "server.bridge", "workstation_ui")),
    ("procedures.service", ("zenoh", "viser", "mujoco", "server.sim", "server.bridge", "workstation_ui")),
]


def loaded_after_import(module: str) -> set[str]:
    code = f"import sys, json, {module}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    return set(json.loads(out.splitlines()[-1]))


@pytest.mark.parametrize(("module", "forbidden"), CASES, ids=[c[0] for c in CASES])
def test_layer_imports_nothing_it_must_not(module: str, forbidden: tuple[str, ...]) -> None:
    loaded = loaded_after_import(module)
    offenders = sorted(name for name in loaded for f in forbidden if name == f or name.startswith(f + "."))
    assert not offenders, f"importing {module} loaded {offenders}"


def test_only_zenoh_bus_imports_zenoh_in_the_protocol_package() -> None:
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    importers = sorted(
        str(p.relative_to(root))
        for p in (root / "server").rglob("*.py")
        if any(line.strip().startswith(("import zenoh", "from zenoh")) for line in p.read_text().splitlines())
    )
    assert importers == ["server/protocol/zenoh_bus.py"]
