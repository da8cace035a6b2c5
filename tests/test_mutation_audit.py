"""experiments/mutation_audit.py cannot rot silently: every mutation still applies to this tree
(its ``old`` text occurs exactly once in its file, as the audit requires, or its transform
changes the file), names an existing file and existing test files of its area, and the names
are unique. Reads files only (the audit itself runs the suite once per mutation: not here).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _audit():
    spec = importlib.util.spec_from_file_location("mutation_audit",
                                                  ROOT / "experiments" / "mutation_audit.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, module)      # dataclasses resolve the module by name
    spec.loader.exec_module(module)
    return module


AUDIT = _audit()
MUTATIONS = AUDIT.MUTATIONS


def test_names_are_unique_and_there_are_analysis_mutations():
    names = [m.name for m in MUTATIONS]
    assert len(names) == len(set(names))
    analysis = [m for m in MUTATIONS if m.area in ("calibration", "envelope", "sweep", "envs")]
    assert len(analysis) >= 12


@pytest.mark.parametrize("m", MUTATIONS, ids=[m.name for m in MUTATIONS])
def test_every_mutation_still_applies(m):
    path = ROOT / m.path
    assert path.is_file(), f"{m.name}: {m.path} is gone: update the audit"
    text = path.read_text(encoding="utf-8")
    if m.transform is None:
        assert m.old and m.old != m.new
        assert text.count(m.old) == 1, (f"{m.name}: {m.old!r} occurs {text.count(m.old)} times "
                                        f"in {m.path} (the audit needs it once): update the audit")
        assert "\n" not in m.old.strip("\n") and "\n" not in m.new, f"{m.name}: not one line"
    mutated = m.apply(text)                      # raises where it would not apply
    assert mutated != text
    for t in m.tests:
        assert (ROOT / t).exists(), f"{m.name}: its test path {t} is gone"
