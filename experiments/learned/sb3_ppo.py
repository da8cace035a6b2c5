"""A library baseline beside the hand-written ARS: Stable-Baselines3 PPO on the ``track`` task,
through the project's Gymnasium adapter, evaluated on both plants with ARS's table.

    pip install -e ".[rl]"          # stable-baselines3 (brings torch); not part of CI
    python experiments/learned/sb3_ppo.py [--out DIR] [--timesteps N] [--seed S]
                                          [--train-time 15] [--eval-time 60] [--episodes 3]
                                          [--model DIR/ppo.zip]

1. **Environment**: :class:`snake_mj.envs.gym.SnakeGymEnv` ``("track", plant="simplified",
   time_limit=--train-time)``, its default action space (normalised to [-1, 1], mapped by the
   adapter onto φ_o in ±0.05 m and λ̇ in [0, 40] rad/s) and its flattened observation.
2. **Training**: ``PPO("MlpPolicy", env, seed=--seed)`` with SB3's defaults otherwise, for
   ``--timesteps`` environment steps (one step: one control period, 0.01 s) on the CPU. The
   model is saved as ``ppo.zip`` in ``--out`` (``--model``: evaluate that one, no training).
3. **Evaluation**: the deterministic policy (``predict(..., deterministic=True)``) and
   :class:`snake_mj.envs.policy.PaperPolicy` on ``track`` on both plants, the same
   ``--episodes`` seeds as ``train.py`` (``evaluation.EVAL_SEED``, +1, ...: the Gymnasium
   adapter's ``reset(seed=)`` seeds the task as ``train.py`` does), ``--eval-time`` s each;
   the metrics and the markdown table are ``evaluation.py``'s (one implementation), saved as
   ``table.md`` and ``eval.json``. Only ``track``: the policy's input is one robot's
   flattened observation, and ``formation``'s has three robots and a sync error.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from evaluation import EVAL_SEED, PLANTS, dm_row, episode_row, env, table
from snake_mj.envs.gym import SnakeGymEnv
from snake_mj.envs.policy import PaperPolicy

TASK = "track"


def make_env(*, plant: str, time_limit: float) -> SnakeGymEnv:
    """The Gymnasium env PPO trains and is evaluated on (the adapter's default spaces)."""
    return SnakeGymEnv(TASK, plant=plant, time_limit=time_limit)


def train(*, timesteps: int, seed: int, time_limit: float, log=print):
    """PPO on ``track`` on the simplified plant for ``timesteps`` steps; the model."""
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", make_env(plant="simplified", time_limit=time_limit), seed=seed,
                device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=int(timesteps))
    if log:
        log(f"PPO: {timesteps} steps in {time.perf_counter() - t0:.1f} s")
    return model


def ppo_episode(model, gym_env: SnakeGymEnv, *, seed: int) -> tuple[float, list, bool, float]:
    """One deterministic episode of ``model`` from ``reset(seed=seed)``: (return, observation
    dicts, diverged, mean λ̇ [rad/s] over the episode from the plant's gait phase λ)."""
    keys = gym_env.observation_keys
    obs, _ = gym_env.reset(seed=seed)
    physics = gym_env.dm_env.physics
    lam0, t0 = np.array(physics.lam, float), physics.time()
    observations, total, terminated, truncated = [], 0.0, False, False
    observations.append({k: obs[s] for k, s in keys.items()})
    while not (terminated or truncated):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = gym_env.step(action)
        total += float(reward)
        observations.append({k: obs[s] for k, s in keys.items()})
    lam_dot = float(np.mean(np.array(physics.lam, float) - lam0) / max(physics.time() - t0, 1e-12))
    return total, observations, bool(terminated), lam_dot


def evaluate(model, *, episodes: int, time_limit: float) -> list[dict]:
    """Rows (evaluation.py's) of PPO and PaperPolicy on ``track`` on both plants; PPO's rows
    also carry ``lambda_dot`` (its mean λ̇ [rad/s])."""
    rows = []
    for plant in PLANTS:
        gym_env = make_env(plant=plant, time_limit=time_limit)
        sc = gym_env.dm_env.physics.scenario
        for e in range(episodes):
            ret, obs, diverged, lam_dot = ppo_episode(model, gym_env, seed=EVAL_SEED + e)
            rows.append({**episode_row("ppo", task=TASK, plant=plant, seed=EVAL_SEED + e,
                                       scenario=sc, observations=obs, ret=ret,
                                       diverged=diverged), "lambda_dot": lam_dot})
        gym_env.close()
        dm = env(TASK, plant, time_limit)
        for e in range(episodes):
            rows.append(dm_row("paper", PaperPolicy(dm.physics.scenario, dm.action_spec()),
                               task=TASK, plant=plant, seed=EVAL_SEED + e, time_limit=time_limit))
    return rows


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/learned_ppo"))
    p.add_argument("--timesteps", type=int, default=200_000, help="PPO environment steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-time", type=float, default=15.0, help="training episode [s]")
    p.add_argument("--model", type=Path, help="evaluate this ppo.zip, no training")
    p.add_argument("--eval-time", type=float, default=60.0, help="evaluation episode [s]")
    p.add_argument("--episodes", type=int, default=3, help="evaluation episodes per cell")
    a = p.parse_args(argv)
    for name, v in (("--timesteps", a.timesteps), ("--episodes", a.episodes)):
        if v < 1:
            p.error(f"{name} = {v}: must be an integer >= 1")
    for name, v in (("--train-time", a.train_time), ("--eval-time", a.eval_time)):
        if not v > 0:
            p.error(f"{name} = {v}: must be > 0 s")
    try:
        from stable_baselines3 import PPO
    except ImportError:
        raise SystemExit('sb3_ppo.py needs Stable-Baselines3: pip install -e ".[rl]"') from None
    a.out.mkdir(parents=True, exist_ok=True)
    if a.model is None:
        model = train(timesteps=a.timesteps, seed=a.seed, time_limit=a.train_time)
        model.save(a.out / "ppo.zip")
    else:
        model = PPO.load(a.model, device="cpu")
    t1 = time.perf_counter()
    rows = evaluate(model, episodes=a.episodes, time_limit=a.eval_time)
    (a.out / "eval.json").write_text(json.dumps(rows, indent=1))
    md = table(rows)
    (a.out / "table.md").write_text(md + "\n")
    lam = {pl: np.mean([r["lambda_dot"] for r in rows if r["policy"] == "ppo" and r["plant"] == pl])
           for pl in PLANTS}
    print(f"evaluation: {time.perf_counter() - t1:.1f} s wall; PPO's mean λ̇: "
          + ", ".join(f"{pl} {v:.2f} rad/s" for pl, v in lam.items()))
    print(md)
    return md


if __name__ == "__main__":
    main()
