"""The rerun sink: a recording written from a short run reads back with the run's own values.

Recordings are read with ``rerun.chunk.RrdReader`` (chunks -> Arrow record batches), not with
the sink's own reader only, so the test checks the file, not the writer's idea of it.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")
from rerun.blueprint import Corner2D  # noqa: E402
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
        for group, names in (("speed", ("vn", "vbar_n")), ("heading", ("theta", "theta_ref")),
                             ("gait", ("lambda", "u_lambda")), ("errors", ("vt_err", "joint_err"))):
            assert f"/robots/{rid}/{group}" in entities
            legend = _static(rrd, f"robots/{rid}/{group}")["SeriesLines:names"]
            assert {f"r{rid} {n}" for n in names} <= set(legend)
        # the overview's signals are entities of their own, one series each
        for rel in ("speed/vt", "speed/vt_ref", "gait/lambda_dot", "gait/phi_o", "errors/cross_track",
                    "errors/pt_err", "errors/sync_err", "errors/heading_err"):
            assert _static(rrd, f"robots/{rid}/{rel}")["SeriesLines:names"] == [f"r{rid} {rel.split('/')[1]}"]
        for rel in ("joints/phi", "joints/phi_ref"):
            assert f"/robots/{rid}/{rel}" in entities
        for rel in ("links", "com", "com_path", "los_target", "los"):
            assert f"/world/robots/{rid}/{rel}" in entities
        assert f"/world/paths/{rid}" in entities
    assert {"/world/formation/frp", "/world/formation/slots", "/provenance/scenario",
            "/provenance/run"} <= entities
    assert "/robots/1/speed/vn" not in entities  # a series of the group, not an entity
    temporal = [ch for ch in chunks if not ch.is_static and not ch.entity_path.startswith("/__")]
    assert temporal
    for ch in temporal:  # one timeline: no `step` duplicating sim_time
        assert set(ch.timeline_names) == {"sim_time"}, ch.entity_path
    # each signal entity carries every sample exactly once
    assert sum(ch.num_rows for ch in temporal if ch.entity_path == "/robots/2/speed") == len(run.t)
    # one entity per robot and group, joint signal or overview signal: 7 + 6 + 8 per robot
    scalar = {ch.entity_path for ch in temporal if ch.entity_path.startswith("/robots/")}
    assert len(scalar) == 3 * (7 + 6 + 8)


def test_values_equal_the_run(run, rrd):
    cols = _temporal(rrd, "robots/2/speed")
    np.testing.assert_array_equal(np.array(cols["sim_time"]), np.round(run.t * 1e9).astype(np.int64))
    assert "step" not in cols
    vn = _series(rrd, "robots/2/speed")["r2 vn"]
    np.testing.assert_array_equal(vn, run["vn"][:, 1])
    vt = _series(rrd, "robots/2/speed/vt")["r2 vt"]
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
            if rerun_sink.own_entity(name, values.ndim):
                got = np.array(_temporal(rrd, f"robots/{rid}/{group}/{name}")["Scalars:scalars"])
                got = got[:, 0] if values.ndim == 2 else got
            else:
                path = f"robots/{rid}/{group}"
                series = groups.setdefault(path, _series(rrd, path))
                got = series[f"r{rid} {name}"]
            np.testing.assert_array_equal(got, values[:, j], err_msg=f"{name} robot {rid}")
            checked += 1
    assert checked >= 3 * 39


def test_series_styles(run, rrd):
    style = _static(rrd, "robots/2/heading")
    assert style["SeriesLines:names"] == ["r2 theta", "r2 v_theta", "r2 theta_ref", "r2 theta_ref_dot",
                                          "r2 theta_los"]
    colors, widths = style["SeriesLines:colors"], style["SeriesLines:widths"]
    assert colors[0] == _packed(robot_rgb(1)) and colors[1] == _packed(robot_rgb(1))
    assert colors[2] != colors[0] and widths[2] < widths[0]  # the reference: lighter, thinner
    vt, vt_ref = _static(rrd, "robots/2/speed/vt"), _static(rrd, "robots/2/speed/vt_ref")
    assert vt["SeriesLines:colors"] == [_packed(robot_rgb(1))]
    assert vt_ref["SeriesLines:colors"] != vt["SeriesLines:colors"]
    assert vt_ref["SeriesLines:widths"][0] < vt["SeriesLines:widths"][0]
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


def _blueprint(path) -> dict[str, dict]:
    """The stored blueprint of the recording at ``path``: blueprint entity path (``view/<id>``,
    ``container/<id>``, ``view/<id>/PlotLegend``, ...) -> its last value of each component."""
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    out: dict[str, dict] = {}
    for ch in reader.stream(store=bp):
        batch = ch.to_record_batch()
        values = out.setdefault(ch.entity_path.strip("/"), {})
        for name in batch.schema.names:
            if ":" in name:
                values[name.split(":", 1)[1]] = batch.column(name).to_pylist()[-1]
    return out


def _views(bp: dict, container: str) -> list[str]:
    """The views below ``container`` (depth first, in layout order)."""
    found = []
    for item in bp[container].get("contents") or []:
        found += [item] if item.startswith("view/") else _views(bp, item)
    return found


def _tab(bp: dict, name: str) -> str:
    (tab,) = [k for k, v in bp.items() if k.startswith("container/") and v.get("display_name") == [name]]
    return tab


def _panel(bp: dict, view: str, rrd) -> dict:
    """What the view ``view`` plots, from the file alone: title, unit of its title, series
    (legend name -> entity), legend corner and visibility."""
    (title,) = bp[view]["display_name"]
    unit = re.fullmatch(r".* \[([^\]]+)\]", title)
    series = {}
    for query in bp[f"{view}/ViewContents"]["query"]:
        op, entity = query.split(" ", 1)
        assert op == "+" and "*" not in entity, query  # whole entities, nothing filtered out
        for name in _static(rrd, entity.lstrip("/"))["SeriesLines:names"]:
            series[name] = entity
    legend = bp.get(f"{view}/PlotLegend", {})
    return {"title": title, "unit": unit and unit.group(1), "series": series,
            "corner": (legend.get("corner") or [None])[0], "legend": (legend.get("visible") or [True])[0]}


def _unit_of(series: str) -> str:
    """The unit (SIGNALS) of the signal a legend entry ``r{id} {signal}[i]`` names."""
    signal = re.fullmatch(r"r\d+ (\w+?)(\[\d+\])?", series).group(1)
    return SIGNALS[signal][0]


def test_every_panel_one_unit_and_its_series_named_per_robot(run, rrd):
    """The dashboard read back from the file: each plot's entities, series and title unit."""
    bp = _blueprint(rrd)
    entities = {ch.entity_path for ch in _chunks(rrd)}
    ids = [rb.id for rb in run.scenario.formation.robots]
    overview = [_panel(bp, v, rrd) for v in _views(bp, _tab(bp, "overview"))
                if bp[v]["class_identifier"] == ["TimeSeries"]]
    joints = [_panel(bp, v, rrd) for v in _views(bp, _tab(bp, "joints"))]
    assert len(joints) == len(ids)
    for panel in overview + joints:
        assert set(panel["series"].values()) <= entities, panel["title"]
        units = {_unit_of(s) for s in panel["series"]}
        assert units == {panel["unit"]}, (panel["title"], units)   # one unit, the title's
    by_title = {p["title"].split(" [")[0]: p for p in overview}
    want = {"cross-track error p̄_y − y_j": ("cross_track",), "heading error θ − θ_ref": ("heading_err",),
            "position error p_t − p_t,ref": ("pt_err",),
            "synchronisation error (51)": ("sync_err",), "gait frequency λ̇": ("lambda_dot",),
            "velocity v_t, reference v_t,ref": ("vt", "vt_ref"),
            "joint offset φ_o": ("phi_o",)}
    assert set(by_title) == set(want)
    for label, signals in want.items():
        panel = by_title[label]
        # exactly the plotted series, every robot's: nothing hidden that the legend would list
        assert set(panel["series"]) == {f"r{i} {s}" for i in ids for s in signals}, label
        assert panel["legend"] is True
        # on the right, off the start-up transient (errors decay to zero: top; speeds rise: bottom)
        rising = signals[0] in ("vt", "lambda_dot")
        assert panel["corner"] == (Corner2D.RightBottom if rising else Corner2D.RightTop).value, label
    for panel, rid in zip(joints, ids):
        assert panel["title"].startswith(f"robot {rid}:")
        assert set(panel["series"]) == {f"r{rid} {s}[{i}]" for s in ("phi", "phi_ref") for i in range(1, 10)}
        assert panel["legend"] is False   # 18 series: the legend would cover the plot
    # no per-view series filter is stored (it left hidden series in the legend)
    assert not any("visible_series" in v for v in bp.values())
    assert {v["class_identifier"][0] for k, v in bp.items() if "class_identifier" in v} == \
        {"3D", "TimeSeries", "TextDocument"}
    assert [n for k, v in bp.items() for n in v.get("timeline", [])] == ["sim_time"]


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
    assert "r1 theta_ref" not in _static(path, "robots/1/heading")["SeriesLines:names"]
    assert not {"/robots/1/gait/phi_o", "/robots/1/errors/heading_err"} & entities
    assert "/robots/1/errors/cross_track" in entities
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


def _rerun_cli() -> list[str] | None:
    """The `rerun` command of the rerun-sdk this process imports (the version that wrote the file)."""
    if importlib.util.find_spec("rerun_cli") is not None:
        return [sys.executable, "-m", "rerun_cli"]
    here = shutil.which("rerun")
    return [here] if here else None


def test_rerun_cli_verifies_the_file(rrd):
    """`rerun rrd verify` (the installed viewer's own loader) reads every component."""
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("no rerun command")
    out = subprocess.run([*cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "RERUN_ANALYTICS": "false"})
    assert out.returncode == 0, out.stdout + out.stderr
    assert "verified without error" in out.stdout + out.stderr
