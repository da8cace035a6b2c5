"""experiments/learned: a tiny ARS run saves a loadable policy and the full table; the committed
ARS policy (policy.json) reproduces its committed evaluation (eval.json), whose table docs/envs.md
prints; the PPO baseline (sb3_ppo.py) trains a gait that moves, when Stable-Baselines3 is
installed (the ``[rl]`` extra; not in CI)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
LEARNED = ROOT / "experiments" / "learned"
EVAL_TIME = 60.0
"""The committed evaluation's episode length [s] (docs/envs.md: 3 episodes of 60 s per cell)."""


def _evaluation():
    """experiments/learned/evaluation.py, which the scripts import from beside them."""
    if str(LEARNED) not in sys.path:
        sys.path.insert(0, str(LEARNED))
    import evaluation
    return evaluation


def _module(name="train"):
    _evaluation()
    spec = importlib.util.spec_from_file_location(f"learned_{name}", LEARNED / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod           # the 2-process pool pickles its functions by name
    spec.loader.exec_module(mod)
    return mod


def _readme_table() -> str:
    """The table of docs/envs.md's learned-controller paragraph, as printed there."""
    text = (ROOT / "docs" / "envs.md").read_text()
    section = text.split("`python experiments/learned/train.py` trains", 1)[1]
    lines = section.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| task | policy |"))
    end = next(i for i in range(start, len(lines)) if not lines[i].startswith("|"))
    return "\n".join(lines[start:end])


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
    assert sum("formation" in ln and "| – |" not in ln for ln in lines[2:]) == 4   # sync shown


def test_readme_prints_the_table_of_the_committed_evaluation():
    """docs/envs.md's learned table is, column for column and digit for digit, what train.py prints
    for the committed eval.json (so the script's table and the doc's cannot drift apart)."""
    evaluation = _evaluation()
    rows = json.loads((LEARNED / "eval.json").read_text())
    assert _readme_table() == evaluation.table(rows)
    assert {(r["policy"], r["task"], r["plant"]) for r in rows} == {
        (p, t, pl) for p in ("learned", "paper") for t in evaluation.TASKS
        for pl in evaluation.PLANTS}
    assert sorted({r["seed"] for r in rows}) == [evaluation.EVAL_SEED + e for e in range(3)]


@pytest.mark.slow
@pytest.mark.parametrize("task, plant", [("track", "simplified"), ("formation", "mujoco")])
def test_the_committed_policy_reproduces_its_evaluation(task, plant):
    """One committed episode per plant (the first seed; both tasks covered), re-run from
    policy.json: every metric as committed, to the bound between machines (helpers:
    bit for bit on the machine that wrote it). 2-3 s each (quiet 2-core machine). All 24:
    ``python experiments/learned/train.py --policy experiments/learned/policy.json``."""
    from helpers import CROSS_MACHINE_ATOL, CROSS_MACHINE_RTOL

    mod, evaluation = _module(), _evaluation()
    policy = mod.LinearPolicy.from_json(json.loads((LEARNED / "policy.json").read_text()))
    (old,) = [r for r in json.loads((LEARNED / "eval.json").read_text())
              if (r["policy"], r["task"], r["plant"], r["seed"])
              == ("learned", task, plant, evaluation.EVAL_SEED)]
    row = evaluation.dm_row("learned", policy, task=task, plant=plant,
                            seed=evaluation.EVAL_SEED, time_limit=EVAL_TIME)
    assert row.keys() == old.keys() and row["diverged"] is old["diverged"] is False
    for k, v in old.items():
        if isinstance(v, float):
            assert row[k] == pytest.approx(v, rel=CROSS_MACHINE_RTOL, abs=CROSS_MACHINE_ATOL), k
        else:
            assert row[k] == v, k


def test_ppo_baseline_learns_a_gait_that_is_not_stalled(tmp_path):
    """sb3_ppo.py's PPO on the adapter's default (normalised) action space, briefly trained:
    its deterministic policy drives λ̇ well away from 0 (the stall of issue 28: a Gaussian
    centred on 0 clipped to [0, 40] rad/s gave λ̇ of 0-0.09 rad/s) and the table has its rows."""
    pytest.importorskip("stable_baselines3")
    mod = _module("sb3_ppo")
    model = mod.train(timesteps=2048, seed=0, time_limit=2.0, log=None)
    gym_env = mod.make_env(plant="simplified", time_limit=2.0)
    ret, obs, diverged, lam_dot = mod.ppo_episode(model, gym_env, seed=1000)
    assert not diverged and np.isfinite(ret) and len(obs) == 201
    assert lam_dot > 5.0, f"λ̇ = {lam_dot:.3f} rad/s: the gait stalled"
    md = mod.main(["--model", str(_save(model, tmp_path)), "--out", str(tmp_path),
                   "--eval-time", "1", "--episodes", "1"])
    assert [ln.split(" | ")[1:3] for ln in md.splitlines()[2:]] == [
        ["ppo", "simplified"], ["ppo", "mujoco"], ["paper", "simplified"], ["paper", "mujoco"]]


def _save(model, tmp_path):
    path = tmp_path / "ppo.zip"
    model.save(path)
    return path


class _MidpointModel:
    """A stand-in for a PPO model: ``predict`` gives the middle of the action space."""

    def __init__(self, space):
        self.action = ((space.low + space.high) / 2).astype(space.dtype)

    def predict(self, obs, deterministic=True):
        assert deterministic
        return self.action, None


def test_ppo_evaluation_measures_lambda_dot_and_prints_the_shared_table():
    """sb3_ppo.py's evaluation without SB3: a policy at the action space's middle (λ̇ = 20
    rad/s) is measured at that λ̇ from the plant's gait phase, and its rows and PaperPolicy's
    go into evaluation.py's table (track only, both plants)."""
    pytest.importorskip("gymnasium")
    from snake_mj.envs.tasks import LAMBDA_DOT_MAX

    mod, evaluation = _module("sb3_ppo"), _evaluation()
    model = _MidpointModel(mod.make_env(plant="simplified", time_limit=0.5).action_space)
    rows = mod.evaluate(model, episodes=1, time_limit=0.5)
    lam = [r["lambda_dot"] for r in rows if r["policy"] == "ppo"]
    assert len(lam) == 2 and lam == pytest.approx([LAMBDA_DOT_MAX / 2] * 2, rel=0.03)
    md = evaluation.table(rows)
    assert md.startswith(evaluation.HEADER)
    assert [ln.split(" | ")[:3] for ln in md.splitlines()[2:]] == [
        ["| track", "ppo", "simplified"], ["| track", "ppo", "mujoco"],
        ["| track", "paper", "simplified"], ["| track", "paper", "mujoco"]]
