"""The compiled control period of the MuJoCo plant (kernel.py, capi.py).

- MuJoCo's C functions called by address step exactly as the Python bindings do;
- the address table aliases the arrays it names (mjData's warning counters included);
- a command of another type than JointCommand runs the per-step literal path, which gives
  the compiled path's trajectory for an unchanged law and the subclass's own law otherwise;
- SNAKE_MJ_NO_JIT=1 runs the very same kernels as Python, to rounding the same run.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from helpers import scenario
from snake_mj.control.paper import PaperController
from snake_mj.core import compiled
from snake_mj.core.interface import JointCommand
from snake_mj.plants.mujoco import MujocoPlant, actuation, capi, estimator, friction, kernel
from snake_mj.simulation.runner import simulate

MODES = {"computed_torque": {},
         "servo_joint_law": {"mujoco.actuation": "servo"},
         "servo_reference": {"mujoco.actuation": "servo", "mujoco.servo_setpoint": "reference"}}


def test_kernels_are_compiled_when_numba_is_there():
    for fn in (kernel.run_period, kernel.stage1, friction.viscous_qfrc, actuation.pfl_torque,
               actuation.law_coefficients, estimator.estimate):
        assert hasattr(fn, "py_func") == compiled.enabled()


@pytest.mark.parametrize("friction_model", ["viscous", "coulomb"])
def test_c_calls_by_address_step_like_the_bindings(friction_model):
    sc = scenario(2, **{"mujoco.friction": friction_model})
    m = MujocoPlant(sc).model
    d1, d2 = mujoco.MjData(m), mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for d in (d1, d2):
        d.qvel[:] = np.random.default_rng(1).normal(size=m.nv) * 0.3
    for _ in range(50):
        f = rng.normal(size=m.nv)
        kernel.stage1(capi.FN, m._address, d1._address)
        d1.qfrc_applied[:] = f
        capi.call2(capi.FN[capi.STEP2], m._address, d1._address)
        mujoco.mj_step1(m, d2)
        d2.qfrc_applied[:] = f
        mujoco.mj_step2(m, d2)
    assert np.array_equal(d1.qpos, d2.qpos) and np.array_equal(d1.qvel, d2.qvel)
    res = np.zeros(m.nv)
    vec = rng.normal(size=m.nv)
    capi.call4(capi.FN[capi.MUL_M], m._address, d1._address, res.ctypes.data, vec.ctypes.data)
    want = np.zeros(m.nv)
    mujoco.mj_mulM(m, d1, want, vec)
    assert np.array_equal(res, want)


def test_address_table_aliases_its_arrays():
    d = MujocoPlant(scenario(1)).data
    a, b = np.zeros(5), np.arange(6, dtype=np.int64).reshape(1, 2, 3)
    tab = capi.table([a, b, capi.warning_stats(d), 1234])
    capi.f64_1d(tab[0])[3] = 7.0
    assert a[3] == 7.0
    assert capi.i64_3d(tab[1])[0, 1, 2] == 5
    assert tab[3, 0] == 1234
    stats = capi.i32_2d(tab[2])
    d.warning.number[2] += 3
    assert stats[2, 1] == d.warning.number[2] == 3
    for bad in (np.zeros(6)[::2], np.zeros(3, dtype=np.float32)):
        with pytest.raises(ValueError, match="C-contiguous"):
            capi.table([bad])


_VIEWS = {"f1": "f64_1d", "f2": "f64_2d", "i1": "i64_1d", "capi.i64_3d": "i64_3d",
          "capi.i32_2d": "i32_2d"}


def test_the_kernel_reads_every_slot_by_its_declared_view():
    """kernel.SLOTS is the table's one declaration: run_period reads each slot once, by name
    (``tab[T.name]``), through the view the declaration gives it (a slot read as another type
    would reinterpret its memory; no compiler sees that)."""
    import inspect
    import re

    src = inspect.getsource(kernel.run_period.py_func if compiled.enabled() else kernel.run_period)
    reads = re.findall(r"([\w.]+)\(tab\[T\.(\w+)\]\)", src)
    reads += [(None, name) for name in re.findall(r"tab\[T\.(\w+), 0\]", src)]  # addresses
    declared = dict(kernel.SLOTS)
    assert sorted(name for _, name in reads) == sorted(declared)
    for view, name in reads:
        assert (_VIEWS[view] if view else "addr") == declared[name], name
    assert kernel.N_SLOTS == len(kernel.SLOTS) == len(kernel.T)
    assert [getattr(kernel.T, name) for name, _ in kernel.SLOTS] == list(range(kernel.N_SLOTS))


def test_the_plant_fills_the_slots_by_name_and_type():
    """The plant gives every slot by name; a missing, unknown or mistyped slot is refused."""
    plant = MujocoPlant(scenario(1))
    for (name, view), arr in zip(kernel.SLOTS, plant._arrays):
        assert (view == "addr") == isinstance(arr, (int, np.integer)), name
    values = {name: arr for (name, _), arr in zip(kernel.SLOTS, plant._arrays)}
    table, _ = kernel.slot_table(values)
    assert np.array_equal(table, plant._table)
    with pytest.raises(ValueError, match="missing \\['tau'\\]"):
        kernel.slot_table({k: v for k, v in values.items() if k != "tau"})
    with pytest.raises(ValueError, match="unknown \\['extra'\\]"):
        kernel.slot_table({**values, "extra": np.zeros(1)})
    swapped = {**values, "qpos": values["xipos"], "xipos": values["qpos"]}
    with pytest.raises(ValueError, match="slot 'qpos' takes f64_1d"):
        kernel.slot_table(swapped)
    with pytest.raises(ValueError, match="slot 'count0' takes i64_1d"):
        kernel.slot_table({**values, "count0": np.zeros(2)})


def _command(plant, seed=3) -> JointCommand:
    rng = np.random.default_rng(seed)
    shape = plant.torque.shape
    return JointCommand(*(rng.normal(size=shape) * s for s in (0.01, 0.05, 0.5, 5.0)), 20.0, 5.0)


class Same(JointCommand):
    """A JointCommand subclass that changes nothing: run literally, step by step."""


class Doubled(JointCommand):
    def accel(self, tau, phi, v_phi):
        return 2.0 * super().accel(tau, phi, v_phi)

    def reference(self, tau):
        ref, ref_dot, ref_ddot = super().reference(tau)
        return 2.0 * ref, 2.0 * ref_dot, ref_ddot


@pytest.mark.parametrize("mode", sorted(MODES))
def test_literal_path_runs_the_commands_own_law(mode):
    sc = scenario(2, **MODES[mode])
    plants = [MujocoPlant(sc) for _ in range(3)]
    cmd = _command(plants[0])
    fields = (cmd.phi_ref, cmd.phi_dot_ref, cmd.phi_ddot_ref, cmd.phi_dddot_ref, 20.0, 5.0)
    for p, c in zip(plants, (cmd, Same(*fields), Doubled(*fields))):
        p.record_steps()
        for _ in range(3):
            p.step(c, sc.simulation.dt)
    compiled_run, same, doubled = plants
    assert not compiled_run.law.literal and same.law.literal and doubled.law.literal
    # the set point stepped onto the reference saturates the stiff servos, which amplify the
    # law's rounding (ctrl: 3e-17 apart) some 1e7-fold within a period (measured 2e-9 on qvel)
    atol = 1e-6 if mode == "servo_reference" else 1e-10
    for a, b in ((compiled_run.data.qpos, same.data.qpos), (compiled_run.data.qvel, same.data.qvel),
                 (compiled_run.torque, same.torque), (compiled_run.state().px, same.state().px)):
        np.testing.assert_allclose(a, b, rtol=0, atol=atol)
    np.testing.assert_allclose(compiled_run.data.ctrl, same.data.ctrl, rtol=0, atol=1e-14)
    assert np.abs(doubled.data.qvel - same.data.qvel).max() > 1e-3   # its own law
    if mode == "computed_torque":         # the first physics step's q̈_des is the subclass's law
        jm, c = doubled.joint_map, Doubled(*fields)
        phi, v_phi = jm.to_phi(doubled._q), jm.to_phi(doubled._qd)
        want, base = jm.to_q(c.accel(0.0, phi, v_phi)), jm.to_q(cmd.accel(0.0, phi, v_phi))
        doubled.step(c, sc.simulation.dt)
        np.testing.assert_allclose(doubled.steps["qacc_des"][0], want, rtol=1e-12, atol=1e-12)
        assert np.abs(want - base).max() > 1.0


_CODE = """
import json, sys
from snake_mj.core import compiled, config
from snake_mj.simulation.runner import simulate
sc = config.load(sys.argv[1])
out = {"jit": compiled.enabled()}
for name, changes, duration in json.loads(sys.argv[2]):
    rec = simulate(sc.replace(**changes) if changes else sc, plant="mujoco", duration=duration)
    out[name] = [rec[k][-1].ravel().tolist() for k in ("px", "vt", "phi", "theta")]
print(json.dumps(out))
"""


def test_interpreted_kernels_give_the_same_run(experiments_dir):
    """SNAKE_MJ_NO_JIT=1: the same functions as Python (slowly); the triangle's first 0.2 s
    (0.05 s for Coulomb and the servos) agree with the compiled run to rounding."""
    cases = [("viscous", {}, 0.2), ("coulomb", {"mujoco.friction": "coulomb"}, 0.05),
             ("servo", {"mujoco.actuation": "servo"}, 0.05)]
    path = experiments_dir / "paper_formation.toml"
    env = {**os.environ, "SNAKE_MJ_NO_JIT": "1"}
    res = subprocess.run([sys.executable, "-c", _CODE, str(path), json.dumps(cases)], env=env,
                         capture_output=True, text=True, timeout=600, check=True)
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["jit"] is False
    from snake_mj.core import config
    sc = config.load(path)
    for name, changes, duration in cases:
        rec = simulate(sc.replace(**changes) if changes else sc, plant="mujoco", duration=duration)
        for k, value in zip(("px", "vt", "phi", "theta"), got[name]):
            np.testing.assert_allclose(value, rec[k][-1].ravel(), rtol=0, atol=1e-12,
                                       err_msg=f"{name}: {k}")


def test_closed_loop_is_repeatable_on_a_reused_plant():
    """The kernel's buffers hold no state across reset: a plant reused gives the same run."""
    sc = scenario(2)
    plant = MujocoPlant(sc)
    a = simulate(sc, plant=plant, controller=PaperController(sc), duration=0.3)
    plant.step(_command(plant), sc.simulation.dt)
    b = simulate(sc, plant=plant, controller=PaperController(sc), duration=0.3)
    for k in ("px", "vt", "phi", "theta", "pt"):
        assert np.array_equal(a[k], b[k])


@pytest.mark.parametrize("friction_model", ["viscous", "coulomb"])
def test_pfl_is_the_dense_root_solve(friction_model):
    """pfl_torque (sparse M, elimination per robot, mj_mulM) against the dense formula
    τ = M_au q̈_u + M_aa q̈_a - b_a with q̈_u = M_uu⁻¹ (b_u - M_ua q̈_a)."""
    plant = MujocoPlant(scenario(3, **{"mujoco.friction": friction_model}))
    lay, m, d = plant.layout, plant.model, plant.data
    rng = np.random.default_rng(7)
    for r in range(lay.n_robots):
        plant.set_robot(r, tail_xy=rng.normal(size=2), yaw=rng.uniform(-3, 3),
                        q=rng.uniform(-0.6, 0.6, lay.n_joints), qd=rng.normal(size=lay.n_joints))
    plant.sync()
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    b = rng.normal(size=m.nv)
    qacc_a = rng.normal(size=plant.torque.shape) * 10.0
    tau = plant.pfl.torque(qacc_a, b)
    u = lay.root_nv
    for r in range(lay.n_robots):
        o = r * lay.nv_r
        M = full[o:o + lay.nv_r, o:o + lay.nv_r]
        bu, ba = b[o:o + u], b[o + u:o + lay.nv_r]
        xu = np.linalg.solve(M[:u, :u], bu - M[:u, u:] @ qacc_a[r])
        want = M[u:, :u] @ xu + M[u:, u:] @ qacc_a[r] - ba
        np.testing.assert_allclose(tau[r], want, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(plant.pfl.x[o:o + u], xu, rtol=1e-10, atol=1e-10)
