"""Every committed MJCF model (models/scenes/*.xml, models/snake/*.xml) compiles and steps 1 s of
simulated time under small random inputs without any MuJoCo warning, its state staying finite.

The files are found by glob, so a new model in those folders is covered without editing this
module. Inputs: Gaussian noise on every actuator's ctrl (clipped to ctrlrange where limited);
a model without actuators gets Gaussian generalised forces (qfrc_applied) on its hinge joints.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from snake_mj.plants.mujoco import mjcf

MODELS = Path(__file__).resolve().parents[1] / "models"
FILES = sorted(MODELS.glob("scenes/*.xml")) + sorted(MODELS.glob("snake/*.xml"))
SECONDS = 1.0
"""Simulated time stepped per model [s]."""
CTRL_NOISE = 0.002
"""Standard deviation of the ctrl noise (the servos' set points: rad), drawn every step."""
FORCE_NOISE = 0.1
"""Standard deviation of the hinge qfrc_applied noise [N m], drawn every step."""


def warnings(data: mujoco.MjData) -> list[str]:
    """The MuJoCo warnings raised on ``data`` so far: name, count and last info of each."""
    return [f"{mujoco.mjtWarning(i).name} (x{w.number}, last info {w.lastinfo})"
            for i, w in enumerate(data.warning) if w.number > 0]


def step_with_noise(model: mujoco.MjModel, *, seconds: float = SECONDS,
                    seed: int = 0) -> mujoco.MjData:
    """Step a fresh MjData of ``model`` for ``seconds`` [s] under the noise of the module
    docstring (numpy Generator seeded by ``seed``); returns the data."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    limited = model.actuator_ctrllimited.astype(bool)
    lo, hi = model.actuator_ctrlrange[limited].T
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    dofs = model.jnt_dofadr[hinges]
    for _ in range(round(seconds / model.opt.timestep)):
        if model.nu:
            ctrl = rng.normal(scale=CTRL_NOISE, size=model.nu)
            ctrl[limited] = np.clip(ctrl[limited], lo, hi)
            data.ctrl[:] = ctrl
        else:
            data.qfrc_applied[dofs] = rng.normal(scale=FORCE_NOISE, size=dofs.size)
        mujoco.mj_step(model, data)
    return data


def test_the_glob_finds_every_committed_model():
    found = {p.relative_to(MODELS).as_posix() for p in FILES}
    expected = set(mjcf.generated_files())
    assert expected and expected <= found, f"not found under {MODELS}: {sorted(expected - found)}"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.relative_to(MODELS).as_posix())
def test_model_steps_without_warnings(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    rel = path.relative_to(MODELS).as_posix()
    data = step_with_noise(model)
    assert data.time == pytest.approx(SECONDS)
    raised = warnings(data)
    assert not raised, f"models/{rel}: MuJoCo warnings after {SECONDS} s: {', '.join(raised)}"
    for name in ("qpos", "qvel", "qacc", "act"):
        x = getattr(data, name)
        assert np.all(np.isfinite(x)), f"models/{rel}: non-finite {name} after {SECONDS} s"
    assert np.abs(data.qvel).max() > 0.0                 # the inputs moved it


@pytest.mark.parametrize("rel, bad, warning", [
    ("scenes/paper_single_viscous_servo.xml", "ctrl", "mjWARN_BADCTRL"),
    ("snake/snake_planar.xml", "qfrc_applied", "mjWARN_BADQACC"),
])
def test_a_bad_input_is_seen_as_a_warning(rel, bad, warning):
    """Control for the test above: a NaN input makes MuJoCo warn, and warnings() names it."""
    model = mujoco.MjModel.from_xml_path(str(MODELS / rel))
    data = mujoco.MjData(model)
    getattr(data, bad)[-1] = np.nan
    mujoco.mj_step(model, data)
    assert [w.split()[0] for w in warnings(data)] == [warning]
