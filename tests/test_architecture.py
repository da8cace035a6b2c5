"""The package's shape: layers that only point down, small modules, no prints in the library.

Layers (the table of docs/architecture.md, checked here against LAYERS and the package),
lowest first: core → control, plants (siblings that never import each other) → simulation →
analysis → presentation → studies, envs (siblings too) → cli. Every import of a snake_mj
module, at the top of a file or inside a function, is checked.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "snake_mj"
ARCHITECTURE = PACKAGE.parent / "docs" / "architecture.md"
LAYERS = {"core": 0, "control": 1, "plants": 1, "simulation": 2, "analysis": 3,
          "presentation": 4, "studies": 5, "envs": 5, "cli": 6}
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


def layer_table(text: str) -> dict[str, tuple[int, str]]:
    """{layer: (number, package)} of the table under "## Layers" in ``text``."""
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\|\s*(\d+)\s*\|\s*(\w+)\s*\|\s*`([\w.]+)`\s*\|", line)
        if m:
            assert m.group(2) not in rows, f"layer {m.group(2)} twice in the table"
            rows[m.group(2)] = (int(m.group(1)), m.group(3))
    return rows


def test_the_one_layer_table_is_the_layers_and_the_packages():
    """docs/architecture.md's table names each layer of LAYERS at its number, as the package
    snake_mj.<layer>, and every package of snake_mj/; README's map of docs/ and docs/README.md's
    "What is where" only point there, and a package docstring that names its layer names this one."""
    table = layer_table(ARCHITECTURE.read_text(encoding="utf-8"))
    assert {k: n for k, (n, _) in table.items()} == LAYERS
    assert all(pkg == f"snake_mj.{k}" for k, (_, pkg) in table.items()), table
    packages = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert packages == set(table), f"packages {sorted(packages ^ set(table))} not in both"
    readme = (PACKAGE.parent / "README.md").read_text(encoding="utf-8")
    index = (PACKAGE.parent / "docs" / "README.md").read_text(encoding="utf-8")
    for name, where, link in (("README's Documentation", readme.split("\n## Documentation\n", 1)[1], "docs/architecture.md"),
                              ("docs/README.md's What is where", index.split("\n## What is where\n", 1)[1], "architecture.md")):
        where = where.split("\n## ", 1)[0]
        assert link in where, name
        assert not re.search(r"^\|\s*(\d+\s*\|\s*)?(" + "|".join(LAYERS) + r")\s*\|", where, re.M | re.I), \
            f"{name} holds a layer table again"
    assert "docs/architecture.md" in ast.get_docstring(ast.parse((PACKAGE / "__init__.py").read_text()))
    for name in packages:
        doc = ast.get_docstring(ast.parse((PACKAGE / name / "__init__.py").read_text(encoding="utf-8")))
        said = re.match(r"Layer (\d+), (\w+):", doc or "")
        if said:
            assert (int(said.group(1)), said.group(2)) == (LAYERS[name], name), f"snake_mj.{name}: {said.group(0)}"


def test_the_layer_table_parser_reads_rows_and_skips_the_rest():
    text = ("# A\n\n## Layers\n\n| # | layer | package | owns |\n|---|---|---|---|\n"
            "| 0 | core | `snake_mj.core` | x |\n| 1 | control | `snake_mj.control` | y \\| z |\n"
            "\n## Next\n\n| 2 | studies | `snake_mj.studies` | not this table |\n")
    assert layer_table(text) == {"core": (0, "snake_mj.core"), "control": (1, "snake_mj.control")}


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
    assert "sibling" in violations("snake_mj.studies.run", envs)[0]
    assert "above" in violations("snake_mj.presentation.rrd", envs)[0]
    assert violations("snake_mj.cli", envs) == []
    assert violations("snake_mj.envs.pixels", "from snake_mj.presentation.video import scene\n") == []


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
