"""The physics numbers of README and docs/ are the ones this tree produces.

The file that is a number's home (README.md or a page of docs/, mostly docs/transfer.md) marks
it as ``<!--n:KEY-->TEXT<!--/n-->``; ``experiments/readme_numbers.py`` computes every KEY from
deterministic runs and writes ``docs/readme_numbers.json``. The fast tests hold every document
to the JSON; the slow one re-runs the script and holds the JSON (and so the documents) to what
the tree gives, to the printed precision.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("readme_numbers",
                                                  ROOT / "experiments" / "readme_numbers.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


rn = _script()


def test_every_marked_number_is_the_committed_result():
    texts = rn.read_documents()
    assert "README.md" in texts and "docs/transfer.md" in texts
    facts = rn.load_results()
    assert rn.check_documents(texts, facts) == []
    marked = rn.all_marks(texts)
    assert len(marked) >= 50, "the documents lost their marked numbers"
    assert set(marked) == set(facts), "a fact no document quotes, or a mark with no fact"


def test_a_changed_number_is_caught_in_the_file_that_holds_it():
    texts = rn.read_documents()
    facts = rn.load_results()
    home = [n for n, t in texts.items() if "<!--n:transfer.lambda_dot.mujoco-->" in t]
    assert home == ["docs/transfer.md"]
    changed = dict(texts)
    changed[home[0]] = texts[home[0]].replace("<!--n:transfer.lambda_dot.mujoco-->",
                                              "<!--n:transfer.lambda_dot.mujoco-->7", 1)
    problems = rn.check_documents(changed, facts)
    assert len(problems) == 1 and "transfer.lambda_dot.mujoco" in problems[0]
    assert problems[0].startswith("docs/transfer.md ")
    unknown = dict(texts, **{"README.md": texts["README.md"] + "\n<!--n:no.such.fact-->1<!--/n-->\n"})
    assert any("no.such.fact" in p and p.startswith("README.md") for p in rn.check_documents(unknown, facts))


def test_rewrite_puts_the_results_into_the_marks():
    text = "speed <!--n:a-->0.1<!--/n--> m/s, table <!--n:b-->\n| x |\n<!--/n--> <!--n:c-->k<!--/n-->"
    facts = {"a": {"text": "0.2"}, "b": {"text": "\n| y |\n"}}
    out = rn.rewrite_readme(text, facts)
    assert out == "speed <!--n:a-->0.2<!--/n--> m/s, table <!--n:b-->\n| y |\n<!--/n--> <!--n:c-->k<!--/n-->"
    assert rn.check_readme(out, facts) == ["README marks 'c', which docs/readme_numbers.json does not have"]


@pytest.mark.slow
def test_the_tree_still_produces_the_committed_numbers():
    committed = rn.load_results()
    now = rn.compute()
    assert set(now) == set(committed)
    stale = {k: (committed[k]["text"], now[k]["text"]) for k in now
             if now[k]["text"] != committed[k]["text"]}
    assert not stale, ("numbers this tree no longer gives (committed, now); re-run "
                       f"python experiments/readme_numbers.py --readme: {stale}")
