"""Ground friction changed between episodes without recompiling: the plants' ``set_friction``
(simplified, MuJoCo viscous and Coulomb) and the tasks' seeded ``friction_range``."""

from __future__ import annotations

import numpy as np
import pytest

from snake_mj.core import config as cfg
from snake_mj.core.interface import JointCommand
from snake_mj.envs import load
from snake_mj.plants import make_plant

SINGLE = "experiments/paper_single.toml"
KINDS = [("simplified", "viscous"), ("mujoco", "viscous"), ("mujoco", "coulomb")]


def _gait_run(plant, n_joints, steps=30):
    """(p_x, p_y) after ``steps`` periods of a fixed travelling wave from the reset state."""
    plant.reset()
    z = np.zeros((1, n_joints))
    for i in range(steps):
        ref = 0.04 * np.sin(10.0 * i * 0.01 + np.arange(n_joints))[None]
        plant.step(JointCommand(ref, z, z, z, 20.0, 5.0), 0.01)
    s = plant.state()
    return np.array([s.px[0], s.py[0]])


@pytest.mark.parametrize("name,kind", KINDS)
def test_set_friction_changes_the_trajectory_on_the_same_model_and_undoes_exactly(name, kind):
    sc = cfg.load(SINGLE).replace(**{"mujoco.friction": kind})
    plant = make_plant(sc, name)
    model, k = plant.model, sc.robot.n_links - 1
    nominal = plant.ground_friction
    t, n = nominal
    assert set(nominal) == ({"mu_t", "mu_n"} if kind == "coulomb" else {"c_t", "c_n"})
    base = _gait_run(plant, k)
    plant.set_friction(**{n: nominal[n] * 1.3})
    assert plant.ground_friction == {t: nominal[t], n: nominal[n] * 1.3}
    changed = _gait_run(plant, k)
    assert np.abs(changed - base).max() > 1e-5, (base, changed)
    plant.set_friction(**nominal)
    np.testing.assert_array_equal(_gait_run(plant, k), base)
    assert name == "simplified" or plant.model is model    # MuJoCo: the same MjModel
    with pytest.raises(cfg.ConfigError, match=f"{n} = .* must be greater than {t}"):
        plant.set_friction(**{t: nominal[n] * 2})
    with pytest.raises(cfg.ConfigError, match=f"{t}=-1.0"):
        plant.set_friction(**{t: -1.0})
    assert plant.ground_friction == nominal          # a refused change changes nothing


def test_mujoco_refuses_the_other_friction_kind_by_name():
    plant = make_plant(cfg.load(SINGLE), "mujoco")
    with pytest.raises(cfg.ConfigError, match=r"mu_t=\.\.\..*c_t, c_n only"):
        plant.set_friction(mu_t=0.2)


@pytest.mark.parametrize("plant", ["simplified", "mujoco"])
def test_friction_range_is_seeded_bounded_and_changes_the_episode(plant):
    def episode(seed, r):
        env = load("track", plant=plant, random=seed, time_limit=0.3, friction_range=r)
        model = env.physics.plant.model
        out = []
        for _ in range(2):
            ts = env.reset()
            while not ts.last():
                ts = env.step(np.array([[0.01, 15.0]]))
            out.append((dict(env.task.friction or {}), ts.observation["px"][0],
                        ts.observation["py"][0]))
        assert plant == "simplified" or env.physics.plant.model is model
        return out

    a, b, other, off = episode(5, 0.2), episode(5, 0.2), episode(6, 0.2), episode(5, 0.0)
    assert a == b                                   # same seed: same friction, same episodes
    assert a[0][0] != a[1][0] and a[0][0] != other[0][0]
    for fr, *_ in a + other:
        assert 0.8 <= fr["c_t"] / 1.0 <= 1.2 and 0.8 <= fr["c_n"] / 3.0 <= 1.2
    assert off[0][0] == {} and abs(a[0][1] - off[0][1]) > 1e-6   # same start, other ground


def test_friction_range_bounds_name_the_field():
    with pytest.raises(cfg.ConfigError, match="friction_range = 1.5"):
        load("track", friction_range=1.5)
    env = load("track", friction_range=0.6)        # c_n 3 (1 - 0.6) < c_t 1 (1 + 0.6)
    with pytest.raises(cfg.ConfigError, match=r"friction_range = 0.6: .*r < 0.5"):
        env.reset()


def test_friction_range_on_mujoco_coulomb_sets_every_contact_pair():
    sc = cfg.load(SINGLE).replace(**{"mujoco.friction": "coulomb"})
    env = load("track", plant="mujoco", scenario=sc, random=0, friction_range=0.2)
    model = env.physics.plant.model
    seen = set()
    for _ in range(3):
        env.reset()
        fr = env.task.friction
        assert set(fr) == {"mu_t", "mu_n"} and 0.08 <= fr["mu_t"] <= 0.12
        np.testing.assert_array_equal(model.pair_friction[:, :2], [[fr["mu_t"], fr["mu_n"]]] * 10)
        seen.add(fr["mu_n"])
    assert len(seen) == 3 and env.physics.plant.model is model
