"""experiments/learned/train.py: a tiny ARS run saves a loadable policy and the full table."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location(
        "learned_train", ROOT / "experiments" / "learned" / "train.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod           # the 2-process pool pickles its functions by name
    spec.loader.exec_module(mod)
    return mod


def test_linear_policy_maps_features_to_bounded_actions():
    mod = _module()
    theta = np.zeros(mod.N_PARAMS)
    theta[1] = -10.0                       # φ_o from heading_error, saturating
    policy = mod.LinearPolicy(theta)
    obs = {"cross_track": np.array([0.0, 0.0]), "heading_error": np.array([0.5, -0.5]),
           "speed_error": np.zeros(2)}
    ts = type("TS", (), {"observation": obs})()
    a = policy(ts)
    assert a.shape == (2, 2)
    np.testing.assert_allclose(a[:, 0], [-mod.PHI_O_MAX, mod.PHI_O_MAX])
    np.testing.assert_allclose(a[:, 1], mod.LAMBDA_DOT_MAX / 2)
    back = mod.LinearPolicy.from_json(json.loads(json.dumps(policy.to_json())))
    np.testing.assert_array_equal(back.W, policy.W)
    with pytest.raises(ValueError, match="shape"):
        mod.LinearPolicy(np.zeros(3))


@pytest.mark.slow
def test_tiny_training_saves_policy_and_table(tmp_path):
    mod = _module()
    md = mod.main(["--out", str(tmp_path), "--iterations", "2", "--train-time", "1",
                   "--eval-time", "1", "--episodes", "1"])
    policy = mod.LinearPolicy.from_json(json.loads((tmp_path / "policy.json").read_text()))
    assert np.all(np.isfinite(policy.W)) and np.any(policy.W != 0)   # ARS moved it
    rows = json.loads((tmp_path / "eval.json").read_text())
    cells = {(r["task"], r["policy"], r["plant"]) for r in rows}
    assert cells == {(t, p, pl) for t in mod.TASKS for p in ("learned", "paper")
                     for pl in mod.PLANTS}
    lines = md.splitlines()
    assert len(lines) == 2 + 8
    assert all(np.isfinite(r["return"]) and r["return"] >= 0 for r in rows)
    assert sum("formation" in ln and "| - |" not in ln for ln in lines[2:]) == 4   # sync shown
