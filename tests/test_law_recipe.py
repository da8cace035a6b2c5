"""docs/architecture.md "Changing a law": the new-gain recipe, applied to a copy of the tree,
runs, its gain changes the closed loop and 0 gives the paper's law bit for bit (so the
recipe cannot rot)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"

RUN = """
import json, sys
from snake_mj.core import config
from snake_mj.simulation.runner import simulate
sc = config.load(sys.argv[1])
out = {}
for k in sys.argv[2:]:
    s = sc.replace(**{"gains.k_theta3": float(k)}) if k != "none" else sc
    rec = simulate(s, plant="simplified", duration=1.0)
    out[k] = [rec["theta"][:, 0].tolist(), rec["phi_o"][:, 0].tolist()]
print(json.dumps(out))
"""


def recipe_blocks(text: str) -> list[tuple[str, str, str]]:
    """(path, old, new) of each ```diff block of the section "A new gain"."""
    section = text.split("### A new gain", 1)[1].split("\n### ", 1)[0]
    out = []
    for block in re.findall(r"```diff\n(.*?)```", section, re.S):
        lines = block.splitlines()
        assert lines[0].startswith("--- "), lines[0]
        old = [ln[1:] for ln in lines[1:] if ln[:1] in (" ", "-")]
        new = [ln[1:] for ln in lines[1:] if ln[:1] in (" ", "+")]
        out.append((lines[0][4:].strip(), "\n".join(old), "\n".join(new)))
    return out


def apply(tree: Path, blocks) -> None:
    for path, old, new in blocks:
        f = tree / path
        text = f.read_text(encoding="utf-8")
        if old:
            assert text.count(old + "\n") == 1, f"{path}: the recipe's lines do not occur once"
            text = text.replace(old + "\n", new + "\n")
        else:
            text = text.rstrip("\n") + "\n" + new + "\n"
        f.write_text(text, encoding="utf-8")


def _tracked_copy(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True,
                           text=True).stdout.split("\0")
    for rel in filter(None, files):
        if rel.startswith(("snake_mj/", "tests/", "experiments/paper_")):
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, dest / rel)


def test_the_recipe_has_its_three_edits():
    blocks = recipe_blocks(DOC.read_text(encoding="utf-8"))
    assert [b[0] for b in blocks] == ["snake_mj/core/config.py", "snake_mj/control/guidance.py",
                                      "tests/test_controller.py"]


@pytest.mark.slow
def test_the_new_gain_recipe_applies_runs_and_zero_is_the_old_law(tmp_path):
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout")
    tree = tmp_path / "tree"
    _tracked_copy(tree)
    apply(tree, recipe_blocks(DOC.read_text(encoding="utf-8")))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTEST_ADDOPTS",)}
    env["PYTHONPATH"] = str(tree)
    scenario = str(tree / "experiments" / "paper_single.toml")

    def run(root: Path, *ks: str) -> dict:
        done = subprocess.run([sys.executable, "-c", RUN, scenario, *ks], cwd=root,
                              env=dict(env, PYTHONPATH=str(root)), capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        return json.loads(done.stdout.splitlines()[-1])

    new = run(tree, "0", "20")
    old = run(ROOT, "none")["none"]
    assert new["0"] == old                                 # k_theta3 = 0: the paper's law
    assert not np.array_equal(new["20"][1], old[1])        # the gain acts on φ_o ...
    assert not np.array_equal(new["20"][0], old[0])        # ... and so on the heading
    # the recipe's own test passes in the copy
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "tests/test_controller.py", "-k", "cubic_heading_gain"], cwd=tree,
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and "1 passed" in done.stdout, done.stdout[-3000:]
