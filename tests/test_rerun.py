"""The rerun sink: a recording written from a short run reads back with the run's own values.

Recordings are read with ``rerun.chunk.RrdReader`` (chunks -> Arrow record batches), not with
the sink's own reader only, so the test checks the file, not the writer's idea of it.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from snake_mj.core import config  # noqa: E402
from snake_mj.simulation.derived import link_poses  # noqa: E402
from snake_mj.simulation.record import SIGNALS, RunRecord  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402
from snake_mj.presentation import rrd as rerun_sink  # noqa: E402
from snake_mj.presentation.rrd import write_rrd  # noqa: E402
from snake_mj.presentation.rrd import read_scalars  # noqa: E402


def _chunks(path, store=None):
    reader = RrdReader(path)
    return list(reader.stream(store=store))


def _temporal(path, entity: str):
    """Concatenated record-batch columns of the temporal chunks of ``entity``, sorted by step."""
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
    order = np.argsort(rows["step"], kind="stable")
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


EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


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
        for rel in ("speed/vt", "speed/vt_ref", "speed/vn", "heading/theta", "heading/theta_ref",
                    "joints/phi", "joints/phi_ref", "gait/lambda_dot", "gait/phi_o",
                    "errors/cross_track", "errors/pt_err", "errors/sync_err", "errors/heading_err"):
            assert f"/robots/{rid}/{rel}" in entities
        for rel in ("links", "com", "com_path", "los_target", "los"):
            assert f"/world/robots/{rid}/{rel}" in entities
        assert f"/world/paths/{rid}" in entities
    assert {"/world/formation/frp", "/world/formation/slots", "/provenance/scenario",
            "/provenance/run"} <= entities
    temporal = [ch for ch in chunks if not ch.is_static and not ch.entity_path.startswith("/__")]
    assert temporal
    for ch in temporal:
        assert set(ch.timeline_names) == {"sim_time", "step"}, ch.entity_path
    # each signal entity carries every sample exactly once
    assert sum(ch.num_rows for ch in temporal if ch.entity_path == "/robots/2/speed/vt") == len(run.t)


def test_values_equal_the_run(run, rrd):
    cols = _temporal(rrd, "robots/2/speed/vt")
    np.testing.assert_array_equal(np.array(cols["step"]), np.arange(len(run.t)))
    np.testing.assert_array_equal(np.array(cols["sim_time"]), np.round(run.t * 1e9).astype(np.int64))
    vt = np.array([row[0] for row in cols["Scalars:scalars"]])
    np.testing.assert_array_equal(vt, run["vt"][:, 1])
    # joint signals: one entity per robot and signal, instance i-1 = joint i
    phi = np.array(_temporal(rrd, "robots/3/joints/phi")["Scalars:scalars"])
    assert phi.shape == run["phi"][:, 2].shape
    np.testing.assert_array_equal(phi, run["phi"][:, 2])
    # the sink's own reader agrees; bool guards are 0/1
    t, step, ct = read_scalars(rrd, "robots/1/errors/cross_track")
    np.testing.assert_allclose(t, run.t, atol=1e-9)
    np.testing.assert_array_equal(ct, run["cross_track"][:, 0])
    _, _, guard = read_scalars(rrd, "robots/1/guards/vt_guard")
    np.testing.assert_array_equal(guard, run["vt_guard"][:, 0].astype(float))
    _, _, phi_ref = read_scalars(rrd, "robots/1/joints/phi_ref")
    np.testing.assert_array_equal(phi_ref, run["phi_ref"][:, 0])


def test_series_styles(rrd):
    style = _static(rrd, "robots/2/speed/vt")
    assert style["SeriesLines:names"] == ["r2 vt"]
    assert len(_static(rrd, "robots/1/joints/phi")["SeriesLines:names"]) == 9


def test_scene_capsules_follow_link_poses(run, rrd):
    poses = link_poses(run)
    cols = _temporal(rrd, "world/robots/2/links")
    assert len(cols["step"]) == len(run.t)
    k = 150
    tr = np.array(cols["Capsules3D:translations"][k])
    q = np.array(cols["Capsules3D:quaternions"][k])
    static = _static(rrd, "world/robots/2/links")
    length = static["Capsules3D:lengths"][0]
    assert length == pytest.approx(run.scenario.robot.link_length - 2 * run.scenario.mujoco.link_radius)
    u, w = q[:, :3], q[:, 3:]
    axis = np.array([0.0, 0.0, length])
    end = tr + axis + 2 * w * np.cross(u, axis) + 2 * np.cross(u, np.cross(u, axis))
    mid = 0.5 * (tr + end)
    np.testing.assert_allclose(mid[:, :2], poses[k, 1, :, :2], atol=1e-5)
    np.testing.assert_allclose(mid[:, 2], 0.0, atol=1e-6)
    angle = np.arctan2(end[:, 1] - tr[:, 1], end[:, 0] - tr[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (angle - poses[k, 1, :, 2]))), 0.0, atol=1e-5)
    # formation reference point and slots
    robots = run.scenario.formation.robots
    d_x = np.array([rb.offset_x for rb in robots])
    x_frp = (run["px"][k] - d_x).mean()
    slots = np.array(_temporal(rrd, "world/formation/slots")["Points3D:positions"][k])
    np.testing.assert_allclose(slots[:, 0], x_frp + d_x, atol=1e-5)
    np.testing.assert_allclose(slots[:, 1], [rb.y_path for rb in robots])
    # LOS target: Δ ahead of p̄ on the robot's own path
    target = np.array(_temporal(rrd, "world/robots/1/los_target")["Points3D:positions"][k][0])
    np.testing.assert_allclose(target[:2], [run["pbar_x"][k, 0] + run.scenario.guidance.look_ahead,
                                            robots[0].y_path], atol=1e-5)


def test_blueprint_stored(rrd):
    reader = RrdReader(rrd)
    (bp,) = reader.blueprints()
    names, classes = set(), set()
    for ch in reader.stream(store=bp):
        batch = ch.to_record_batch()
        for column, found in (("ViewBlueprint:display_name", names),
                              ("ViewBlueprint:class_identifier", classes)):
            if column in batch.schema.names:
                found.update(v for row in batch.column(column).to_pylist() for v in (row or []))
    assert {"3D", "TimeSeries", "TextDocument"} <= classes
    assert "plane" in names
    assert any(n.startswith("tracking errors") for n in names)
    assert any(n.startswith("synchronisation") for n in names)
    assert any("λ̇" in n for n in names) and any("φ_o" in n for n in names)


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


def test_docstring_table_in_sync():
    assert rerun_sink.entity_table() in rerun_sink.__doc__
    missing = sorted(set(SIGNALS) - set(rerun_sink.SIGNAL_GROUPS) - set(rerun_sink.SCENE_SIGNALS))
    assert not missing, f"signals without an entity group (add to SIGNAL_GROUPS): {missing}"


def _with(run, **changes) -> RunRecord:
    return dataclasses.replace(run, **changes)


def test_record_without_optional_signals(run, tmp_path):
    signals = {k: v for k, v in run.signals.items() if k not in ("phi_o", "lambda_dot", "theta_ref")}
    signals["heading_err"] = np.full_like(run["heading_err"], np.nan)  # derived from a missing ref
    signals["my_extra"] = np.ones((len(run.t), run.n_robots, 2))
    path = write_rrd(_with(run, signals=signals), tmp_path / "x.rrd")
    entities = {ch.entity_path for ch in _chunks(path)}
    assert "/robots/1/gait/phi_o" not in entities and "/robots/1/errors/heading_err" not in entities
    assert "/robots/1/speed/vt" in entities
    _, _, extra = read_scalars(path, "robots/3/other/my_extra")
    assert extra.shape == (len(run.t), 2)
    assert not list(tmp_path.glob("*.part"))


def test_partial_and_empty_records(run, tmp_path):
    k = 57
    partial = _with(run, t=run.t[:k], signals={n: v[:k] for n, v in run.signals.items()},
                    meta={**run.meta, "completed": False, "failure": "plant diverged at t = 0.57 s"})
    path = write_rrd(partial, tmp_path / "partial.rrd")
    _, step, vt = read_scalars(path, "robots/1/speed/vt")
    np.testing.assert_array_equal(vt, run["vt"][:k, 0])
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
    steps = _temporal(path, "world/robots/1/com")["step"]
    assert steps[0] == 0 and steps[-1] == len(run.t) - 1 and len(steps) == 31
    assert len(read_scalars(path, "robots/1/speed/vt")[2]) == len(run.t)  # signals stay full rate


def test_failure_removes_the_part_file(run, tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(rerun_sink, "_scene", boom)
    with pytest.raises(RuntimeError, match="boom"):
        write_rrd(run, tmp_path / "run.rrd")
    assert list(tmp_path.iterdir()) == []
