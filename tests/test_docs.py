"""README is the front page and docs/ holds the rest: README stays short with the answer first,
its examples are valid input, every page of docs/ is on both contents lists (README's map and
docs/README.md), their links resolve, and no document names a machine's own paths."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from snake_mj.core import config as cfg
from snake_mj.studies.sweep.spec import load_sweep, points

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
PAGES = sorted((ROOT / "docs").glob("*.md"))
MACHINE_PATH = re.compile(r"(?<![\w.~])/(?:work|root|home|Users|tmp|private|opt/conda)/|site-packages/|\\Users\\")


def _section(text: str, heading: str) -> str:
    return text.split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]


def test_readme_is_short_and_opens_with_the_answer():
    lines = README.splitlines()
    assert len(lines) <= 300, f"README has {len(lines)} lines; longer text belongs in docs/"
    long = [i + 1 for i, line in enumerate(lines) if len(line) > 200]
    assert not long, f"README lines over 200 characters: {long}"
    headings = re.findall(r"^## (.+)$", README, re.M)
    assert headings[0] == "Does the control transfer?", headings
    table = README.index("<!--envelope:variants-->")
    assert README.count("\n", 0, table) < 60, "the envelope's table is not on README's first screen"
    assert re.search(r"!\[[^\]]*\]\(docs/(img|envelope)/[^)]+\.png\)", README), "README's figure"


def test_readme_keeps_the_quickstart_that_ci_runs():
    blocks = re.findall(r"```bash\n(.*?)```", _section(README, "Quickstart"), re.S)
    assert blocks[0].strip() == "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && snake-mj demo"
    assert blocks[1].strip() == ('. .venv/bin/activate && pip install -e ".[test,ray]" && '
                                 "python -m pytest -q -n auto --dist loadfile")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'pip install -q -e ".[test,ray]"' in ci and "\npython -m pytest -q -n auto --dist loadfile" in ci


def test_readme_commands_are_one_line_each_and_name_every_command():
    from snake_mj.cli import build_parser
    sub = build_parser()._subparsers._group_actions[0].choices
    rows = re.findall(r"^\| `snake-mj (\w+)[^`]*` \| (.+) \|$", _section(README, "Commands"), re.M)
    assert {name for name, _ in rows} == set(sub), "README's Commands table and the CLI differ"
    assert all(len(cell) <= 100 for _, cell in rows), "a Commands cell runs long: details go in docs/commands.md"
    run = dict(rows)["run"]
    assert "`simplified`" in run and "--plant mujoco" in run


def test_readme_examples_are_valid_input(tmp_path):
    """The scenario and the sweep file README shows load, validate and give what README says."""
    scenario = re.search(r"<!-- readme-scenario-example -->\s*```toml\n(.*?)```", README, re.S).group(1)
    path = tmp_path / "pair.toml"
    path.write_text(scenario, encoding="utf-8")
    sc = cfg.load(path)
    assert (sc.robot.n_links, sc.mujoco.friction, len(sc.formation.robots)) == (12, "coulomb", 2)
    sweep = re.search(r"<!-- readme-sweep-example -->\s*```toml\n(.*?)```", README, re.S).group(1)
    base = (ROOT / "experiments" / "paper_formation.toml").as_posix()
    assert 'scenario = "experiments/paper_formation.toml"' in sweep
    path = tmp_path / "speed_by_n.toml"
    path.write_text(sweep.replace('"experiments/paper_formation.toml"', f'"{base}"'), encoding="utf-8")
    spec = load_sweep(path)
    assert spec.plants == ("simplified", "mujoco")
    assert len(points(spec)) == 6                       # README: "6 points, both plants"


def test_every_page_of_docs_is_on_both_contents_lists():
    index = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    readme_map = _section(README, "Documentation")
    for page in PAGES:
        if page.name == "README.md":
            continue
        assert f"]({page.name})" in _section(index, "Contents"), f"docs/README.md does not list {page.name}"
        assert f"](docs/{page.name})" in readme_map, f"README's Documentation does not list {page.name}"
    assert "](docs/README.md)" in readme_map


def test_outputs_md_lists_every_recorded_signal_with_its_unit():
    from snake_mj.simulation.record import SIGNALS
    doc = (ROOT / "docs" / "outputs.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| `(\w+)` \| ([^|]+) \|", _section(doc, "timeseries.npz"), re.M)
    assert {name: unit.strip() for name, unit in rows} == {name: unit for name, (unit, _) in SIGNALS.items()}


@pytest.mark.parametrize("path", [ROOT / "README.md", *PAGES], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_links_resolve_and_no_machine_paths(path):
    text = path.read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)\s#]+)(?:#[^)]*)?\)", text):
        if not re.match(r"[a-z]+:", target):
            assert (path.parent / target).exists(), f"{path.name}: link to {target} goes nowhere"
    found = [line for line in text.splitlines() if MACHINE_PATH.search(line)]
    assert not found, f"{path.name} names a machine's own path: {found[:3]}"
