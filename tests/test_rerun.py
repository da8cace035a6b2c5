"""The rerun sink: a recording written from a short run reads back with the run's own values.

Recordings are read with ``rerun.chunk.RrdReader`` (chunks -> Arrow record batches), not with
the sink's own reader only, so the test checks the file, not the writer's idea of it.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from snake_mj.core import config  # noqa: E402
from snake_mj.core.palette import FRP_RGB, robot_rgb  # noqa: E402
from snake_mj.simulation.derived import link_poses  # noqa: E402
from snake_mj.simulation.record import SIGNALS, RunRecord  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402
from snake_mj.presentation import rrd as rerun_sink  # noqa: E402
from snake_mj.presentation.rrd import write_rrd  # noqa: E402
from snake_mj.presentation.rrd import read_scalars  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"


@functools.lru_cache(maxsize=16)
def _read(path: str, mtime_ns: int) -> tuple:
    return tuple(RrdReader(path).stream())


def _chunks(path):
    """Every chunk of the recording at ``path`` (read once per file version)."""
    return list(_read(str(path), os.stat(path).st_mtime_ns))


def _temporal(path, entity: str):
    """Concatenated record-batch columns of the temporal chunks of ``entity``, sorted by time."""
    rows: dict[str, list] = {}
    for ch in _chunks(path):
        if ch.entity_path != "/" + entity or ch.is_static:
            continue
        batch = ch.to_record_batch()
        for name in batch.schema.names:
            col = batch.column(name)
            if name == "sim_time":  # duration[ns] -> int ns (to_pylist would round to µs)
                col = col.cast("int64")
            rows.setdefault(name, []).extend(col.to_pylist())
    assert rows, f"no temporal chunk for {entity}"
    order = np.argsort(rows["sim_time"], kind="stable")
    return {k: [v[i] for i in order] for k, v in rows.items()}


def _static(path, entity: str) -> dict:
    """The static components of ``entity``; one-element batches (properties) unwrapped."""
    out = {}
    for ch in _chunks(path):
        if ch.entity_path == "/" + entity and ch.is_static:
            batch = ch.to_record_batch()
            out.update({n: batch.column(n).to_pylist()[-1] for n in batch.schema.names})
    if entity.startswith("__properties"):
        out = {k: v[0] if isinstance(v, list) and len(v) == 1 else v for k, v in out.items()}
    return out


def _series(path, entity: str) -> dict[str, np.ndarray]:
    """Legend name -> (T,) values of every series of the scalar entity ``entity``."""
    values = np.array(_temporal(path, entity)["Scalars:scalars"])
    names = _static(path, entity)["SeriesLines:names"]
    assert values.shape[1] == len(names)
    return {n: values[:, i] for i, n in enumerate(names)}


def _packed(rgb, alpha=255) -> int:
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | alpha


@pytest.fixture(scope="module")
def run():
    """3 s of the paper's triangle (experiments/paper_formation.toml) on the simplified plant."""
    return simulate(config.load(EXPERIMENTS / "paper_formation.toml"), plant="simplified", duration=3.0)


@pytest.fixture(scope="module")
def rrd(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("rrd")
    path = write_rrd(run, out / "run.rrd", provenance={"command": "pytest", "out": str(out)})
    return path


def test_file_complete_and_no_part_left(rrd):
    assert rrd.exists() and rrd.stat().st_size > 0
    assert sorted(p.name for p in rrd.parent.iterdir()) == ["run.rrd"]
    (rec,) = RrdReader(rrd).recordings()
    assert rec.application_id == "snake_mj"


def test_entities_and_timelines(run, rrd):
    chunks = _chunks(rrd)
    entities = {ch.entity_path for ch in chunks}
    for rid in (1, 2, 3):
        for group, names in (("speed", ("vt", "vt_ref", "vn")), ("heading", ("theta", "theta_ref")),
                             ("gait", ("lambda_dot", "phi_o")),
                             ("errors", ("cross_track", "pt_err", "sync_err", "heading_err"))):
            assert f"/robots/{rid}/{group}" in entities
            legend = _static(rrd, f"robots/{rid}/{group}")["SeriesLines:names"]
            assert {f"r{rid} {n}" for n in names} <= set(legend)
        for rel in ("joints/phi", "joints/phi_ref"):
            assert f"/robots/{rid}/{rel}" in entities
        for rel in ("links", "com", "com_path", "los_target", "los"):
            assert f"/world/robots/{rid}/{rel}" in entities
        assert f"/world/paths/{rid}" in entities
    assert {"/world/formation/frp", "/world/formation/slots", "/provenance/scenario",
            "/provenance/run"} <= entities
    assert not any(e.startswith("/robots/1/speed/") for e in entities)  # series, not entities
    temporal = [ch for ch in chunks if not ch.is_static and not ch.entity_path.startswith("/__")]
    assert temporal
    for ch in temporal:  # one timeline: no `step` duplicating sim_time
        assert set(ch.timeline_names) == {"sim_time"}, ch.entity_path
    # each signal entity carries every sample exactly once
    assert sum(ch.num_rows for ch in temporal if ch.entity_path == "/robots/2/speed") == len(run.t)
    # one entity per robot and group or joint signal: 7 groups + 6 joint signals per robot
    scalar = {ch.entity_path for ch in temporal if ch.entity_path.startswith("/robots/")}
    assert len(scalar) == 3 * (7 + 6)


def test_values_equal_the_run(run, rrd):
    cols = _temporal(rrd, "robots/2/speed")
    np.testing.assert_array_equal(np.array(cols["sim_time"]), np.round(run.t * 1e9).astype(np.int64))
    assert "step" not in cols
    vt = _series(rrd, "robots/2/speed")["r2 vt"]
    np.testing.assert_array_equal(vt, run["vt"][:, 1])
    # joint signals: one entity per robot and signal, instance i-1 = joint i
    phi = np.array(_temporal(rrd, "robots/3/joints/phi")["Scalars:scalars"])
    assert phi.shape == run["phi"][:, 2].shape
    np.testing.assert_array_equal(phi, run["phi"][:, 2])
    # the sink's own reader agrees; bool guards are 0/1
    t, step, ct = read_scalars(rrd, "robots/1/errors/cross_track")
    np.testing.assert_allclose(t, run.t, atol=1e-9)
    np.testing.assert_array_equal(step, np.arange(len(run.t)))
    np.testing.assert_array_equal(ct, run["cross_track"][:, 0])
    _, _, guard = read_scalars(rrd, "robots/1/guards/vt_guard")
    np.testing.assert_array_equal(guard, run["vt_guard"][:, 0].astype(float))
    _, _, phi_ref = read_scalars(rrd, "robots/1/joints/phi_ref")
    np.testing.assert_array_equal(phi_ref, run["phi_ref"][:, 0])
    _, _, speed = read_scalars(rrd, "robots/3/speed")  # a whole group: (T, k)
    assert speed.shape == (len(run.t), len(_static(rrd, "robots/3/speed")["SeriesLines:names"]))
    with pytest.raises(KeyError):
        read_scalars(rrd, "robots/1/speed/no_such_signal")


def test_every_signal_plotted_or_drawn(run, rrd):
    """Every signal of SIGNALS the run has is read back equal for every robot, or is drawn."""
    scene = {ch.entity_path for ch in _chunks(rrd) if ch.entity_path.startswith("/world/robots/1/")}
    ids = [rb.id for rb in run.scenario.formation.robots]
    groups: dict[str, dict[str, np.ndarray]] = {}
    checked = 0
    for name in SIGNALS:
        if name not in run.signals:
            continue
        if name in rerun_sink.SCENE_SIGNALS:
            assert "/world/robots/1/links" in scene
            continue
        values = np.asarray(run[name], dtype=float)
        for j, rid in enumerate(ids):
            group = rerun_sink.SIGNAL_GROUPS[name]
            if values.ndim == 3:
                got = np.array(_temporal(rrd, f"robots/{rid}/{group}/{name}")["Scalars:scalars"])
            else:
                path = f"robots/{rid}/{group}"
                series = groups.setdefault(path, _series(rrd, path))
                got = series[f"r{rid} {name}"]
            np.testing.assert_array_equal(got, values[:, j], err_msg=f"{name} robot {rid}")
            checked += 1
    assert checked >= 3 * 39


def test_series_styles(run, rrd):
    style = _static(rrd, "robots/2/speed")
    assert style["SeriesLines:names"] == ["r2 vt", "r2 vt_ref", "r2 vt_ref_dot", "r2 vn", "r2 vbar_n"]
    colors, widths = style["SeriesLines:colors"], style["SeriesLines:widths"]
    assert colors[0] == _packed(robot_rgb(1)) and colors[3] == _packed(robot_rgb(1))
    assert colors[1] != colors[0] and widths[1] < widths[0]  # the reference: lighter, thinner
    assert len(_static(rrd, "robots/1/joints/phi")["SeriesLines:names"]) == 9
    assert len(set(_static(rrd, "robots/1/joints/phi")["SeriesLines:colors"])) == 9  # a hue per joint
    assert _static(rrd, "world/formation/frp")["Points3D:colors"] == [_packed(FRP_RGB)]
    assert _static(rrd, "world/robots/3/links")["Capsules3D:colors"][0] == _packed(robot_rgb(2))
    # styles are static only: no temporal chunk carries a style component
    for ch in _chunks(rrd):
        if not ch.is_static:
            names = ch.to_record_batch().schema.names
            assert not any(n.startswith("SeriesLines:") or n.endswith(":colors") for n in names)


def test_scene_capsules_follow_link_poses(run, rrd):
    poses = link_poses(run)
    cols = _temporal(rrd, "world/robots/2/links")
    assert len(cols["sim_time"]) == len(run.t)
    k = 150
    tr = np.array(cols["Capsules3D:translations"][k])
    q = np.array(cols["Capsules3D:quaternions"][k])
    static = _static(rrd, "world/robots/2/links")
    length = static["Capsules3D:lengths"][0]
    assert length == pytest.approx(run.scenario.robot.link_length - 2 * run.scenario.mujoco.link_radius)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    u, w = q[:, :3], q[:, 3:]
    axis = np.array([0.0, 0.0, length])
    end = tr + axis + 2 * w * np.cross(u, axis) + 2 * np.cross(u, np.cross(u, axis))
    mid = 0.5 * (tr + end)
    np.testing.assert_allclose(mid[:, :2], poses[k, 1, :, :2], atol=1e-5)
    np.testing.assert_allclose(mid[:, 2], 0.0, atol=1e-6)
    np.testing.assert_allclose(end[:, 2], 0.0, atol=1e-6)
    angle = np.arctan2(end[:, 1] - tr[:, 1], end[:, 0] - tr[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (angle - poses[k, 1, :, 2]))), 0.0, atol=1e-5)
    # formation reference point and slots
    robots = run.scenario.formation.robots
    d_x = np.array([rb.offset_x for rb in robots])
    x_frp = (run["px"][k] - d_x).mean()
    slots = np.array(_temporal(rrd, "world/formation/slots")["Points3D:positions"][k])
    np.testing.assert_allclose(slots[:, 0], x_frp + d_x, atol=1e-5)
    np.testing.assert_allclose(slots[:, 1], [rb.y_path for rb in robots])
    frp = np.array(_temporal(rrd, "world/formation/frp")["Points3D:positions"][k][0])
    np.testing.assert_allclose(frp[:2], [x_frp, np.mean([rb.y_path for rb in robots])], atol=1e-5)
    # LOS target: Δ ahead of p̄ on the robot's own path; the line of sight ends there
    target = np.array(_temporal(rrd, "world/robots/1/los_target")["Points3D:positions"][k][0])
    np.testing.assert_allclose(target[:2], [run["pbar_x"][k, 0] + run.scenario.guidance.look_ahead,
                                            robots[0].y_path], atol=1e-5)
    (los,) = _temporal(rrd, "world/robots/1/los")["LineStrips3D:strips"][k]
    np.testing.assert_allclose(np.array(los), [[run["pbar_x"][k, 0], run["pbar_y"][k, 0], 0.0], target],
                               atol=1e-5)
    # centre of mass point and trail
    com = np.array(_temporal(rrd, "world/robots/3/com")["Points3D:positions"][k][0])
    np.testing.assert_allclose(com[:2], [run["px"][k, 2], run["py"][k, 2]], atol=1e-5)
    (trail,) = _static(rrd, "world/robots/3/com_path")["LineStrips3D:strips"]
    assert len(trail) == len(run.t)


def test_blueprint_stored(rrd):
    reader = RrdReader(rrd)
    (bp,) = reader.blueprints()
    names, classes, visible, timelines = set(), set(), [], set()
    for ch in reader.stream(store=bp):
        batch = ch.to_record_batch()
        for column, found in (("ViewBlueprint:display_name", names),
                              ("ViewBlueprint:class_identifier", classes),
                              ("TimePanelBlueprint:timeline", timelines)):
            if column in batch.schema.names:
                found.update(v for row in batch.column(column).to_pylist() for v in (row or []))
        if "SeriesLines:visible_series" in batch.schema.names:
            visible.append((ch.entity_path, batch.column("SeriesLines:visible_series").to_pylist()[-1]))
    assert {"3D", "TimeSeries", "TextDocument"} <= classes
    assert "plane" in names
    assert any(n.startswith("tracking errors") for n in names)
    assert any(n.startswith("synchronisation") for n in names)
    assert any("λ̇" in n for n in names) and any("φ_o" in n for n in names)
    assert timelines == {"sim_time"}
    # the overview plots pick their series of a group entity: e.g. only sync_err of `errors`
    errors = ["cross_track", "heading_err", "vt_err", "pt_err", "joint_err", "sync_err"]
    assert [n == "sync_err" for n in errors] in [v for _, v in visible]
    assert [n in ("vt", "vt_ref", "vn") for n in ("vt", "vt_ref", "vt_ref_dot", "vn", "vbar_n")] \
        in [v for _, v in visible]
    assert all("/robots/" in p for p, _ in visible)


def test_provenance(run, rrd):
    props = _static(rrd, "__properties/provenance")
    assert props["plant"] == "simplified"
    assert props["controller"] == run.meta["controller"]
    assert props["seed"] == run.scenario.simulation.seed
    assert props["completed"] is True
    assert props["command"] == "pytest"  # caller-supplied
    rev = props["git_revision"]
    assert rev == "unknown" or len(rev) == 40
    for key in ("snake_mj_version", "numpy_version", "mujoco_version", "rerun_version"):
        assert props[key]
    (text,) = _static(rrd, "provenance/scenario")["TextDocument:text"]
    assert config.from_dict(tomllib.loads(text)) == run.scenario
    assert props["scenario_toml"] == text
    assert "git_revision" in _static(rrd, "provenance/run")["TextDocument:text"][0]


def test_provenance_value_may_change_type(run, tmp_path):
    """rr.AnyValues caches a name's type per process; the sink types each value itself."""
    short = dataclasses.replace(run, t=run.t[:5], signals={n: v[:5] for n, v in run.signals.items()})
    write_rrd(short, tmp_path / "a.rrd", provenance={"flag": True}, scene=False)
    write_rrd(short, tmp_path / "b.rrd", provenance={"flag": "unknown"}, scene=False)
    assert _static(tmp_path / "a.rrd", "__properties/provenance")["flag"] is True
    assert _static(tmp_path / "b.rrd", "__properties/provenance")["flag"] == "unknown"


def test_entity_table_in_sync():
    doc = (ROOT / "docs" / "rerun.md").read_text(encoding="utf-8")
    assert rerun_sink.entity_table() in doc
    missing = sorted(set(SIGNALS) - set(rerun_sink.SIGNAL_GROUPS) - set(rerun_sink.SCENE_SIGNALS)
                     - set(rerun_sink.FAULT_SIGNALS))
    assert not missing, f"signals without an entity group (add to SIGNAL_GROUPS): {missing}"


def _with(run, **changes) -> RunRecord:
    return dataclasses.replace(run, **changes)


def test_record_without_optional_signals(run, tmp_path):
    signals = {k: v for k, v in run.signals.items() if k not in ("phi_o", "lambda_dot", "theta_ref")}
    signals["heading_err"] = np.full_like(run["heading_err"], np.nan)  # derived from a missing ref
    signals["my_extra"] = np.ones((len(run.t), run.n_robots, 2))
    path = write_rrd(_with(run, signals=signals), tmp_path / "x.rrd")
    entities = {ch.entity_path for ch in _chunks(path)}
    assert "/robots/1/speed" in entities
    assert "r1 phi_o" not in _static(path, "robots/1/gait")["SeriesLines:names"]
    assert "r1 heading_err" not in _static(path, "robots/1/errors")["SeriesLines:names"]
    with pytest.raises(KeyError):
        read_scalars(path, "robots/1/gait/phi_o")
    _, _, extra = read_scalars(path, "robots/3/other/my_extra")
    assert extra.shape == (len(run.t), 2)
    np.testing.assert_array_equal(extra, 1.0)
    assert not list(tmp_path.glob("*.part"))


def test_partial_and_empty_records(run, tmp_path):
    k = 57
    partial = _with(run, t=run.t[:k], signals={n: v[:k] for n, v in run.signals.items()},
                    meta={**run.meta, "completed": False, "failure": "plant diverged at t = 0.57 s"})
    path = write_rrd(partial, tmp_path / "partial.rrd")
    _, step, vt = read_scalars(path, "robots/1/speed/vt")
    np.testing.assert_array_equal(vt, run["vt"][:k, 0])
    np.testing.assert_array_equal(step, np.arange(k))
    props = _static(path, "__properties/provenance")
    assert props["completed"] is False and "diverged" in props["failure"]
    empty = _with(run, t=np.zeros(0), signals={}, meta={"completed": False, "failure": "at t = 0"})
    path = write_rrd(empty, tmp_path / "empty.rrd")
    assert "/provenance/scenario" in {ch.entity_path for ch in _chunks(path)}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.rrd", "partial.rrd"]


def test_recorded_link_poses_drawn_not_plotted(run, tmp_path):
    poses = link_poses(run) + np.array([0.5, 0.0, 0.0])  # shifted: the recorded ones must be used
    path = write_rrd(_with(run, signals={**run.signals, "link_pose": poses}), tmp_path / "mj.rrd")
    entities = {ch.entity_path for ch in _chunks(path)}
    assert not any("link_pose" in e for e in entities)
    cols = _temporal(path, "world/robots/1/links")
    tr = np.array(cols["Capsules3D:translations"][10])
    assert np.abs(tr[:, 0] - link_poses(run)[10, 0, :, 0]).min() > 0.3


def test_scene_subsampled(run, tmp_path):
    path = write_rrd(run, tmp_path / "sub.rrd", scene_hz=10.0)
    ns = _temporal(path, "world/robots/1/com")["sim_time"]
    assert ns[0] == 0 and ns[-1] == round(run.t[-1] * 1e9) and len(ns) == 31
    assert len(read_scalars(path, "robots/1/speed/vt")[2]) == len(run.t)  # signals stay full rate


def test_failure_removes_the_part_file(run, tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(rerun_sink, "_scene", boom)
    with pytest.raises(RuntimeError, match="boom"):
        write_rrd(run, tmp_path / "run.rrd")
    assert list(tmp_path.iterdir()) == []


def _rerun_cli() -> str | None:
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def test_rerun_cli_verifies_the_file(rrd):
    """`rerun rrd verify` (the installed viewer's own loader) reads every component."""
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("no rerun command")
    out = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "RERUN_ANALYTICS": "false"})
    assert out.returncode == 0, out.stdout + out.stderr
    assert "verified without error" in out.stdout + out.stderr
