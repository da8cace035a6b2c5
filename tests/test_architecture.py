"""The package's shape: layers that only point down, small modules, no prints in the library.

Layers (docs/architecture.md), lowest first: core → control, plants (siblings that never
import each other) → simulation → analysis, envs (siblings too) → presentation → studies →
cli. Every import of a snake_mj module, at the top of a file or inside a function, is checked.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "snake_mj"
LAYERS = {"core": 0, "control": 1, "plants": 1, "simulation": 2, "analysis": 3, "envs": 3,
          "presentation": 4, "studies": 5, "cli": 6}
MAX_LINES = 600
MODULES = sorted(p for p in PACKAGE.rglob("*.py"))


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> str | None:
    """The layer of ``snake_mj.<layer>...``; None for the package facade itself."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def imports_of(source: str) -> list[tuple[int, str, int]]:
    """(line, imported snake_mj module, relative level) of every import in ``source``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, 0) for a in node.names if a.name.startswith("snake_mj")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                out.append((node.lineno, node.module or "", node.level))
            elif node.module and node.module.startswith("snake_mj"):
                # `from snake_mj.core import config`: the module imported is snake_mj.core.config
                out += [(node.lineno, f"{node.module}.{a.name}" if node.module.count(".") < 1
                         else node.module, 0) for a in node.names]
    return sorted(out)


def violations(module: str, source: str) -> list[str]:
    """Imports of ``module`` that point up or sideways, or are relative."""
    here = _layer(module)
    bad = []
    for line, target, level in imports_of(source):
        if level:
            bad.append(f"{module}:{line}: relative import (use snake_mj.<layer>...)")
            continue
        there = _layer(target)
        if here is None or there is None or there not in LAYERS:
            continue
        if LAYERS[there] > LAYERS[here]:
            bad.append(f"{module}:{line}: {here} imports {target} ({there} is above it)")
        elif LAYERS[there] == LAYERS[here] and there != here:
            bad.append(f"{module}:{line}: {here} imports its sibling layer: {target}")
    return bad


def test_every_module_is_in_a_layer():
    layers = {_layer(_module(p)) for p in MODULES} - {None}
    assert layers == set(LAYERS), f"modules outside the declared layers: {layers - set(LAYERS)}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_point_down(path):
    assert violations(_module(path), path.read_text(encoding="utf-8")) == []


def test_the_checker_sees_an_upward_import_anywhere():
    """The walk finds imports inside functions, and names each kind of wrong direction."""
    src = ("import numpy\n"
           "def f():\n"
           "    from snake_mj.studies.run import run\n"
           "from snake_mj.plants import make_plant\n"
           "from . import x\n")
    found = violations("snake_mj.control.paper", src)
    assert len(found) == 3
    assert "control imports snake_mj.studies.run" in found[0]
    assert "sibling" in found[1] and "relative" in found[2]
    assert violations("snake_mj.cli", src) == ["snake_mj.cli:5: relative import "
                                               "(use snake_mj.<layer>...)"]
    assert violations("snake_mj.core.config", "from snake_mj import cli\n") != []
    envs = "from snake_mj.envs import load\n"
    assert "sibling" in violations("snake_mj.analysis.metrics", envs)[0]
    assert "above" in violations("snake_mj.simulation.runner", envs)[0]
    assert violations("snake_mj.presentation.rrd", envs) == []


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_modules_are_small_and_say_what_they_own(path):
    source = path.read_text(encoding="utf-8")
    n = source.count("\n")
    assert n <= MAX_LINES, f"{path.relative_to(PACKAGE)}: {n} lines (at most {MAX_LINES})"
    doc = ast.get_docstring(ast.parse(source))
    assert doc, f"{path.relative_to(PACKAGE)}: no module docstring"
    assert doc.count("\n") < 40, f"{path.relative_to(PACKAGE)}: design notes belong in docs/"


@pytest.mark.parametrize("path", [p for p in MODULES if _module(p) != "snake_mj.cli"],
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_the_library_logs_and_only_the_cli_prints(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    prints = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call)
              and isinstance(n.func, ast.Name) and n.func.id == "print"]
    assert not prints, f"{path.relative_to(PACKAGE)}: print() at lines {prints}; use logging"
