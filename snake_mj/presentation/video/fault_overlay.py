"""What the video shows of a run's faults (issue 14), taken from its record only: the scenario's
``[[faults]]`` entries (``record.scenario.faults``) and which of them act at each sample
(the ``fault_active`` (T, F) signal).

:func:`fault_marks` turns them into :class:`FaultMarks`, per video frame: which ground patches
are drawn (translucent rectangles in :data:`PATCH_RGB`), which joints get a marker sphere and
which links (or centres of mass) a push arrow (both in :data:`FAULT_RGB`), and the caption's
fault line (every active entry: kind, robot, joint and size). The scene draws the geoms
(:class:`~snake_mj.presentation.video.scene.SceneModel`, ``faults=``), the captioner the line.
A record without faults gives None and its video is the fault-free one, frame for frame.
Neither colour is a robot colour of :mod:`snake_mj.core.palette`. docs/video.md, *Faults*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FaultMarks", "fault_marks", "fault_text", "FAULT_RGB", "PATCH_RGB", "PATCH_ALPHA",
           "PUSH_SHOW_S", "JOINT_KINDS"]

FAULT_RGB = (230, 0, 230)
"""Magenta, of the faulted joints' markers and the push arrows (no tab10 robot colour)."""
PATCH_RGB = (255, 200, 0)
"""Amber, of the ground patches (no tab10 robot colour)."""
PATCH_ALPHA = 0.45
"""Opacity of a ground patch drawn over the floor."""
PUSH_SHOW_S = 0.5
"""An impulse acts one control period; its arrow shows this long from start_s [s]."""
JOINT_KINDS = ("lock", "limp", "gain_loss", "torque_limit")
"""The actuator faults drawn as a marker at the joint."""

_SYMBOL = {"theta": "θ", "phi": "φ", "v_theta": "v_θ", "v_phi": "v_φ"}


def fault_text(f, units: dict[str, str] | None = None) -> str:
    """One entry as the caption lists it: ``"lock r2 j5"``, ``"noise θ σ=0.1 rad all"``."""
    from snake_mj.core.fault_config import FIELD_UNITS

    units = units or FIELD_UNITS
    fld, unit = _SYMBOL.get(f.field, f.field), units.get(f.field, "")
    size = {"noise": f" {fld} σ={f.sigma:g} {unit}", "bias": f" {fld} {f.value:+g} {unit}",
            "quantise": f" {fld} step={f.step:g} {unit}", "delay": f" {f.periods} periods",
            "drop": f" p={f.probability:g}", "jitter": f" ≤{f.max_s:g} s",
            "torque_limit": f" {f.limit_nm:g} N m", "gain_loss": f" ×{f.gain:g}"}.get(f.kind, "")
    if f.kind == "ground":
        size = "".join(f" {k}={getattr(f, k):g}" for k in ("c_t", "c_n", "mu_t", "mu_n")
                       if getattr(f, k))
    if f.kind == "push":
        fx, fy = (f.impulse_x_ns, f.impulse_y_ns) if f.impulse else (f.force_x_n, f.force_y_n)
        size = f" {np.hypot(fx, fy):g} {'N s' if f.impulse else 'N'}"
    where = ""
    if f.kind != "ground":
        where = f" r{f.robot}" if f.robot else " all"
        if f.kind in JOINT_KINDS or (f.kind in ("noise", "bias", "quantise")
                                      and f.field in ("phi", "v_phi")):
            where += f" j{f.joint}" if f.joint else " all joints"
        if f.kind == "push" and f.link:
            where += f" link {f.link}"
    return f"{f.kind}{where}{size}"


@dataclass(frozen=True)
class FaultMarks:
    """A video's fault drawing, frame by frame (K frames).

    Attributes:
      patches: (P, 4) the ground entries' rectangles (x_min, x_max, y_min, y_max) [m].
      patch_on: (K, P) bool, the patch is drawn (its entry acts at the frame's sample).
      joints: (J, 2) int, the marker slots: 0-based (robot, joint); joint j sits between
        links j and j + 1.
      joint_on: (K, J) bool.
      pushes: (A, 2) int, the arrow slots: 0-based (robot, link), link -1: the centre of mass
        (the simplified plant).
      push_angle: (A,) the force's direction in the world [rad].
      push_on: (K, A) bool (an impulse: for :data:`PUSH_SHOW_S` from its start).
      lines: (K,) the caption's fault line.
    """

    patches: np.ndarray
    patch_on: np.ndarray
    joints: np.ndarray
    joint_on: np.ndarray
    pushes: np.ndarray
    push_angle: np.ndarray
    push_on: np.ndarray
    lines: tuple[str, ...]

    def frame(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(patch_on (P,), joint_on (J,), push_on (A,)) of frame ``k``."""
        return self.patch_on[k], self.joint_on[k], self.push_on[k]


def _robots(f, n_robots: int) -> range:
    return range(f.robot - 1, f.robot) if f.robot else range(n_robots)


def fault_marks(record, idx: np.ndarray, times: np.ndarray) -> FaultMarks | None:
    """The :class:`FaultMarks` of a record's frames at times ``times`` (K,) [s] showing its
    rows ``idx`` (K,); None when the record has no faults (or no ``fault_active``)."""
    sc = record.scenario
    faults = tuple(getattr(sc, "faults", ()) or ())
    if not faults or "fault_active" not in record.signals:
        return None
    idx, times = np.asarray(idx), np.asarray(times, float)
    active = np.asarray(record["fault_active"], bool)[idx]  # (K, F)
    for i, f in enumerate(faults):
        if f.kind == "push" and f.impulse:  # shown a while, not its one control period
            active[:, i] |= (times >= f.start_s - 1e-9) & (times < f.start_s + PUSH_SHOW_S)
    n_r, n_j = sc.n_robots, sc.robot.n_links - 1
    ground = [i for i, f in enumerate(faults) if f.kind == "ground"]
    patches = np.array([[faults[i].x_min, faults[i].x_max, faults[i].y_min, faults[i].y_max]
                        for i in ground], float).reshape(-1, 4)
    slots: dict[tuple[int, int], list[int]] = {}
    arrows, angles, arrow_of = [], [], []
    for i, f in enumerate(faults):
        if f.kind in JOINT_KINDS:
            for r in _robots(f, n_r):
                for j in (range(f.joint - 1, f.joint) if f.joint else range(n_j)):
                    slots.setdefault((r, j), []).append(i)
        elif f.kind == "push":
            link = -1 if record.plant != "mujoco" else (f.link or (sc.robot.n_links + 1) // 2) - 1
            fx, fy = (f.impulse_x_ns, f.impulse_y_ns) if f.impulse else (f.force_x_n, f.force_y_n)
            for r in _robots(f, n_r):
                arrows.append((r, link))
                angles.append(float(np.arctan2(fy, fx)))
                arrow_of.append(i)
    k = len(idx)
    joint_on = np.zeros((k, len(slots)), bool)
    for s, entries in enumerate(slots.values()):
        joint_on[:, s] = active[:, entries].any(-1)
    texts = [fault_text(f) for f in faults]
    lines, cache = [], {}
    for row in active:
        key = row.tobytes()
        if key not in cache:
            on = [texts[i] for i in np.nonzero(row)[0]]
            cache[key] = "faults: " + (" · ".join(on) if on else "none active")
        lines.append(cache[key])
    return FaultMarks(
        patches=patches, patch_on=active[:, ground].reshape(k, len(ground)),
        joints=np.array(list(slots), int).reshape(-1, 2), joint_on=joint_on,
        pushes=np.array(arrows, int).reshape(-1, 2), push_angle=np.array(angles, float),
        push_on=active[:, arrow_of].reshape(k, len(arrow_of)), lines=tuple(lines))
