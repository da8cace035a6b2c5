"""A learned linear gait-level controller (ARS) beside the paper's, on both plants (issue 13).

    python experiments/learned/train.py [--out DIR] [--iterations N] [--seed S]
                                        [--train-task formation]
                                        [--train-time 15] [--eval-time 60] [--episodes 3]
    python experiments/learned/train.py --policy experiments/learned/policy.json   # no training

1. **Policy**: per robot, with features f = (cross_track / 1 m, heading_error / 0.5 rad,
   speed_error / 0.1 m/s, sync_error / 1 m (0 on ``track``)) of that robot's observation,
   u = clip(W f + b, -1, 1) and the action (φ_o, λ̇) = centre + half-range · u of the
   env's bounds (φ_o in ±0.05 m, λ̇ in [0, 40] rad/s). W (2, 4) and b (2,) are shared by
   every robot: 10 parameters, the same policy on ``track`` and ``formation``.
2. **Training**: augmented random search (Mania et al. 2018, V1-t: antithetic
   perturbations θ ± ν δ, the top-b directions by max(r+, r-), the step divided by the
   std of the 2b returns used), numpy only, seeded, on the simplified plant,
   ``--train-task`` (default ``formation``: robots start on both sides of their paths, so
   the policy cannot learn a one-sided turn as it does on ``track``, whose robot starts 1 m
   below its path), ``--train-time`` s episodes; both rollouts of a direction share the
   episode seed.
   Rollouts run in 2 processes. The policy is saved as ``policy.json`` in ``--out``.
3. **Evaluation** (``evaluation.py``, shared with ``sb3_ppo.py``): the learned policy and
   :class:`snake_mj.envs.policy.PaperPolicy` on both plants and both tasks, the same
   ``--episodes`` seeds (1000, 1001, ...), ``--eval-time`` s each. Metrics from the
   observations: return (sum of rewards), mean |cross_track| over the last 10 s (mean over
   robots), |mean v_t - v_d| / v_d over the last 10 s (worst robot), final |sync_error|
   (worst robot, formation), episodes that diverged. The markdown table (means over
   episodes; docs/envs.md prints it) is printed and saved as ``table.md``, the rows as
   ``eval.json``.

The policy of docs/envs.md's table (the defaults: seed 0, 40 iterations) and its evaluation are
committed beside this script as ``policy.json`` and ``eval.json``; ``--policy`` evaluates a
saved policy without training (tests/test_learned.py re-runs two of its episodes).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np

from evaluation import EVAL_SEED, PLANTS, TASKS, dm_row, env, rollout, table
from snake_mj.envs.policy import PaperPolicy
from snake_mj.envs.tasks import LAMBDA_DOT_MAX, PHI_O_MAX

FEATURES = ("cross_track", "heading_error", "speed_error", "sync_error")
SCALES = np.array([1.0, 0.5, 0.1, 1.0])
"""Feature scales [m, rad, m/s, m]: the feature is the observation divided by these."""
CENTRE = np.array([0.0, LAMBDA_DOT_MAX / 2])
HALF = np.array([PHI_O_MAX, LAMBDA_DOT_MAX / 2])
N_PARAMS = 2 * len(FEATURES) + 2


class LinearPolicy:
    """``policy(timestep) -> action`` (R, 2) from the flat parameters θ = (W.ravel(), b)."""

    def __init__(self, theta):
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (N_PARAMS,):
            raise ValueError(f"theta: shape {theta.shape}, expected ({N_PARAMS},)")
        self.W = theta[:-2].reshape(2, len(FEATURES))
        self.b = theta[-2:]

    @staticmethod
    def features(obs) -> np.ndarray:
        n = len(obs["cross_track"])
        cols = [np.asarray(obs[k], float) if k in obs else np.zeros(n) for k in FEATURES]
        return np.stack(cols, axis=-1) / SCALES

    def __call__(self, timestep) -> np.ndarray:
        u = np.clip(self.features(timestep.observation) @ self.W.T + self.b, -1.0, 1.0)
        return CENTRE + HALF * u

    def to_json(self) -> dict:
        return {"features": list(FEATURES), "scales": SCALES.tolist(), "W": self.W.tolist(),
                "b": self.b.tolist(), "action": "centre + half * clip(W f + b, -1, 1)",
                "centre": CENTRE.tolist(), "half": HALF.tolist()}

    @classmethod
    def from_json(cls, data: dict) -> "LinearPolicy":
        if list(data["features"]) != list(FEATURES):
            raise ValueError(f"features {data['features']}, expected {list(FEATURES)}")
        return cls(np.concatenate([np.ravel(data["W"]), data["b"]]))


def _linear_rollout(args):
    theta, kw, tasks = args
    return sum(rollout(LinearPolicy(theta), task=t, **kw) for t in tasks)


def _eval_job(args):
    name, theta, kw = args
    policy = (PaperPolicy(env(kw["task"], kw["plant"], kw["time_limit"]).physics.scenario,
                          env(kw["task"], kw["plant"], kw["time_limit"]).action_spec())
              if name == "paper" else LinearPolicy(theta))
    return dm_row(name, policy, **kw)


def train(*, iterations: int, seed: int, time_limit: float, n_dirs: int = 8, top: int = 4,
          step: float = 0.02, noise: float = 0.03, task: str = "formation", processes: int = 2,
          log=None) -> tuple[np.ndarray, list]:
    """ARS V1-t from θ = 0 (φ_o = 0, λ̇ = 20 rad/s); returns θ and the per-iteration history.

    ``task``: ``track``, ``formation`` or ``both`` (a rollout's return: the sum of the two)."""
    tasks = TASKS if task == "both" else (task,)
    rng = np.random.default_rng(seed)
    theta = np.zeros(N_PARAMS)
    history = []
    with mp.get_context("fork").Pool(processes) as pool:
        for it in range(iterations):
            deltas = rng.standard_normal((n_dirs, N_PARAMS))
            ep_seed = int(rng.integers(2**31))
            kw = {"plant": "simplified", "seed": ep_seed, "time_limit": time_limit}
            jobs = [(theta + s * noise * d, kw, tasks) for d in deltas for s in (1, -1)]
            r = np.array(pool.map(_linear_rollout, jobs)).reshape(n_dirs, 2)
            best = np.argsort(-r.max(axis=1))[:top]
            sigma = r[best].std() or 1.0
            theta = theta + step / (top * sigma) * ((r[best, 0] - r[best, 1]) @ deltas[best])
            history.append({"iteration": it, "mean_return": float(r.mean()),
                            "max_return": float(r.max())})
            if log:
                log(f"iteration {it}: mean return {r.mean():.1f}, max {r.max():.1f}")
    return theta, history


def evaluate(theta, *, episodes: int, time_limit: float, processes: int = 2) -> list[dict]:
    """Rows (policy, plant, task, seed, metrics) for both policies on both plants and tasks."""
    jobs = [(name, theta, {"task": task, "plant": plant, "seed": EVAL_SEED + e,
                           "time_limit": time_limit})
            for task in TASKS for plant in PLANTS for name in ("learned", "paper")
            for e in range(episodes)]
    with mp.get_context("fork").Pool(processes) as pool:
        return pool.map(_eval_job, jobs)


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/learned"))
    p.add_argument("--iterations", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-task", choices=(*TASKS, "both"), default="formation")
    p.add_argument("--train-time", type=float, default=15.0, help="training episode [s]")
    p.add_argument("--policy", type=Path, help="evaluate this policy.json, no training")
    p.add_argument("--eval-time", type=float, default=60.0, help="evaluation episode [s]")
    p.add_argument("--episodes", type=int, default=3, help="evaluation episodes per cell")
    p.add_argument("--processes", type=int, default=min(2, os.cpu_count() or 1))
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if a.policy is None:
        theta, history = train(iterations=a.iterations, seed=a.seed, time_limit=a.train_time,
                               task=a.train_task, processes=a.processes, log=print)
        t_train = time.perf_counter() - t0
        data = {**LinearPolicy(theta).to_json(), "seed": a.seed, "iterations": a.iterations,
                "train_task": a.train_task,
                "train_time_s": a.train_time, "wall_s": t_train, "history": history}
        (a.out / "policy.json").write_text(json.dumps(data, indent=1))
    else:
        t_train = 0.0
    source = a.policy if a.policy is not None else a.out / "policy.json"
    policy = LinearPolicy.from_json(json.loads(source.read_text()))
    t1 = time.perf_counter()
    rows = evaluate(np.concatenate([policy.W.ravel(), policy.b]), episodes=a.episodes,
                    time_limit=a.eval_time, processes=a.processes)
    t_eval = time.perf_counter() - t1
    (a.out / "eval.json").write_text(json.dumps(rows, indent=1))
    md = table(rows)
    (a.out / "table.md").write_text(md + "\n")
    print(f"training: {0 if a.policy else a.iterations} iterations, {t_train:.1f} s wall; "
          f"evaluation: {t_eval:.1f} s wall; policy: {source}")
    print(md)
    return md


if __name__ == "__main__":
    main()
