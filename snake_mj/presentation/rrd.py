r"""Rerun recording (``run.rrd``) of one run: every signal, the scene, a layout and provenance.

:func:`write_rrd` writes a headless recording file (no viewer is spawned, nothing goes over
the network) from a :class:`~snake_mj.simulation.record.RunRecord`. Open it with ``rerun run.rrd``; the
file carries its own default layout (blueprint). Time series are written in bulk, column by
column, never row by row: all the entities of one kind go in one wide Arrow record batch
(``RecordingStream.send_record_batch``, each column naming its entity path and rerun component;
rerun splits it into one chunk per entity, the chunks ``send_columns`` would make). One
``send_columns`` call costs about 1 ms per entity whatever its length; the batch costs tens of
ms for a few hundred entities, so a 60 s, 3-robot run (6001 samples) writes in well under 1 s.

Timelines
---------

* ``sim_time`` (duration): the sample time t [s] of the record.
* ``step`` (sequence): the sample index k, t = k·dt.

Every time-varying entity is on both timelines, one row per control sample (scene included
unless ``scene_hz`` subsamples it). ``{id}`` is the 1-based robot number of the paper.

Per-robot signals
-----------------

One ``rr.Scalars`` entity per robot and signal. A scalar signal (T, R) is one series; a joint
signal (T, R, N-1) is one entity with N-1 instances per row, **instance i-1 = joint i**
(φ_1 … φ_{N-1}), which the viewer plots as N-1 series (one entity per joint would cost a
chunk, a row-id and both time columns per joint: twice the file and the writing time). Each
entity has a static ``rr.SeriesLines`` with the legend names ``r{id} {signal}`` (joints
``r{id} {signal}[{i}]``) and colours: the robot's colour for scalar signals (references
lighter and thinner), one hue per joint for joint signals.

Only the signals present in the record are written (a user controller may report fewer); a
signal that is NaN throughout (a derived error whose reference is missing) is left out.
Boolean signals are written as 0/1. A signal snake_mj does not know (a user controller's
extra, (T, R) or (T, R, K)) goes to ``robots/{id}/other/{name}``. ``link_pose`` (MuJoCo) is
drawn in the scene, not plotted.

| entity path | signal | unit | description |
|---|---|---|---|
| `robots/{id}/joints/phi` | `phi` | m | joint coordinates φ (simplified units) |
| `robots/{id}/joints/v_phi` | `v_phi` | m/s | joint velocities v_φ |
| `robots/{id}/joints/u_bar` | `u_bar` | m/s^2 | joint accelerations ū of (12) at each sample |
| `robots/{id}/joints/phi_ref` | `phi_ref` | m | joint references φ_ref (10) |
| `robots/{id}/joints/phi_dot_ref` | `phi_dot_ref` | m/s | joint reference velocities |
| `robots/{id}/joints/phi_ddot_ref` | `phi_ddot_ref` | m/s^2 | joint reference accelerations |
| `robots/{id}/heading/theta` | `theta` | rad | heading θ (continuous) |
| `robots/{id}/heading/v_theta` | `v_theta` | rad/s | heading rate v_θ |
| `robots/{id}/heading/theta_ref` | `theta_ref` | rad | heading reference θ_ref (14), filtered when configured |
| `robots/{id}/heading/theta_ref_dot` | `theta_ref_dot` | rad/s | θ̇_ref used in (17) |
| `robots/{id}/heading/theta_los` | `theta_los` | rad | unfiltered LOS heading -atan(e/Δ) |
| `robots/{id}/position/px` | `px` | m | centre of mass x |
| `robots/{id}/position/py` | `py` | m | centre of mass y |
| `robots/{id}/position/pbar_x` | `pbar_x` | m | transformed position p̄_x |
| `robots/{id}/position/pbar_y` | `pbar_y` | m | transformed position p̄_y |
| `robots/{id}/position/pt` | `pt` | m | tangential position p_t = ∫ v_t |
| `robots/{id}/position/pt_ref` | `pt_ref` | m | reference position p_t,ref = ∫ v_t,ref |
| `robots/{id}/speed/vt` | `vt` | m/s | tangential velocity v_t |
| `robots/{id}/speed/vt_ref` | `vt_ref` | m/s | reference velocity v_t,ref (51) |
| `robots/{id}/speed/vt_ref_dot` | `vt_ref_dot` | m/s^2 | time derivative of v_t,ref |
| `robots/{id}/speed/vn` | `vn` | m/s | normal velocity v_n |
| `robots/{id}/speed/vbar_n` | `vbar_n` | m/s | transformed normal velocity v̄_n |
| `robots/{id}/gait/lambda` | `lambda` | rad | gait phase λ |
| `robots/{id}/gait/lambda_dot` | `lambda_dot` | rad/s | gait frequency λ̇ |
| `robots/{id}/gait/u_lambda` | `u_lambda` | rad/s^2 | compensator input u_λ (35) |
| `robots/{id}/gait/phi_o` | `phi_o` | m | joint offset φ_o after the reference filter (19) |
| `robots/{id}/gait/phi_o_cmd` | `phi_o_cmd` | m | joint offset of the static compensator (17) before filtering |
| `robots/{id}/backstepping/delta1` | `delta1` | m/s^2/(rad/s) | δ1 = ηC (28) |
| `robots/{id}/backstepping/delta2` | `delta2` | rad/s | δ2 (30) |
| `robots/{id}/backstepping/z1` | `z1` | m/s | backstepping error z1 (24) |
| `robots/{id}/backstepping/z2` | `z2` | rad/s | backstepping error z2 = λ̇ - δ2 |
| `robots/{id}/guards/vt_guard` | `vt_guard` | bool | singularity guard of (17) active |
| `robots/{id}/guards/delta1_guard` | `delta1_guard` | bool | singularity guard of (29) active |
| `robots/{id}/errors/cross_track` | `cross_track` | m | p̄_y - y_path |
| `robots/{id}/errors/heading_err` | `heading_err` | rad | θ - θ_ref |
| `robots/{id}/errors/vt_err` | `vt_err` | m/s | v_t - v_t,ref |
| `robots/{id}/errors/pt_err` | `pt_err` | m | p_t - p_t,ref |
| `robots/{id}/errors/joint_err` | `joint_err` | m | max over joints \|φ - φ_ref\| |
| `robots/{id}/errors/sync_err` | `sync_err` | m | argument of g in (51) |

Scene (``world/``, the plane z = 0, +z up)
------------------------------------------

| entity path | archetype | content |
|---|---|---|
| `world` | ViewCoordinates (static) | right-handed, z up |
| `world/paths/{id}` | LineStrips3D (static) | robot j's path y = y_j, from min p_x − 1 m to max p_x + Δ + 1 m |
| `world/robots/{id}/links` | Capsules3D (over time) | the N links: static lengths l − 2r and radii r (r = `mujoco.link_radius`, so a capsule spans its link end to end); per sample translations and quaternions (the +z capsule axis turned onto the link direction, a rotation about +z by the link angle) from `kinematics.link_poses` (recorded on MuJoCo, reconstructed on the simplified plant) |
| `world/robots/{id}/com` | Points3D (over time) | centre of mass (p_x, p_y) |
| `world/robots/{id}/com_path` | LineStrips3D (static) | the whole centre-of-mass trajectory (a trail of the full run; the moving `com` point shows where the robot is now) |
| `world/robots/{id}/los_target` | Points3D (over time) | line-of-sight target (p̄_x + Δ, y_j): the point of the path Δ = `guidance.look_ahead` ahead of the projection of p̄ onto it |
| `world/robots/{id}/los` | LineStrips3D (over time) | the line of sight from p̄ to the target; its direction is θ_los = −atan(e/Δ) |
| `world/formation/frp` | Points3D (over time) | formation reference point (x_FRP, mean of y_j), x_FRP(t) = mean over robots of (p_x^j − D_xj) |
| `world/formation/slots` | Points3D (over time) | one point per robot at its slot (x_FRP + D_xj, y_j), where its centre of mass should be |

The scene is written at every sample by default; ``scene_hz`` subsamples it (sim time) for
very long runs. Signals are always written at every sample.

Provenance
----------

| where | content |
|---|---|
| `provenance/scenario` | TextDocument (static, text/plain): the resolved scenario as TOML (`config.dumps_toml`) |
| `provenance/run` | TextDocument (static, text/markdown): a table of the provenance values below |
| recording property `provenance` | AnyValues, one field per value: `snake_mj_version`, `numpy_version`, `mujoco_version`, `rerun_version`, `git_revision`, `git_dirty`, `scenario`, `plant`, `controller`, `seed`, `completed`, `failure`, `samples`, `duration_s`, `dt`, every `meta.*` of the record, any caller-supplied value, and `scenario_toml` |

The recording's name is ``{scenario name} ({plant})``; its application id is ``snake_mj``.

Default layout
--------------

Tab "overview": the plane view of ``world/`` beside time-series plots of the tracking errors
(cross-track, heading and p_t errors), the velocities (v_t, v_t,ref, v_n), the gait frequency λ̇,
the joint offset φ_o and the synchronisation errors, one colour per robot. Tab "joints": φ and
φ_ref of each robot. Tab "provenance": the scenario and run documents.

Reading a recording back
------------------------

``rerun.chunk.RrdReader(path)``: ``.recordings()`` / ``.blueprints()`` list the stores and
``.stream()`` yields chunks (``chunk.entity_path``, ``chunk.is_static``,
``chunk.to_record_batch()`` with columns ``sim_time``, ``step`` and e.g. ``Scalars:scalars``);
:func:`read_scalars` does this for one scalar entity.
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
from snake_mj.simulation.derived import link_poses
from snake_mj.simulation.record import SIGNALS, RunRecord

APPLICATION_ID = "snake_mj"

# signal -> group: its entity is robots/{id}/{group}/{signal}.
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
SCENE_SIGNALS = ("link_pose",)  # drawn under world/, not plotted
OTHER_GROUP = "other"

ROBOT_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
FRP_COLOR = (20, 20, 20)


def robot_color(robot_id: int) -> tuple[int, int, int]:
    return ROBOT_COLORS[(robot_id - 1) % len(ROBOT_COLORS)]


def _lighter(color: tuple[int, int, int], f: float = 0.5) -> tuple[int, int, int]:
    return tuple(int(round(c + (255 - c) * f)) for c in color)  # type: ignore[return-value]


def signal_path(name: str, robot_id: int) -> str:
    """Entity path (no leading slash) of signal ``name`` of robot ``robot_id`` (1-based)."""
    return f"robots/{robot_id}/{SIGNAL_GROUPS.get(name, OTHER_GROUP)}/{name}"


def entity_table() -> str:
    """The per-robot signal table of the module docstring (markdown), from :data:`SIGNAL_GROUPS`."""
    rows = ["| entity path | signal | unit | description |", "|---|---|---|---|"]
    for name, group in SIGNAL_GROUPS.items():
        unit, desc = SIGNALS[name]
        desc = desc.replace("|", "\\|")
        rows.append(f"| `robots/{{id}}/{group}/{name}` | `{name}` | {unit} | {desc} |")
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


def _markdown_table(prov: Mapping[str, Any]) -> str:
    rows = ["| key | value |", "|---|---|"]
    for key, value in prov.items():
        text = str(_plain(value)).replace("|", "\\|").replace("\n", " ")
        rows.append(f"| {key} | `{text}` |")
    return "\n".join(rows)


# ----------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Series:
    name: str           # signal name
    robot_id: int       # 1-based
    path: str           # entity path
    values: np.ndarray  # (T,) float64, or (T, N-1) for a joint signal (one instance per joint)


def _plan(record: RunRecord) -> list[_Series]:
    """Every scalar entity :func:`write_rrd` writes for ``record``, in signal order."""
    ids = [rb.id for rb in record.scenario.formation.robots]
    shape = (len(record.t), len(ids))
    out: list[_Series] = []
    for name, values in record.signals.items():
        if name in SCENE_SIGNALS:
            continue
        values = np.asarray(values)
        if values.dtype.kind not in "biuf" or values.ndim not in (2, 3) or values.shape[:2] != shape:
            continue
        values = values.astype(np.float64, copy=False)
        if values.size == 0 or np.isnan(values).all():
            continue
        out.extend(_Series(name, rid, signal_path(name, rid), values[:, r]) for r, rid in enumerate(ids))
    return out


def _packed(color: tuple[int, int, int]) -> int:
    """0xRRGGBBAA, rerun's colour component."""
    r, g, b = color
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def _joint_colors(n: int) -> list[tuple[int, int, int]]:
    """n distinct hues, joint 1 red through joint n violet."""
    return [tuple(int(round(255 * c)) for c in colorsys.hsv_to_rgb(0.8 * k / max(n - 1, 1), 0.85, 0.8))
            for k in range(n)]


def _style(s: _Series) -> tuple[list[str], list[int], list[float]]:
    """Legend names, colours and widths of the series of entity ``s``."""
    is_ref = s.name.endswith("_ref") or s.name in ("theta_los", "phi_o_cmd")
    width = 1.0 if is_ref else 1.5
    if s.values.ndim == 1:
        color = robot_color(s.robot_id)
        return [f"r{s.robot_id} {s.name}"], [_packed(_lighter(color) if is_ref else color)], [width]
    n = s.values.shape[1]
    colors = [_lighter(c, 0.5) if is_ref else c for c in _joint_colors(n)]
    return ([f"r{s.robot_id} {s.name}[{j}]" for j in range(1, n + 1)], [_packed(c) for c in colors],
            [width] * n)


class _Wide:
    """Columns of many entities in one Arrow record batch, sent with one rerun call.

    ``send_columns`` costs about 1 ms per entity whatever its length; one record batch whose
    columns name their entity paths (``rerun:entity_path`` field metadata; rerun splits it into
    one chunk per entity) costs a few tens of ms for hundreds of entities. Component
    descriptors and Arrow types are taken from rerun's own archetypes (``templates``), so the
    chunks are the ones ``send_columns`` / ``log`` would write.

    With ``t`` None the batch is static: one row.
    """

    def __init__(self, pa, rr, t: np.ndarray | None = None, steps: np.ndarray | None = None):
        self.pa = pa
        self.static = t is None
        self.n = 1 if t is None else len(t)
        self.fields: list = []
        self.arrays: list = []
        self._offsets: dict[int, Any] = {}
        if not self.static:
            ns = np.round(np.asarray(t) * 1e9).astype(np.int64).astype("timedelta64[ns]")
            self.fields += [pa.field("sim_time", pa.duration("ns")), pa.field("step", pa.int64())]
            self.arrays += [pa.array(ns, pa.duration("ns")), pa.array(steps, pa.int64())]
        self.templates: dict[str, Any] = {}
        self._types: dict[str, Any] = {}
        for columns in (rr.Scalars.columns(scalars=[0.0]),
                        rr.Points3D.columns(positions=np.zeros((1, 3))),
                        rr.Capsules3D.columns(translations=np.zeros((1, 3)), quaternions=np.zeros((1, 4))),
                        rr.LineStrips3D.columns(strips=np.zeros((1, 2, 3)))):
            for col in columns:
                self.templates[col.component_descriptor().component] = col
        for batch in rr.SeriesLines(names=["x"], colors=[0], widths=[1.0]).as_component_batches():
            self.templates[batch.component_descriptor().component] = batch

    def _inner_type(self, component: str):
        if component not in self._types:
            template = self.templates[component]
            typ = template.as_arrow_array().type
            # a ComponentColumn's array is already a list per row; a component batch's is not
            self._types[component] = typ.value_type if hasattr(template, "component_batch") else typ
        return self._types[component]

    def add(self, entity: str, component: str, values: Any, per_row: int | None = None) -> None:
        """Add ``values`` (numpy (M,) or (M, k) or (M, P, 3) for strips, or a list) of
        ``component`` (e.g. ``"Scalars:scalars"``) to ``entity``: ``per_row`` instances per row
        (default M / rows)."""
        pa = self.pa
        desc = self.templates[component].component_descriptor()
        inner = self._inner_type(component)
        flat = self._flat(values, inner)
        per_row = len(flat) // self.n if per_row is None else per_row
        if len(flat) != per_row * self.n:
            raise ValueError(f"{entity}:{component}: {len(flat)} instances for {self.n} rows")
        if self.static:
            offsets = pa.array(np.array([0, len(flat)], dtype=np.int32))
        else:
            if per_row not in self._offsets:
                self._offsets[per_row] = pa.array(np.arange(self.n + 1, dtype=np.int32) * per_row)
            offsets = self._offsets[per_row]
        self.fields.append(pa.field(f"/{entity}:{component}", pa.list_(inner), metadata={
            "rerun:kind": "data", "rerun:entity_path": "/" + entity,
            "rerun:archetype": desc.archetype or "", "rerun:component": desc.component,
            "rerun:component_type": desc.component_type or ""}))
        self.arrays.append(pa.ListArray.from_arrays(offsets, flat))

    def _flat(self, values: Any, inner):
        pa = self.pa
        if pa.types.is_fixed_size_list(inner):
            arr = np.asarray(values, dtype=np.float32).reshape(-1, inner.list_size)
            return pa.FixedSizeListArray.from_arrays(pa.array(arr.ravel(), pa.float32()), type=inner)
        if pa.types.is_list(inner):  # line strips: (M, P, 3) -> M strips of P points
            arr = np.asarray(values, dtype=np.float32)
            m, n_pts = arr.shape[:2]
            points = pa.FixedSizeListArray.from_arrays(pa.array(arr.ravel(), pa.float32()),
                                                       type=inner.value_type)
            return pa.ListArray.from_arrays(pa.array(np.arange(m + 1, dtype=np.int32) * n_pts), points,
                                            type=inner)
        if isinstance(values, np.ndarray):
            return pa.array(values.ravel(), inner)
        return pa.array(list(values), inner)

    def send(self, rec) -> None:
        if not self.arrays or len(self.arrays) == (0 if self.static else 2):
            return
        batch = self.pa.RecordBatch.from_arrays(self.arrays, schema=self.pa.schema(self.fields))
        rec.send_record_batch(batch, index=None if self.static else ["sim_time", "step"])


def _send_series(rr, rec, series: list[_Series], t: np.ndarray, steps: np.ndarray) -> None:
    """All scalar entities: one temporal and one static (styles) record batch."""
    import pyarrow as pa

    if not series:
        return
    data, style = _Wide(pa, rr, t, steps), _Wide(pa, rr)
    for s in series:
        data.add(s.path, "Scalars:scalars", s.values)
        names, colors, widths = _style(s)
        style.add(s.path, "SeriesLines:names", names)
        style.add(s.path, "SeriesLines:colors", colors)
        style.add(s.path, "SeriesLines:widths", widths)
    data.send(rec)
    style.send(rec)


def _capsule_quaternions(angle: np.ndarray) -> np.ndarray:
    """xyzw quaternions q_z(angle) ⊗ q_y(90°): the capsule's +z axis onto (cos a, sin a, 0)."""
    s, c = np.sin(0.5 * angle), np.cos(0.5 * angle)
    return np.stack([-s, c, s, c], axis=-1) * np.sqrt(0.5)


def _scene(rr, rec, record: RunRecord, sel: np.ndarray) -> None:
    """The plane scene under ``world/`` at the samples ``sel``: static parts, then one batch."""
    import pyarrow as pa

    sc = record.scenario
    robots = sc.formation.robots
    ids = [rb.id for rb in robots]
    n_r, n_t = len(ids), len(sel)
    look = sc.guidance.look_ahead
    y_path = np.array([rb.y_path for rb in robots])
    d_x = np.array([rb.offset_x for rb in robots])
    zeros = np.zeros(n_t)
    wide = _Wide(pa, rr, np.asarray(record.t)[sel], sel.astype(np.int64))

    def put(entity: str, archetype) -> None:
        rec.log(entity, archetype, static=True, strict=True)

    def xyz(x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(x, y)
        return np.stack([x, y, np.zeros_like(x)], axis=-1)

    put("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    px, py = np.asarray(record["px"]), np.asarray(record["py"])
    finite_x = px[np.isfinite(px)]
    x_lo = min(float(finite_x.min()) if finite_x.size else 0.0, 0.0) - 1.0
    x_hi = (float(finite_x.max()) if finite_x.size else 0.0) + look + 1.0
    for rb in robots:
        put(f"world/paths/{rb.id}",
            rr.LineStrips3D([[(x_lo, rb.y_path, 0.0), (x_hi, rb.y_path, 0.0)]],
                            colors=[_lighter(robot_color(rb.id), 0.6)], radii=[0.005],
                            labels=[f"path {rb.id}: y = {rb.y_path:g}"], show_labels=False))

    poses = link_poses(record)[sel]  # (T', R, N, 3)
    n_links = poses.shape[2]
    radius = sc.mujoco.link_radius
    cap_len = max(sc.robot.link_length - 2.0 * radius, 0.0)
    pbx = np.asarray(record.signals.get("pbar_x", px))[sel]
    pby = np.asarray(record.signals.get("pbar_y", py))[sel]
    for r, rid in enumerate(ids):
        color = robot_color(rid)
        pale = _lighter(color, 0.4)
        base = f"world/robots/{rid}"
        ang = poses[:, r, :, 2]
        start = xyz(poses[:, r, :, 0] - 0.5 * cap_len * np.cos(ang),
                    poses[:, r, :, 1] - 0.5 * cap_len * np.sin(ang))
        put(f"{base}/links", rr.Capsules3D(lengths=np.full(n_links, cap_len),
                                           radii=np.full(n_links, radius), colors=[color] * n_links))
        wide.add(f"{base}/links", "Capsules3D:translations", start, n_links)
        wide.add(f"{base}/links", "Capsules3D:quaternions", _capsule_quaternions(ang), n_links)

        put(f"{base}/com", rr.Points3D.from_fields(radii=[0.03], colors=[color]))
        wide.add(f"{base}/com", "Points3D:positions", xyz(px[sel, r], py[sel, r]))
        trail = xyz(px[:, r], py[:, r])
        trail = trail[np.isfinite(trail).all(-1)]
        put(f"{base}/com_path", rr.LineStrips3D([trail], colors=[_lighter(color, 0.3)], radii=[0.004]))

        target = xyz(pbx[:, r] + look, y_path[r])
        put(f"{base}/los_target", rr.Points3D.from_fields(radii=[0.025], colors=[pale]))
        wide.add(f"{base}/los_target", "Points3D:positions", target)
        put(f"{base}/los", rr.LineStrips3D.from_fields(colors=[pale], radii=[0.003]))
        wide.add(f"{base}/los", "LineStrips3D:strips",
                 np.stack([xyz(pbx[:, r], pby[:, r]), target], axis=1))

    x_frp = (px[sel] - d_x).mean(axis=1)
    put("world/formation/frp",
        rr.Points3D.from_fields(radii=[0.04], colors=[FRP_COLOR], labels=["FRP"]))
    wide.add("world/formation/frp", "Points3D:positions", xyz(x_frp, np.full(n_t, y_path.mean())))
    put("world/formation/slots",
        rr.Points3D.from_fields(radii=[0.035], colors=[_lighter(robot_color(i), 0.5) for i in ids],
                                labels=[f"slot {i}" for i in ids], show_labels=False))
    wide.add("world/formation/slots", "Points3D:positions",
             xyz(x_frp[:, None] + d_x, np.broadcast_to(y_path, (n_t, n_r))), n_r)
    wide.send(rec)


def _blueprint(rrb, record: RunRecord, written: Mapping[str, list[str]], with_scene: bool):
    ids = [rb.id for rb in record.scenario.formation.robots]

    def contents(*names: str) -> list[str]:
        return [f"+ /{p}" for n in names for p in written.get(n, [])]

    plots = []
    for title, names in (("tracking errors: cross-track [m], heading [rad], p_t [m]",
                          ("cross_track", "heading_err", "pt_err")),
                         ("velocities v_t, v_t,ref, v_n [m/s]", ("vt", "vt_ref", "vn")),
                         ("gait frequency λ̇ [rad/s]", ("lambda_dot",)),
                         ("joint offset φ_o [m]", ("phi_o",)),
                         ("synchronisation errors [m]", ("sync_err",))):
        exprs = contents(*names)
        if exprs:
            plots.append(rrb.TimeSeriesView(name=title, origin="/robots", contents=exprs))
    left = []
    if with_scene:
        y = np.array([rb.y_path for rb in record.scenario.formation.robots])
        px0 = np.asarray(record["px"])[0]
        x0 = float(px0[np.isfinite(px0)].mean()) if np.isfinite(px0).any() else 0.0
        y0 = float(y.mean())
        spread = float(y.max() - y.min()) + 2.0
        eye = rrb.EyeControls3D(position=(x0, y0 - 0.8 * spread, 1.2 * spread), look_target=(x0, y0, 0.0),
                                eye_up=(0.0, 0.0, 1.0), tracking_entity="/world/formation/frp")
        left.append(rrb.Spatial3DView(name="plane", origin="/world", eye_controls=eye))
    overview_parts = left + ([rrb.Vertical(*plots)] if plots else [])
    tabs = []
    if overview_parts:
        tabs.append(rrb.Horizontal(*overview_parts, name="overview",
                                   column_shares=[3, 2] if len(overview_parts) == 2 else None))
    joint_views = []
    for rid in ids:
        exprs = [e for e in contents("phi", "phi_ref") if e.startswith(f"+ /robots/{rid}/")]
        if exprs:
            joint_views.append(rrb.TimeSeriesView(name=f"robot {rid}: φ, φ_ref [m]",
                                                  origin=f"/robots/{rid}/joints", contents=exprs))
    if joint_views:
        tabs.append(rrb.Vertical(*joint_views, name="joints"))
    tabs.append(rrb.Vertical(rrb.TextDocumentView(name="run", origin="/provenance/run"),
                             rrb.TextDocumentView(name="scenario", origin="/provenance/scenario"),
                             name="provenance"))
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=0), rrb.TimePanel(timeline="sim_time"),
                         auto_layout=False, auto_views=False)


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
      scene: draw the plane scene under ``world/`` (needs ``phi``, ``theta``, ``px``, ``py``).
      scene_hz: write the scene at about this rate of simulated time instead of every sample.
    """
    import rerun as rr
    import rerun.blueprint as rrb
    from rerun.error_utils import catch_and_log_exceptions

    path = Path(path)
    part = path.with_name(path.name + ".part")
    prov = provenance_of(record, provenance)
    n_t = len(record.t)
    t = np.asarray(record.t, dtype=np.float64)
    steps = np.arange(n_t, dtype=np.int64)
    with_scene = scene and n_t > 0 and all(k in record.signals for k in ("theta", "px", "py")) \
        and ("link_pose" in record.signals or "phi" in record.signals)

    rec = rr.RecordingStream(application_id=APPLICATION_ID,
                             recording_id=recording_id or uuid.uuid4().hex, default_enabled=True)
    if not rr.is_enabled(rec):
        raise RuntimeError(f"cannot write {path}: rerun logging is disabled "
                           "(environment variable RERUN=off)")
    toml = cfg.dumps_toml(record.scenario)
    properties = {k: _plain(v) for k, v in prov.items()}
    properties["scenario_toml"] = toml
    try:
        part.unlink(missing_ok=True)
        with catch_and_log_exceptions("snake_mj.write_rrd", strict=True):
            series = _plan(record)
            written: dict[str, list[str]] = {}
            for item in series:
                written.setdefault(item.name, []).append(item.path)
            rec.save(part, default_blueprint=_blueprint(rrb, record, written, with_scene))
            rec.send_recording_name(f"{record.scenario.name} ({record.plant})")
            rec.send_property("provenance", rr.AnyValues(**properties))
            rec.log("provenance/scenario", rr.TextDocument(toml, media_type="text/plain"),
                    static=True, strict=True)
            rec.log("provenance/run", rr.TextDocument(_markdown_table(prov),
                                                      media_type=rr.MediaType.MARKDOWN),
                    static=True, strict=True)
            _send_series(rr, rec, series, t, steps)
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


def read_scalars(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sim_time [s] (T,), step (T,), values (T,) or (T, K)) of the scalar entity ``entity``.

    Reads the recording with ``rerun.chunk.RrdReader``; rows are sorted by step. A joint signal
    gives (T, N-1), column i-1 = joint i.
    """
    from rerun.chunk import RrdReader

    want = "/" + entity.strip("/")
    times, steps, values, widths = [], [], [], set()
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != want or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        col = batch.column("Scalars:scalars")
        widths.update(np.diff(col.offsets.to_numpy()).tolist())
        times.append(batch.column("sim_time").cast("int64").to_numpy() * 1e-9)
        steps.append(batch.column("step").to_numpy())
        values.append(col.flatten().to_numpy(zero_copy_only=False))
    if not steps:
        raise KeyError(f"{path}: no scalar entity {entity!r}")
    if len(widths) != 1:
        raise ValueError(f"{path}: {entity!r} has rows of {sorted(widths)} scalars")
    (k,) = widths
    step = np.concatenate(steps)
    order = np.argsort(step, kind="stable")
    vals = np.concatenate(values).reshape(len(step), k)[order]
    return np.concatenate(times)[order], step[order], vals[:, 0] if k == 1 else vals
