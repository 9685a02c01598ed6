"""The layering of docs/architecture.md ("Layers and what may import what"), checked two ways:

- importing each layer in a fresh interpreter loads nothing it must not (what a process really pays);
- a walk of every first-party module's syntax tree finds every import, deferred ones inside functions and
  ``if TYPE_CHECKING:`` ones included, and checks them against :data:`RULES` (one table, the same rules the
  document lists) and for import cycles inside each package.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("server", "workstation_ui", "procedures", "devices", "recording", "experiments", "voice", "robots",
            "fts_workstation")
"""The first-party packages, lowest first; ``fts_workstation`` is the composition root above the rest."""

CASES = [
    ("server.sim", ("zenoh", "viser", "server.protocol", "server.bridge", "workstation_ui", "procedures")),
    ("server.protocol", ("zenoh", "viser", "mujoco", "mink", "server.sim", "workstation_ui")),
    ("server.protocol.client", ("zenoh", "viser", "mujoco", "server.sim")),  # zenoh only once connected
    ("server.bridge", ("zenoh", "viser", "workstation_ui", "procedures")),
    ("server.app", ("viser", "workstation_ui", "procedures", "fts_workstation")),
    ("workstation_ui.model", ("viser", "zenoh", "mujoco", "server.sim", "server.bridge")),
    ("robots", ("mujoco", "numpy", "server", "workstation_ui")),
    # Procedures drive the robot through the contract only, as an operator or a script does.
    ("procedures", ("zenoh", "viser", "mujoco", "mink", "server.sim", "server.bridge", "workstation_ui")),
    ("procedures.service", ("zenoh", "viser", "mujoco", "server.sim", "server.bridge", "workstation_ui")),
    # A device driver is a client of the contract: it loads no sim, no station, and no Zenoh until connected.
    ("devices.cli", ("zenoh", "viser", "mujoco", "mink", "server.sim", "server.bridge", "workstation_ui")),
    # The run metrics are pure, so a station's model computes them live; the recorder loads MuJoCo only to derive.
    ("recording.metrics", ("zenoh", "viser", "mujoco", "foxglove", "mcap", "server.sim", "workstation_ui")),
    ("recording.recorder", ("zenoh", "viser", "mujoco", "server.sim", "workstation_ui")),
    # An experiment's book is pure: the station's model runs a session with it, a report reads one without a bus.
    ("experiments.session", ("zenoh", "viser", "mujoco", "matplotlib", "server.sim", "workstation_ui")),
    ("experiments.cli", ("zenoh", "viser", "mujoco", "matplotlib", "server.sim", "workstation_ui")),
    # The command language is pure: the station's model compiles sentences with it, fts-client listens with it.
    ("voice.executor", ("zenoh", "viser", "mujoco", "pocketsphinx", "server.sim", "workstation_ui")),
    ("voice.cli", ("zenoh", "viser", "mujoco", "pocketsphinx", "lark", "server.sim", "workstation_ui")),
]


def loaded_after_import(module: str) -> set[str]:
    code = f"import sys, json, {module}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=ROOT).stdout
    return set(json.loads(out.splitlines()[-1]))


@pytest.mark.parametrize(("module", "forbidden"), CASES, ids=[c[0] for c in CASES])
def test_layer_imports_nothing_it_must_not(module: str, forbidden: tuple[str, ...]) -> None:
    loaded = loaded_after_import(module)
    offenders = sorted(name for name in loaded for f in forbidden if name == f or name.startswith(f + "."))
    assert not offenders, f"importing {module} loaded {offenders}"


def test_only_zenoh_bus_imports_zenoh_in_the_protocol_package() -> None:
    importers = sorted(
        str(p.relative_to(ROOT))
        for p in (ROOT / "server").rglob("*.py")
        if any(line.strip().startswith(("import zenoh", "from zenoh")) for line in p.read_text().splitlines())
    )
    assert importers == ["server/protocol/zenoh_bus.py"]


# --- the import graph ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rule:
    """What the modules under ``importer`` may not import.

    Attributes:
        importer: A module or package (its submodules included).
        forbidden: Modules or packages it must not import, at any depth.
        first_party_only: If set, the only first-party packages it may import besides its own.
        why: The reason, as docs/architecture.md gives it.
        except_in: Modules under ``importer`` the rule does not bind.
    """

    importer: str
    forbidden: tuple[str, ...] = ()
    first_party_only: tuple[str, ...] | None = None
    why: str = ""
    except_in: tuple[str, ...] = ()


ABOVE_SERVER = ("workstation_ui", "procedures", "devices", "recording", "experiments", "voice", "fts_workstation")
RULES = [
    Rule("robots", forbidden=("server", *ABOVE_SERVER), why="model data and a standard-library loader"),
    Rule("server", forbidden=ABOVE_SERVER, why="no package imports a layer above it"),
    Rule("server.threads", forbidden=("server", "robots", "numpy", "mujoco", "zenoh", "viser"),
         why="standard library only, so any layer may use it"),
    Rule("server.sim", forbidden=("server.protocol", "server.bridge", "server.link", "server.app", "zenoh", "viser"),
         why="the pure core knows no contract, bus or link"),
    Rule("server.protocol", forbidden=("server.sim", "server.bridge", "server.link", "server.app", "mujoco", "mink",
                                       "viser"),
         why="the contract stands alone: clients load it without the sim"),
    Rule("server.link", forbidden=("server.sim", "server.bridge", "server.app", "mujoco", "viser"),
         why="the link wraps a bus and knows no sim"),
    Rule("server.bridge", forbidden=("server.app", "viser"), why="the runtime drives the bridge"),
    Rule("server.app", forbidden=("viser",), why="the robot side serves no web page"),
    Rule("procedures", first_party_only=("server.protocol", "server.threads"),
         forbidden=("mujoco", "mink", "zenoh", "viser"),
         why="procedures drive the robot through the contract only, as an operator or a script does"),
    Rule("devices", first_party_only=("server.protocol", "server.threads"),
         forbidden=("mujoco", "mink", "zenoh", "viser"),
         why="device drivers reach the robot through the contract only, as any client does"),
    Rule("", forbidden=("devices",), except_in=("devices", "fts_workstation"),
         why="only the composition root (the fts-client entry point) imports the device drivers"),
    Rule("recording", first_party_only=("server.protocol", "server.threads", "robots"),
         forbidden=("zenoh", "viser"),
         why="a recorder, a player and the metrics are bus clients: they see what any client sees"),
    Rule("recording.metrics", forbidden=("mujoco", "foxglove", "mcap", "numpy"),
         why="pure: the station's model computes the run metrics live from the same code"),
    Rule("recording.model", forbidden=("mujoco", "foxglove", "mcap", "numpy"), why="the shared vocabulary, pure"),
    Rule("experiments", first_party_only=("server.protocol", "server.threads"),
         forbidden=("zenoh", "viser", "mujoco", "mink"),
         why="an experiment is a bus client and a session's book: the station's model and fts-client share it"),
    Rule("", forbidden=("experiments",), except_in=("experiments", "workstation_ui.model", "fts_workstation"),
         why="only the station's model and the composition root import experiments (the views go through the model)",),
    Rule("voice", first_party_only=("server.protocol", "server.threads"),
         forbidden=("zenoh", "viser", "mujoco", "mink"),
         why="a sentence becomes bus commands through the contract only; the station's model and fts-client share it"),
    Rule("", forbidden=("voice",), except_in=("voice", "workstation_ui.model", "fts_workstation"),
         why="only the station's model and the composition root import voice (the views go through the model)"),
    Rule("workstation_ui", forbidden=("fts_workstation", "server.app"),
         why="a station reaches the robot side through the bus only"),
    Rule("workstation_ui.model", forbidden=("server.sim", "server.bridge", "server.link", "procedures", "mujoco",
                                            "zenoh", "viser", "foxglove", "mcap"),
         why="pure station logic: testable without a sim, a bus or a browser"),
    Rule("workstation_ui.views", forbidden=("server.sim", "server.bridge", "server.link", "procedures", "zenoh"),
         why="thin viser bindings over the model"),
    Rule("", forbidden=("zenoh",), except_in=("server.protocol.zenoh_bus",),
         why="only server/protocol/zenoh_bus.py imports zenoh"),
    Rule("", forbidden=("viser",), except_in=("workstation_ui",), why="only the station serves a web page"),
]
"""Every rule of docs/architecture.md, "Layers and what may import what". (``fts_workstation``, the
composition root, may import anything.)"""


def under(name: str, prefix: str) -> bool:
    return prefix == "" or name == prefix or name.startswith(prefix + ".")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def first_party_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports_of(module: str, path: Path) -> set[str]:
    """Every module ``module`` imports anywhere in its file (top level, functions, ``TYPE_CHECKING``): for
    ``from X import Y``, ``X.Y`` when that is a first-party module, else ``X``."""
    modules = first_party_modules()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            for alias in node.names:
                full = f"{source}.{alias.name}"
                out.add(full if full in modules else source)
    return out


@cache
def import_graph() -> dict[str, frozenset[str]]:
    return {m: frozenset(imports_of(m, p)) for m, p in first_party_modules().items()}


def test_the_walk_sees_every_package_and_deferred_and_type_checking_imports(tmp_path: Path) -> None:
    graph = import_graph()
    assert {m.partition(".")[0] for m in graph} == set(PACKAGES)
    assert "fts_workstation.robot" in graph["fts_workstation.cli"], "an import inside a function"
    assert "mujoco" in graph["robots"], "robots imports mujoco lazily, inside a function"
    source = tmp_path / "station.py"
    source.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .pdp import Pdp\n"
                      "def f():\n    from ..views import panel\n    import zenoh\n")
    assert imports_of("workstation_ui.model.station", source) == {
        "typing", "workstation_ui.model.pdp", "workstation_ui.views.panel", "zenoh"}


def violations(rule: Rule) -> list[str]:
    out = []
    for module, targets in sorted(import_graph().items()):
        if not under(module, rule.importer) or any(under(module, e) for e in rule.except_in):
            continue
        own = module.partition(".")[0]
        for target in sorted(targets):
            if any(under(target, f) for f in rule.forbidden):
                out.append(f"{module} imports {target}")
            elif (rule.first_party_only is not None and target.partition(".")[0] in PACKAGES
                  and not under(target, own) and not any(under(target, a) for a in rule.first_party_only)):
                out.append(f"{module} imports {target} (only {', '.join(rule.first_party_only)} allowed)")
    return out


@pytest.mark.parametrize("rule", RULES, ids=[f"{r.importer or '*'}-{r.why[:30]}" for r in RULES])
def test_every_layer_rule_holds_for_every_import(rule: Rule) -> None:
    assert not violations(rule), f"{rule.why}:\n" + "\n".join(violations(rule))


def test_a_broken_rule_is_found() -> None:
    graph = dict(import_graph())
    assert violations(Rule("server.sim", forbidden=("mujoco",))), "server.sim imports mujoco: a rule against it fails"
    assert graph["server.app"] and not violations(Rule("server.app", forbidden=("procedures",)))


def cycles(graph: dict[str, frozenset[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (or a module importing itself): each is
    an import cycle (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, edges = work[-1]
            for w in edges:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    component = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        component.append(w)
                        if w == v:
                            break
                    if len(component) > 1 or v in graph[v]:
                        found.append(sorted(component))
    return found


def test_the_cycle_finder_finds_a_circle_and_only_that() -> None:
    graph = {"a": frozenset({"b"}), "b": frozenset({"c"}), "c": frozenset({"a"}), "d": frozenset({"a"}),
             "e": frozenset({"e"})}
    assert sorted(cycles(graph)) == [["a", "b", "c"], ["e"]]


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycle_inside_a_package(package: str) -> None:
    inside = {m: frozenset(t for t in ts if under(t, package)) for m, ts in import_graph().items()
              if under(m, package)}
    found = cycles(inside)
    assert not found, f"import cycles in {package}: " + "; ".join(" <-> ".join(c) for c in found)
