"""A learned linear gait-level controller (ARS) beside the paper's, on both plants (issue 13).

    python experiments/learned/train.py [--out DIR] [--iterations N] [--seed S]
                                        [--train-task formation]
                                        [--train-time 15] [--eval-time 60] [--episodes 3]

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
3. **Evaluation**: the learned policy and :class:`snake_mj.envs.policy.PaperPolicy` on
   both plants and both tasks, the same ``--episodes`` seeds (1000, 1001, ...),
   ``--eval-time`` s each. Metrics from the observations: return (sum of rewards), mean
   |cross_track| over the last 10 s (mean over robots), |mean v_t - v_d| / v_d over the last
   10 s (worst robot), final |sync_error| (worst robot, formation). The markdown table
   (means over episodes) is printed and saved as ``table.md``, the rows as ``eval.json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np

from snake_mj.envs import load
from snake_mj.envs.policy import PaperPolicy
from snake_mj.envs.tasks import LAMBDA_DOT_MAX, PHI_O_MAX

FEATURES = ("cross_track", "heading_error", "speed_error", "sync_error")
SCALES = np.array([1.0, 0.5, 0.1, 1.0])
"""Feature scales [m, rad, m/s, m]: the feature is the observation divided by these."""
CENTRE = np.array([0.0, LAMBDA_DOT_MAX / 2])
HALF = np.array([PHI_O_MAX, LAMBDA_DOT_MAX / 2])
N_PARAMS = 2 * len(FEATURES) + 2
PLANTS, TASKS = ("simplified", "mujoco"), ("track", "formation")
LAST_S = 10.0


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


_ENVS: dict = {}


def _env(task, plant, time_limit):
    key = (task, plant, time_limit)
    if key not in _ENVS:
        _ENVS[key] = load(task, plant=plant, random=0, time_limit=time_limit)
    return _ENVS[key]


def rollout(policy, *, task, plant, seed, time_limit, record=False):
    """Run one episode; returns the return, or (return, observations, diverged) if record."""
    env = _env(task, plant, time_limit)
    env.task.random.seed(seed)
    ts = env.reset()
    total, obs = 0.0, [ts.observation]
    while not ts.last():
        ts = env.step(policy(ts))
        total += float(ts.reward or 0.0)
        if record:
            obs.append(ts.observation)
    if not record:
        return total
    return total, obs, bool(ts.discount == 0.0)


def _linear_rollout(args):
    theta, kw, tasks = args
    return sum(rollout(LinearPolicy(theta), task=t, **kw) for t in tasks)


def _eval_job(args):
    name, theta, kw = args
    env = _env(kw["task"], kw["plant"], kw["time_limit"])
    policy = (PaperPolicy(env.physics.scenario, env.action_spec()) if name == "paper"
              else LinearPolicy(theta))
    ret, obs, diverged = rollout(policy, record=True, **kw)
    sc = env.physics.scenario
    return {"policy": name, "plant": kw["plant"], "task": kw["task"], "seed": kw["seed"],
            **metrics(obs, dt=float(sc.simulation.dt), v_d=float(sc.formation.v_d)),
            "return": ret, "diverged": diverged}


def metrics(observations, *, dt: float, v_d: float) -> dict:
    """Tracking metrics of one episode's observations (control period dt [s], v_d [m/s])."""
    k = max(1, int(round(LAST_S / dt)))
    last = observations[-k:]
    ct = np.array([o["cross_track"] for o in last])
    vt = np.array([o["vt"] for o in last])
    out = {"ct_last10": float(np.mean(np.abs(ct))), "vt_last10": float(vt.mean()),
           "speed_rel": float(np.max(np.abs(vt.mean(axis=0) - v_d)) / v_d)}
    if "sync_error" in observations[-1]:
        out["sync_final"] = float(np.max(np.abs(observations[-1]["sync_error"])))
    return out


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
    jobs = [(name, theta, {"task": task, "plant": plant, "seed": 1000 + e,
                           "time_limit": time_limit})
            for task in TASKS for plant in PLANTS for name in ("learned", "paper")
            for e in range(episodes)]
    with mp.get_context("fork").Pool(processes) as pool:
        return pool.map(_eval_job, jobs)


def table(rows: list[dict]) -> str:
    """Markdown table: the mean over episodes per (task, policy, plant)."""
    lines = ["| task | policy | plant | return | mean abs cross-track, last 10 s [m] | "
             "abs(mean v_t - v_d)/v_d | final abs sync error [m] | diverged |",
             "|---|---|---|---|---|---|---|---|"]
    for task in TASKS:
        for name in ("learned", "paper"):
            for plant in PLANTS:
                g = [r for r in rows if (r["task"], r["policy"], r["plant"]) == (task, name, plant)]
                if not g:
                    continue
                m = {k: np.mean([r[k] for r in g]) for k in ("return", "ct_last10", "speed_rel")}
                sync = (f"{np.mean([r['sync_final'] for r in g]):.3f}" if "sync_final" in g[0]
                        else "-")
                lines.append(f"| {task} | {name} | {plant} | {m['return']:.1f} | "
                             f"{m['ct_last10']:.3f} | {m['speed_rel']:.3f} | {sync} | "
                             f"{sum(r['diverged'] for r in g)}/{len(g)} |")
    return "\n".join(lines)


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
