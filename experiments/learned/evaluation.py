"""The learned controllers' evaluation, shared by ``train.py`` (ARS) and ``sb3_ppo.py`` (PPO):
one episode's metrics (:func:`metrics`), an episode of a ``policy(timestep)`` on the dm_control
env (:func:`rollout`, :func:`episode_row`), and the markdown table of docs/envs.md's "Environments
and learned controllers" section (:func:`table`, header :data:`HEADER`).

A row (one episode) is a dict: ``policy``, ``plant``, ``task``, ``seed``, the metrics
(``ct_last10`` [m], ``vt_last10`` [m/s], ``speed_rel`` [-], ``sync_final`` [m] on
``formation``), ``return`` (sum of rewards) and ``diverged`` (the episode ended in a
PhysicsError). Evaluation episodes use the seeds ``EVAL_SEED``, ``EVAL_SEED + 1``, ...
"""

from __future__ import annotations

import numpy as np

from snake_mj.envs import load

PLANTS, TASKS = ("simplified", "mujoco"), ("track", "formation")
LAST_S = 10.0
"""Window [s] at the end of an episode over which cross-track error and speed are averaged."""
EVAL_SEED = 1000
"""The first evaluation episode's seed (the task's start pose and friction draws)."""
HEADER = ("| task | policy | plant | return | mean \\|cross-track\\|, last 10 s [m] | "
          "\\|mean v_t − v_d\\| / v_d | final \\|sync error\\| [m] | diverged |\n"
          "|---|---|---|---:|---:|---:|---:|---:|")
"""The table's header and alignment rows, as docs/envs.md prints them."""

_ENVS: dict = {}


def env(task: str, plant: str, time_limit: float):
    """The dm_control env of ``task`` on ``plant`` (``time_limit`` [s]), made once per process."""
    key = (task, plant, time_limit)
    if key not in _ENVS:
        _ENVS[key] = load(task, plant=plant, random=0, time_limit=time_limit)
    return _ENVS[key]


def rollout(policy, *, task, plant, seed, time_limit, record=False):
    """Run one episode of ``policy(timestep) -> action``; returns the return, or
    (return, observations, diverged) if ``record``."""
    e = env(task, plant, time_limit)
    e.task.random.seed(seed)
    ts = e.reset()
    total, obs = 0.0, [ts.observation]
    while not ts.last():
        ts = e.step(policy(ts))
        total += float(ts.reward or 0.0)
        if record:
            obs.append(ts.observation)
    if not record:
        return total
    return total, obs, bool(ts.discount == 0.0)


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


def episode_row(name: str, *, task: str, plant: str, seed: int, scenario, observations,
                ret: float, diverged: bool) -> dict:
    """The row of one episode of policy ``name`` (observations: the episode's dicts)."""
    return {"policy": name, "plant": plant, "task": task, "seed": seed,
            **metrics(observations, dt=float(scenario.simulation.dt),
                      v_d=float(scenario.formation.v_d)),
            "return": ret, "diverged": diverged}


def dm_row(name: str, policy, *, task: str, plant: str, seed: int, time_limit: float) -> dict:
    """Run ``policy(timestep)`` for one episode on the dm_control env; its row."""
    ret, obs, diverged = rollout(policy, task=task, plant=plant, seed=seed,
                                 time_limit=time_limit, record=True)
    return episode_row(name, task=task, plant=plant, seed=seed, observations=obs, ret=ret,
                       diverged=diverged, scenario=env(task, plant, time_limit).physics.scenario)


def table(rows: list[dict]) -> str:
    """Markdown table (:data:`HEADER`): the mean over episodes per (task, policy, plant),
    tasks and plants in :data:`TASKS` / :data:`PLANTS` order, policies in their rows' order;
    the diverged column counts the cell's episodes that diverged."""
    names = list(dict.fromkeys(r["policy"] for r in rows))
    lines = [HEADER]
    for task in TASKS:
        for name in names:
            for plant in PLANTS:
                g = [r for r in rows if (r["task"], r["policy"], r["plant"]) == (task, name, plant)]
                if not g:
                    continue
                m = {k: np.mean([r[k] for r in g]) for k in ("return", "ct_last10", "speed_rel")}
                sync = (f"{np.mean([r['sync_final'] for r in g]):.3f}" if "sync_final" in g[0]
                        else "–")
                lines.append(f"| {task} | {name} | {plant} | {m['return']:.1f} | "
                             f"{m['ct_last10']:.3f} | {m['speed_rel']:.3f} | {sync} | "
                             f"{sum(r['diverged'] for r in g)}/{len(g)} |")
    return "\n".join(lines)
