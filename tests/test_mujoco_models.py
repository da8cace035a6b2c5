"""MuJoCo models: the committed MJCF is what the generator writes, and the conventions hold."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from snake_mj.cli import main
from snake_mj.core import config as cfg
from snake_mj.plants.mujoco import mjcf

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


def test_committed_models_are_up_to_date():
    changed = mjcf.write_models(MODELS, check=True)
    assert not changed, (f"models/ is out of date for {changed}: run "
                         "`snake-mj models --write models/`")


def test_check_entry_point_reports_changes(tmp_path):
    assert main(["models", "--check", str(tmp_path)]) == 1          # nothing there yet
    assert main(["models", "--write", str(tmp_path)]) == 0
    assert main(["models", "--check", str(tmp_path)]) == 0
    (tmp_path / "snake" / "snake.xml").write_text("<mujoco/>", encoding="utf-8")
    assert main(["models", "--check", str(tmp_path)]) == 1


def test_the_committed_manifest_names_the_models():
    """models/manifest.json is what lets `snake-mj models --write models` replace them."""
    manifest = json.loads((MODELS / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["snake_mj_manifest"] == 1
    assert manifest["files"] == sorted(mjcf.generated_files())


def test_write_keeps_a_users_file_unless_forced(tmp_path, capsys):
    mine = tmp_path / "snake" / "snake.xml"
    mine.parent.mkdir()
    mine.write_text("mine", encoding="utf-8")
    assert main(["models", "--write", str(tmp_path)]) == 2
    assert "--write " in capsys.readouterr().err and mine.read_text() == "mine"
    assert not (tmp_path / "manifest.json").exists()
    assert main(["models", "--write", str(tmp_path), "--force"]) == 0
    assert main(["models", "--check", str(tmp_path)]) == 0
    assert main(["models", "--write", str(tmp_path)]) == 0   # its own files: no --force


@pytest.mark.parametrize("rel", sorted(mjcf.generated_files()))
def test_committed_files_load(rel):
    m = mujoco.MjModel.from_xml_path(str(MODELS / rel))
    assert m.nbody >= 11
    if rel.startswith("scenes/"):
        assert m.vis.global_.offwidth == 1280 and m.vis.global_.offheight == 720
        for cam in ("track", "top"):
            assert m.camera(cam).id >= 0
        assert m.cam_mode[m.camera("track").id] == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
        paths = [i for i in range(m.ngeom) if m.geom(i).name.startswith("path")]
        assert paths
        for g in paths:   # visual only
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
            assert m.geom_group[g] == mjcf.PATH_GROUP


def test_link_conventions_and_inertia():
    sc = cfg.Scenario()
    geom = mjcf.SnakeGeometry.from_scenario(sc)
    m = mjcf.robot_spec(geom, "planar").compile()
    d = mujoco.MjData(m)
    n, l, mass = geom.n_links, geom.link_length, geom.link_mass
    mujoco.mj_forward(m, d)
    centres = np.array([d.xipos[m.body(f"link{i}").id] for i in range(1, n + 1)])
    # tail (link 1) to head (link N) along +x at zero angles
    assert np.allclose(centres[:, 0], (np.arange(n) + 0.5) * l)
    for i in range(1, n + 1):
        b = m.body(f"link{i}").id
        assert m.body_mass[b] == pytest.approx(mass)
        ixx, iyy, izz = m.body_inertia[b]
        assert izz == pytest.approx(mass * l * l / 12.0)
        assert 0.0 < ixx < 0.2 * izz
        # a capsule spanning exactly the link
        g = m.geom(f"link{i}")
        assert g.size[0] == pytest.approx(geom.link_radius)
        assert 2 * (g.size[0] + g.size[1]) == pytest.approx(l)
        assert m.geom_contype[g.id] == 0 and m.geom_conaffinity[g.id] == 0
    # q_i = θ_{i+1} - θ_i: joint 3 at +0.4 rad turns links 4..N by +0.4 (counter-clockwise)
    d.qpos[m.joint("joint3").qposadr[0]] = 0.4
    mujoco.mj_forward(m, d)
    ang = [math.atan2(d.ximat[m.body(f"link{i}").id][3], d.ximat[m.body(f"link{i}").id][0])
           for i in range(1, n + 1)]
    assert np.allclose(ang[:3], 0.0) and np.allclose(ang[3:], 0.4)


def test_scene_modes(paper_formation):
    v = mjcf.scene_spec(paper_formation, "viscous").compile()
    c = mjcf.scene_spec(paper_formation, "coulomb").compile()
    assert np.allclose(v.opt.gravity, 0.0)
    assert v.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert v.jnt_type[0] == mujoco.mjtJoint.mjJNT_SLIDE
    assert c.opt.gravity[2] == pytest.approx(-9.81)
    assert not c.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert c.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    n = paper_formation.robot.n_links * paper_formation.n_robots
    assert c.npair == n and v.npair == 0
    mj = paper_formation.mujoco
    for p in range(c.npair):
        assert c.pair_dim[p] == 3
        assert np.allclose(c.pair_friction[p][:2], (mj.mu_t, mj.mu_n))
    for m in (v, c):
        assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
        lay = mjcf.Layout.of(m, [1, 2, 3], paper_formation.robot.n_links)
        assert lay.n_robots == 3


def test_initial_pose_from_scenario():
    sc = cfg.Scenario().replace(**{"formation.robots": [
        {"id": 1, "x0": 1.5, "y0": -2.0, "theta0_deg": 120.0, "vt0": 0.1},
        {"id": 2, "x0": -0.5, "y0": 0.5, "theta0_deg": -30.0, "vt0": 0.05}], "formation.gamma": 1.0})
    for friction in ("viscous", "coulomb"):
        s = sc.replace(**{"mujoco.friction": friction})
        from snake_mj.plants.mujoco import MujocoPlant
        st = MujocoPlant(s).reset()
        assert np.allclose(st.px, [1.5, -0.5], atol=1e-12) and np.allclose(st.py, [-2.0, 0.5], atol=1e-12)
        assert np.allclose(st.theta, np.radians([120.0, -30.0]), atol=1e-12)
        assert np.allclose(st.vt, [0.1, 0.05]) and np.allclose(st.vn, 0.0, atol=1e-12)
        assert np.allclose(st.phi, 0.0) and np.allclose(st.pt, 0.0)
        # qpos0 is the initial pose: the compiled model alone shows it
        m = mjcf.scene_spec(s).compile()
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        cm = d.xipos[m.body("r1_link1").id:m.body("r1_link10").id + 1].mean(0)
        assert np.allclose(cm[:2], [1.5, -2.0])
