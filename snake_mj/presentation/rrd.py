"""Rerun recording (``run.rrd``) of one run: every signal, the plane scene, a layout, provenance.

:func:`write_rrd` writes a headless ``.rrd`` file (no viewer, no network) from a
:class:`~snake_mj.simulation.record.RunRecord` with rerun's public API: ``send_columns`` for
every time series (one timeline, ``sim_time``), static components for styles, a stored
blueprint (:mod:`snake_mj.presentation.rrd_layout`). :func:`read_scalars` reads a signal back. The file format (entity table, scene,
provenance, layout, viewer versions) and the design notes are in ``docs/rerun.md``.
"""

from __future__ import annotations

import colorsys
import functools
import json
import math
import subprocess
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from snake_mj.core import config as cfg
from snake_mj.core.palette import FRP_RGB, robot_rgb
from snake_mj.presentation.rrd_layout import PLOTTED, TIMELINE, blueprint
from snake_mj.simulation.derived import link_poses
from snake_mj.simulation.record import SIGNALS, RunRecord

APPLICATION_ID = "snake_mj"

# signal -> group. A (T, R) signal is one series of the entity robots/{id}/{group}; a joint
# signal (group "joints"), any (T, R, K) signal and a signal an overview plot shows
# (rrd_layout.PLOTTED) is its own entity robots/{id}/{group}/{name} (own_entity).
SIGNAL_GROUPS: dict[str, str] = {
    "phi": "joints", "v_phi": "joints", "u_bar": "joints", "phi_ref": "joints",
    "phi_dot_ref": "joints", "phi_ddot_ref": "joints",
    "theta": "heading", "v_theta": "heading", "theta_ref": "heading",
    "theta_ref_dot": "heading", "theta_los": "heading",
    "px": "position", "py": "position", "pbar_x": "position", "pbar_y": "position",
    "pt": "position", "pt_ref": "position",
    "vt": "speed", "vt_ref": "speed", "vt_ref_dot": "speed", "vn": "speed", "vbar_n": "speed",
    "lambda": "gait", "lambda_dot": "gait", "u_lambda": "gait", "phi_o": "gait",
    "phi_o_cmd": "gait",
    "delta1": "backstepping", "delta2": "backstepping", "z1": "backstepping",
    "z2": "backstepping",
    "vt_guard": "guards", "delta1_guard": "guards",
    "cross_track": "errors", "heading_err": "errors", "vt_err": "errors", "pt_err": "errors",
    "joint_err": "errors", "sync_err": "errors",
}
JOINT_GROUP = "joints"
SCENE_SIGNALS = ("link_pose",)  # drawn under world/, not plotted
FAULT_SIGNALS = ("fault_active", "ground_patch")  # drawn under faults/, not per robot
OTHER_GROUP = "other"
REFERENCES = ("theta_los", "phi_o_cmd")  # drawn like references (name *_ref): lighter, thinner


def _lighter(color: tuple[int, int, int], f: float = 0.5) -> tuple[int, int, int]:
    return tuple(int(round(c + (255 - c) * f)) for c in color)  # type: ignore[return-value]


def own_entity(name: str, ndim: int) -> bool:
    """Whether signal ``name`` of ``ndim`` dimensions ((T, R) or (T, R, K)) is its own entity:
    a (T, R, K) signal, a joint or unknown signal, or a signal of an overview panel."""
    return ndim == 3 or name in PLOTTED or SIGNAL_GROUPS.get(name, OTHER_GROUP) in (JOINT_GROUP, OTHER_GROUP)


def signal_path(name: str, robot_id: int) -> str:
    """Address ``robots/{id}/{group}/{name}`` of signal ``name`` of robot ``robot_id`` (1-based).

    For a joint, unknown or overview signal (:func:`own_entity`) it is the entity path; for
    another (T, R) signal it names the series ``name`` of the entity ``robots/{id}/{group}``.
    :func:`read_scalars` takes both.
    """
    return f"robots/{robot_id}/{SIGNAL_GROUPS.get(name, OTHER_GROUP)}/{name}"


def series_name(name: str, robot_id: int, joint: int | None = None) -> str:
    """Legend name of a series: ``r{id} {signal}``, or ``r{id} {signal}[{i}]`` for joint i."""
    return f"r{robot_id} {name}" + ("" if joint is None else f"[{joint}]")


def entity_table() -> str:
    """The per-robot signal table of docs/rerun.md (markdown), from :data:`SIGNAL_GROUPS`."""
    rows = ["| entity path | series | signal | unit | description |", "|---|---|---|---|---|"]
    for name, group in SIGNAL_GROUPS.items():
        unit, desc = SIGNALS[name]
        desc = desc.replace("|", "\\|")
        if group == JOINT_GROUP:
            path, series = f"robots/{{id}}/{group}/{name}", f"`r{{id}} {name}[1]` … `[N-1]`"
        elif own_entity(name, 2):
            path, series = f"robots/{{id}}/{group}/{name}", f"`r{{id}} {name}`"
        else:
            path, series = f"robots/{{id}}/{group}", f"`r{{id}} {name}`"
        rows.append(f"| `{path}` | {series} | `{name}` | {unit} | {desc} |")
    return "\n".join(rows)


# ----------------------------------------------------------------------------------------------
# Provenance
# ----------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def _git(*args: str) -> str | None:
    root = Path(__file__).resolve().parents[2]
    if not (root / "pyproject.toml").exists():
        return None
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                             timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def provenance_of(record: RunRecord, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What produced ``record``: versions, git revision, scenario, plant, controller, seed, meta.

    ``extra`` (the caller's values, e.g. the command line) is added last and wins on a clash.
    """
    sc = record.scenario
    rev = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if rev else None
    meta = dict(record.meta)
    prov: dict[str, Any] = {
        "snake_mj_version": _version("snake_mj"),
        "numpy_version": np.__version__,
        "mujoco_version": _version("mujoco"),
        "rerun_version": _version("rerun-sdk"),
        "git_revision": rev or "unknown",
        "git_dirty": "unknown" if status is None else bool(status),
        "scenario": sc.name,
        "plant": record.plant,
        "controller": meta.get("controller", getattr(sc, "controller", "unknown")),
        "seed": sc.simulation.seed,
        "completed": meta.get("completed", True),
        "failure": meta.get("failure"),
        "samples": int(len(record.t)),
        "duration_s": float(record.t[-1]) if len(record.t) else 0.0,
        "dt": sc.simulation.dt,
    }
    for key, value in meta.items():
        if key not in ("controller", "completed", "failure"):
            prov[f"meta.{key}"] = value
    prov.update(extra or {})
    return prov


def _plain(value: Any) -> str | int | float | bool:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, (bool, int, float, str)):
        return value
    if value is None:
        return "none"
    return json.dumps(value, default=str)


def _typed(value: Any):
    """A one-element Arrow array of ``value``, its type given here: ``rr.AnyValues`` would
    reuse the type it inferred for the same name earlier in the process (a value that is a
    bool in one run and a string in the next would fail)."""
    import pyarrow as pa

    v = _plain(value)
    typ = (pa.bool_() if isinstance(v, bool) else pa.int64() if isinstance(v, int)
           else pa.float64() if isinstance(v, float) else pa.string())
    return pa.array([v], typ)


def _markdown_table(prov: Mapping[str, Any]) -> str:
    rows = ["| key | value |", "|---|---|"]
    for key, value in prov.items():
        text = str(_plain(value)).replace("|", "\\|").replace("\n", " ")
        rows.append(f"| {key} | `{text}` |")
    return "\n".join(rows)


# ----------------------------------------------------------------------------------------------
# Signals
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Entity:
    """One scalar entity: k series of one robot, one row per sample."""

    path: str                # entity path, no leading slash
    robot: int               # robot index j, 0-based (colour robot_rgb(j))
    robot_id: int            # 1-based robot number of the paper
    signals: tuple[str, ...]  # the signal of each series; one signal repeated for a joint entity
    values: np.ndarray       # (T, k) float64
    per_joint: bool          # series i-1 = joint i of one signal

    def names(self) -> list[str]:
        if self.per_joint:
            return [series_name(self.signals[0], self.robot_id, i + 1) for i in range(len(self.signals))]
        return [series_name(s, self.robot_id) for s in self.signals]


def _plan(record: RunRecord) -> list[_Entity]:
    """Every scalar entity :func:`write_rrd` writes for ``record``.

    Only the signals present are written; a signal NaN throughout (a derived error whose
    reference is missing) is left out; booleans become 0/1. Group entities come first in the
    order of :data:`SIGNAL_GROUPS`, then joint signals, then unknown signals in record order.
    """
    ids = [rb.id for rb in record.scenario.formation.robots]
    shape = (len(record.t), len(ids))
    usable: dict[str, np.ndarray] = {}
    for name, values in record.signals.items():
        values = np.asarray(values)
        if name in SCENE_SIGNALS or name in FAULT_SIGNALS or values.dtype.kind not in "biuf" or values.ndim not in (2, 3) \
                or values.shape[:2] != shape:
            continue
        values = values.astype(np.float64, copy=False)
        if values.size and not np.isnan(values).all():
            usable[name] = values
    order = [n for n in SIGNAL_GROUPS if n in usable] + [n for n in usable if n not in SIGNAL_GROUPS]
    groups: dict[str, list[str]] = {}
    own: list[str] = []
    for name in order:
        if own_entity(name, usable[name].ndim):
            own.append(name)
        else:
            groups.setdefault(SIGNAL_GROUPS[name], []).append(name)
    out: list[_Entity] = []
    for j, rid in enumerate(ids):
        for group, names in groups.items():
            values = np.stack([usable[n][:, j] for n in names], axis=1)
            out.append(_Entity(f"robots/{rid}/{group}", j, rid, tuple(names), values, False))
    for j, rid in enumerate(ids):
        for name in own:
            values = usable[name][:, j].reshape(shape[0], -1)
            out.append(_Entity(signal_path(name, rid), j, rid, (name,) * values.shape[1], values,
                               usable[name].ndim == 3))
    return out


def _joint_colors(n: int) -> list[tuple[int, int, int]]:
    """n distinct hues, joint 1 red through joint n violet."""
    return [tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(0.8 * k / max(n - 1, 1), 0.85, 0.8))
            for k in range(n)]


def _style(rr, e: _Entity):
    """Static legend names, colours and widths of the series of ``e``: the robot's colour
    (``palette.robot_rgb(j)``), one hue per joint for a joint signal; references lighter
    and thinner."""
    refs = [s.endswith("_ref") or s in REFERENCES for s in e.signals]
    base = _joint_colors(len(e.signals)) if e.per_joint else [robot_rgb(e.robot)] * len(e.signals)
    colors = [_lighter(c) if ref else c for c, ref in zip(base, refs)]
    return rr.SeriesLines(names=e.names(), colors=colors, widths=[1.0 if r else 1.5 for r in refs])


def _time_column(rr, t: np.ndarray):
    ns = np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def _send_series(rr, rec, entities: list[_Entity], t: np.ndarray) -> None:
    """Each scalar entity: one ``send_columns`` (T rows of k scalars) and its static style."""
    times = _time_column(rr, t)
    for e in entities:
        rec.send_columns(e.path, [times], rr.Scalars.columns(scalars=e.values), strict=True)
        rec.log(e.path, _style(rr, e), static=True, strict=True)


def _faults(rr, rec, record: RunRecord) -> None:
    """``faults/<i>_<kind>``: 1 while fault i acts, 0 otherwise (from ``fault_active``), and
    ``faults/list``: the fault entries as a text document (docs/faults.md)."""
    active = record.signals.get("fault_active")
    listed = record.meta.get("faults") or []
    if active is None or not listed:
        return
    times = _time_column(rr, record.t)
    for f in listed:
        i = int(f["index"])
        path = f"faults/{i}_{f['kind']}"
        rec.send_columns(path, [times], rr.Scalars.columns(
            scalars=np.asarray(active[:, i], dtype=np.float64)), strict=True)
        rec.log(path, rr.SeriesLines(names=[f"faults[{i}] {f['kind']}"]), static=True, strict=True)
    rec.log("faults/list", rr.TextDocument(json.dumps(listed, indent=1), media_type="text/plain"),
            static=True, strict=True)


# ----------------------------------------------------------------------------------------------
# Scene
# ----------------------------------------------------------------------------------------------


def _capsule_quaternions(angle: np.ndarray) -> np.ndarray:
    """xyzw quaternions turning the capsule axis +z onto (cos a, sin a, 0): a quarter turn
    about (-sin a, cos a, 0). Its z and w are constant (the file compresses them)."""
    s, c = np.sin(angle), np.cos(angle)
    return np.stack([-s, c, np.zeros_like(s), np.ones_like(s)], axis=-1) * np.sqrt(0.5)


def _scene(rr, rec, record: RunRecord, sel: np.ndarray) -> None:
    """The plane scene under ``world/`` at the samples ``sel``: static parts and styles, then
    one ``send_columns`` per moving entity."""
    sc = record.scenario
    robots = sc.formation.robots
    n_r, n_t = len(robots), len(sel)
    look = sc.guidance.look_ahead
    y_path = np.array([rb.y_path for rb in robots])
    d_x = np.array([rb.offset_x for rb in robots])
    times = _time_column(rr, np.asarray(record.t)[sel])

    def put(entity: str, archetype) -> None:
        rec.log(entity, archetype, static=True, strict=True)

    def send(entity: str, columns) -> None:
        rec.send_columns(entity, [times], columns, strict=True)

    def xyz(x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(x, y)
        return np.stack([x, y, np.zeros_like(x)], axis=-1).astype(np.float32)

    put("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    px, py = np.asarray(record["px"]), np.asarray(record["py"])
    finite_x = px[np.isfinite(px)]
    x_lo = min(float(finite_x.min()) if finite_x.size else 0.0, 0.0) - 1.0
    x_hi = (float(finite_x.max()) if finite_x.size else 0.0) + look + 1.0
    for j, rb in enumerate(robots):
        put(f"world/paths/{rb.id}",
            rr.LineStrips3D([[(x_lo, rb.y_path, 0.0), (x_hi, rb.y_path, 0.0)]],
                            colors=[_lighter(robot_rgb(j), 0.6)], radii=[0.005],
                            labels=[f"path {rb.id}: y = {rb.y_path:g}"], show_labels=False))

    poses = link_poses(record)[sel]  # (T', R, N, 3)
    n_links = poses.shape[2]
    radius = sc.mujoco.link_radius
    cap_len = max(sc.robot.link_length - 2.0 * radius, 0.0)
    pbx = np.asarray(record.signals.get("pbar_x", px))[sel]
    pby = np.asarray(record.signals.get("pbar_y", py))[sel]
    for j, rb in enumerate(robots):
        color = robot_rgb(j)
        pale = _lighter(color, 0.4)
        base = f"world/robots/{rb.id}"
        ang = poses[:, j, :, 2]
        start = xyz(poses[:, j, :, 0] - 0.5 * cap_len * np.cos(ang),
                    poses[:, j, :, 1] - 0.5 * cap_len * np.sin(ang))
        put(f"{base}/links", rr.Capsules3D(lengths=np.full(n_links, cap_len),
                                           radii=np.full(n_links, radius), colors=[color] * n_links))
        send(f"{base}/links", rr.Capsules3D.columns(
            translations=start, quaternions=_capsule_quaternions(ang).astype(np.float32)))

        put(f"{base}/com", rr.Points3D.from_fields(radii=[0.03], colors=[color]))
        send(f"{base}/com", rr.Points3D.columns(positions=xyz(px[sel, j], py[sel, j])))
        trail = xyz(px[:, j], py[:, j])
        put(f"{base}/com_path", rr.LineStrips3D([trail[np.isfinite(trail).all(-1)]],
                                                colors=[_lighter(color, 0.3)], radii=[0.004]))

        target = xyz(pbx[:, j] + look, y_path[j])
        put(f"{base}/los_target", rr.Points3D.from_fields(radii=[0.025], colors=[pale]))
        send(f"{base}/los_target", rr.Points3D.columns(positions=target))
        put(f"{base}/los", rr.LineStrips3D.from_fields(colors=[pale], radii=[0.003]))
        send(f"{base}/los", rr.LineStrips3D.columns(
            strips=np.stack([xyz(pbx[:, j], pby[:, j]), target], axis=1)))

    x_frp = (px[sel] - d_x).mean(axis=1)
    put("world/formation/frp", rr.Points3D.from_fields(radii=[0.04], colors=[FRP_RGB], labels=["FRP"]))
    send("world/formation/frp", rr.Points3D.columns(positions=xyz(x_frp, np.full(n_t, y_path.mean()))))
    put("world/formation/slots",
        rr.Points3D.from_fields(radii=[0.035], colors=[_lighter(robot_rgb(j), 0.5) for j in range(n_r)],
                                labels=[f"slot {rb.id}" for rb in robots], show_labels=False))
    send("world/formation/slots", rr.Points3D.columns(
        positions=xyz(x_frp[:, None] + d_x, np.broadcast_to(y_path, (n_t, n_r)))))


# ----------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------


def write_rrd(record: RunRecord, path: str | Path, *, provenance: Mapping[str, Any] | None = None,
              recording_id: str | None = None, scene: bool = True,
              scene_hz: float | None = None) -> Path:
    """Write ``record`` as a rerun recording at ``path`` and return the path.

    The file is written as ``<path>.part`` and renamed into place once complete; on an error the
    partial file is removed and the exception propagates. A record of a run that stopped early
    (``record.meta["completed"]`` false) is written like any other, just shorter.

    Args:
      record: the run.
      path: the ``.rrd`` file to write (its directory must exist).
      provenance: extra provenance values (e.g. the command line); see :func:`provenance_of`.
      recording_id: rerun recording id; a fresh UUID by default.
      scene: draw the plane scene under ``world/`` (needs ``phi`` or ``link_pose``, ``theta``,
        ``px``, ``py``).
      scene_hz: write the scene at about this rate of simulated time [Hz] instead of at every
        sample (the first and last samples are always drawn); the signals stay at every sample.
    """
    import rerun as rr
    import rerun.blueprint as rrb
    from rerun.error_utils import catch_and_log_exceptions

    path = Path(path)
    part = path.with_name(path.name + ".part")
    prov = provenance_of(record, provenance)
    n_t = len(record.t)
    with_scene = scene and n_t > 0 and all(k in record.signals for k in ("theta", "px", "py")) \
        and ("link_pose" in record.signals or "phi" in record.signals)

    rec = rr.RecordingStream(application_id=APPLICATION_ID,
                             recording_id=recording_id or uuid.uuid4().hex, default_enabled=True)
    if not rr.is_enabled(rec):
        raise RuntimeError(f"cannot write {path}: rerun logging is disabled "
                           "(environment variable RERUN=off)")
    toml = cfg.dumps_toml(record.scenario)
    properties = {k: _typed(v) for k, v in prov.items()}
    properties["scenario_toml"] = _typed(toml)
    try:
        part.unlink(missing_ok=True)
        with catch_and_log_exceptions("snake_mj.write_rrd", strict=True):
            entities = _plan(record)
            rec.save(part, default_blueprint=blueprint(rrb, record, entities, with_scene=with_scene))
            rec.send_recording_name(f"{record.scenario.name} ({record.plant})")
            rec.send_property("provenance", rr.AnyValues(**properties))
            rec.log("provenance/scenario", rr.TextDocument(toml, media_type="text/plain"),
                    static=True, strict=True)
            rec.log("provenance/run", rr.TextDocument(_markdown_table(prov),
                                                      media_type=rr.MediaType.MARKDOWN),
                    static=True, strict=True)
            _send_series(rr, rec, entities, np.asarray(record.t))
            _faults(rr, rec, record)
            if with_scene:
                sel = np.arange(n_t)
                if scene_hz is not None:
                    stride = max(1, int(round(1.0 / (scene_hz * record.scenario.simulation.dt))))
                    sel = np.unique(np.append(sel[::stride], n_t - 1))
                _scene(rr, rec, record, sel)
        rec.flush()
        rec.disconnect()  # closes the file: only now is it complete
        part.replace(path)
    except BaseException:
        try:
            rec.disconnect()
        except Exception:  # noqa: BLE001 - the original error is the one to report
            pass
        part.unlink(missing_ok=True)
        raise
    return path


# ----------------------------------------------------------------------------------------------
# Reading back
# ----------------------------------------------------------------------------------------------


def _scalar_rows(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray, list[str] | None]:
    """(sim_time [s] (T,), values (T, k), static series names or None) of a scalar entity,
    rows sorted by time; KeyError when ``entity`` has no scalars."""
    from rerun.chunk import RrdReader

    want = "/" + entity.strip("/")
    times, values, widths, names = [], [], set(), None
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != want:
            continue
        batch = chunk.to_record_batch()
        if chunk.is_static:
            if "SeriesLines:names" in batch.schema.names:
                names = batch.column("SeriesLines:names").to_pylist()[-1]
            continue
        if "Scalars:scalars" not in batch.schema.names:
            continue
        col = batch.column("Scalars:scalars")
        widths.update(np.diff(col.offsets.to_numpy()).tolist())
        times.append(batch.column(TIMELINE).cast("int64").to_numpy() * 1e-9)
        values.append(col.flatten().to_numpy(zero_copy_only=False))
    if not times:
        raise KeyError(f"{path}: no scalar entity {entity!r}")
    if len(widths) != 1:
        raise ValueError(f"{path}: {entity!r} has rows of {sorted(widths)} scalars")
    (k,) = widths
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.concatenate(values).reshape(len(t), k)[order], names


def read_scalars(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sim_time [s] (T,), sample index (T,), values (T,) or (T, K)) of a signal or entity.

    ``entity`` is an entity path (``robots/3/joints/phi`` gives (T, N-1), column i-1 = joint i;
    ``robots/1/speed`` gives every series of the group, (T, k)) or a signal's address
    :func:`signal_path` (``robots/2/speed/vt``: the series ``r2 vt`` of ``robots/2/speed``).
    Signals are written at every sample from the first, so the sample index is the row
    number. Reads the file with ``rerun.chunk.RrdReader``.
    """
    try:
        t, values, _ = _scalar_rows(path, entity)
    except KeyError:
        parent, _, signal = entity.strip("/").rpartition("/")
        try:
            t, values, names = _scalar_rows(path, parent) if parent else (None, None, None)
        except KeyError:
            names = None
        hits = [i for i, n in enumerate(names or []) if n.split(" ", 1)[-1] == signal]
        if len(hits) != 1:
            raise KeyError(f"{path}: no scalar entity or series {entity!r}") from None
        values = values[:, hits[0]:hits[0] + 1]
    return t, np.arange(len(t)), values[:, 0] if values.shape[1] == 1 else values
