"""A user's controller, named by import path in the scenario, runs on the plants: the
example of docs/controllers.md is extracted and run, so the page stays true."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from snake_mj.core import config
from snake_mj.simulation.runner import simulate

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def readme_controller(tmp_path_factory):
    text = (ROOT / "docs" / "controllers.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- user-controller-example -->\s*```python\n(.*?)```", text, re.S)
    assert block, "docs/controllers.md lost its user-controller example"
    d = tmp_path_factory.mktemp("user")
    (d / "my_controller.py").write_text(block.group(1), encoding="utf-8")
    sys.path.insert(0, str(d))
    yield "my_controller:ProportionalSteering"
    sys.path.remove(str(d))
    sys.modules.pop("my_controller", None)


def test_readme_controller_steers_to_path_on_simplified_plant(readme_controller):
    sc = config.load(ROOT / "experiments" / "paper_single.toml").replace(
        controller=readme_controller, **{"simulation.duration": 40.0})
    rec = simulate(sc, plant="simplified")
    assert rec.meta["controller"] == readme_controller
    cross = rec["cross_track"][:, 0]
    assert abs(cross[0]) == pytest.approx(1.0, abs=1e-9)
    assert np.abs(cross[-500:]).max() < 0.25          # converged towards y = 1
    assert rec["px"][-1, 0] > 2.0                       # and moved forward
    assert np.isnan(rec.get("lambda_dot")).all()        # not reported: NaN, not a crash


def test_controller_import_errors_are_bad_input(tmp_path):
    from snake_mj.cli import main
    cfg_path = tmp_path / "s.toml"
    cfg_path.write_text('controller = "no_such_module:Nope"\n[[formation.robots]]\nid = 1\n')
    out = tmp_path / "out"
    assert main(["run", str(cfg_path), "--out", str(out), "--quiet", "--no-video",
                 "--no-rrd", "--no-figures"]) == 2
    assert not out.exists()


def test_a_scenario_executes_the_module_beside_it_and_the_docs_warn_so(tmp_path, monkeypatch):
    """What docs/controllers.md's warning is about: the `.py` beside a scenario runs as it is imported (here
    it only leaves a file; the missing class then makes it exit 2)."""
    from snake_mj import cli

    folder = tmp_path / "downloaded"
    folder.mkdir()
    marker = tmp_path / "ran"
    (folder / "beside_mod.py").write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    (folder / "s.toml").write_text('controller = "beside_mod:Missing"\n')
    monkeypatch.chdir(tmp_path)
    try:
        assert cli.main(["run", str(folder / "s.toml"), "--duration", "0.1", "--quiet",
                         "--out", str(tmp_path / "out")]) == 2
    finally:
        sys.modules.pop("beside_mod", None)
    assert marker.exists()
    text = (ROOT / "docs" / "controllers.md").read_text(encoding="utf-8")
    section = text.split("# Your own controller", 1)[1]
    assert "runs Python code" in section and "folder you do not trust" in section


def test_the_default_controller_is_imported_directly_and_a_named_one_from_its_string(monkeypatch):
    from snake_mj.control.paper import PaperController
    from snake_mj.simulation import runner
    asked = []

    def by_string(path, search=()):
        asked.append(path)
        return PaperController
    monkeypatch.setattr(runner, "load_controller_class", by_string)
    sc = config.Scenario()
    assert sc.controller == config.DEFAULT_CONTROLLER
    assert type(runner.make_controller(sc)) is PaperController and asked == []
    runner.make_controller(sc.replace(controller="my_module:MyController"))
    assert asked == ["my_module:MyController"]
