"""Bad MuJoCo input is rejected by config validation, before any model is built."""

from __future__ import annotations

import pytest

from snake_mj.core import config as cfg
from snake_mj.plants import make_plant


@pytest.mark.parametrize("changes, message", [
    ({"mujoco.friction": "ice"}, "mujoco.friction = 'ice': allowed values are 'viscous', 'coulomb'"),
    ({"mujoco.actuation": "magic"},
     "mujoco.actuation = 'magic': allowed values are 'computed_torque', 'servo'"),
    ({"mujoco.joint_map": "table"}, "mujoco.joint_map = 'table': allowed values are 'linear'"),
    ({"mujoco.torque_limit": 0.0}, "mujoco.torque_limit = 0.0: allowed range is (0, inf)"),
    ({"mujoco.torque_limit": -1.0}, "mujoco.torque_limit = -1.0: allowed range is (0, inf)"),
    ({"mujoco.torque_limit": 2e3}, "mujoco.torque_limit = 2000.0: must not exceed mujoco.max_torque"),
    ({"mujoco.max_torque": 0.0}, "mujoco.max_torque = 0.0: allowed range is (0, inf)"),
    ({"mujoco.servo_kp": 0.0}, "mujoco.servo_kp = 0.0: allowed range is (0, inf)"),
    ({"mujoco.timestep": 0.0}, "mujoco.timestep = 0.0: allowed range is (0, 0.1]"),
    ({"simulation.dt": 0.0105},
     "simulation.dt = 0.0105: the control period must be an integer multiple of mujoco.timestep = 0.001"),
    ({"simulation.dt": 0.001, "mujoco.timestep": 0.002},
     "simulation.dt = 0.001: the control period must be an integer multiple of mujoco.timestep"),
    ({"robot.n_links": 1}, "robot.n_links = 1: allowed range is [2, 1000]"),
    ({"mujoco.link_radius": 0.07}, "mujoco.link_radius = 0.07: allowed range is (0, 0.07)"),
    ({"mujoco.mu_n": 0.05}, "mujoco.mu_n = 0.05: must be greater than mujoco.mu_t = 0.1"),
    ({"mujoco.joint_map_length": -0.1}, "mujoco.joint_map_length = -0.1: allowed range is [0, inf)"),
])
def test_bad_mujoco_input_is_rejected_with_a_clear_message(changes, message):
    with pytest.raises(cfg.ConfigError) as info:
        cfg.Scenario().replace(**changes)
    assert message in str(info.value)


def test_bad_toml_never_reaches_the_plant(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[mujoco]\nfriction = "sand"\n', encoding="utf-8")
    with pytest.raises(cfg.ConfigError, match="mujoco.friction = 'sand'"):
        cfg.load(p)


def test_plant_accepts_every_valid_mode():
    for friction in ("viscous", "coulomb"):
        for actuation in ("computed_torque", "servo"):
            sc = cfg.Scenario().replace(**{"mujoco.friction": friction, "mujoco.actuation": actuation,
                                           "robot.n_links": 3})
            plant = make_plant(sc, "mujoco")
            assert plant.name == "mujoco" and plant.state().phi.shape == (1, 2)
            plant.close()
