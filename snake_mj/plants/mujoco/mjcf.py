"""MJCF generation for N-link planar snakes and multi-snake scenes, with MuJoCo's MjSpec.

The MuJoCo plant builds its model here from the scenario at run time (MjSpec compiles
natively, no XML round trip). The same builder writes the committed files in ``models/``
(mujoco_menagerie layout: the robot apart from the scenes; ``snake-mj models --write
models/`` regenerates, ``--check`` compares). Conventions (link numbering, frames, inertia,
roots, scenes, sensors, servos): docs/mujoco_plant.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from snake_mj.core.config import Scenario, load
from snake_mj.core.palette import head_rgb01, robot_rgb01

ROOTS = ("planar", "free")
PATH_GROUP = 2
"""Geom group of the visual-only path markers."""
OFFSCREEN = (1280, 720)



@dataclass(frozen=True)
class SnakeGeometry:
    """Physical parameters of one snake."""

    n_links: int
    link_length: float
    link_mass: float
    link_radius: float

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> "SnakeGeometry":
        r = scenario.robot
        return cls(r.n_links, r.link_length, r.link_mass, scenario.mujoco.link_radius)

    @property
    def inertia(self) -> tuple[float, float, float]:
        m, l, r = self.link_mass, self.link_length, self.link_radius
        return (0.5 * m * r * r, m * l * l / 12.0, m * l * l / 12.0)


def root_for(friction: str) -> str:
    """The root joint type a friction model uses: planar for viscous, free for Coulomb."""
    return "planar" if friction == "viscous" else "free"


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]


def tail_pose(geom: SnakeGeometry, x_cm: float, y_cm: float, theta: float) -> tuple[float, float]:
    """Position of the tail end of link 1 for a straight body with CM (x_cm, y_cm) and heading θ."""
    half = 0.5 * geom.n_links * geom.link_length
    return x_cm - half * math.cos(theta), y_cm - half * math.sin(theta)


def add_snake(parent: mujoco.MjsBody, geom: SnakeGeometry, *, root: str, prefix: str = "",
              pos: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw: float = 0.0,
              color: int = 0) -> mujoco.MjsBody:
    """Add one snake under ``parent``: link 1's tail end at ``pos``, heading ``yaw`` [rad],
    coloured as robot index ``color`` (snake_mj.core.palette; the head darker).

    Returns the body of link 1. See the module docstring for the conventions.
    """
    if root not in ROOTS:
        raise ValueError(f"root = {root!r}: allowed values are {', '.join(map(repr, ROOTS))}")
    n, l, r = geom.n_links, geom.link_length, geom.link_radius
    body = parent
    first = None
    for i in range(1, n + 1):
        body = body.add_body(name=f"{prefix}link{i}",
                             pos=list(pos) if i == 1 else [l, 0.0, 0.0],
                             quat=_yaw_quat(yaw) if i == 1 else [1.0, 0.0, 0.0, 0.0])
        body.explicitinertial = True
        body.mass = geom.link_mass
        body.ipos = [0.5 * l, 0.0, 0.0]
        body.inertia = list(geom.inertia)
        if i == 1:
            first = body
            if root == "free":
                body.add_freejoint(name=f"{prefix}root")
            else:
                body.add_joint(name=f"{prefix}root_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
                body.add_joint(name=f"{prefix}root_y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0])
                body.add_joint(name=f"{prefix}root_yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        else:
            body.add_joint(name=f"{prefix}joint{i - 1}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        # capsule along +x spanning [0, l] including its caps (axis = local z rotated onto x)
        body.add_geom(name=f"{prefix}link{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      size=[r, 0.5 * l - r, 0.0], pos=[0.5 * l, 0.0, 0.0],
                      quat=[math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0],
                      contype=0, conaffinity=0, group=0,
                      rgba=[*(head_rgb01(color) if i == n else robot_rgb01(color)), 1.0])
    return first


ACTUATIONS = ("computed_torque", "servo")
SERVO_INTEGRATOR = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
"""Integrator of the servo scenes: implicit in the actuators' velocity derivative (kv)."""


def add_servos(spec: mujoco.MjSpec, n_joints: int, *, kp: float, kv: float, limit: float,
               prefix: str = "") -> None:
    """Add one torque-limited PD position servo per hinge ``{prefix}joint1..{n_joints}``.

    A ``general`` actuator with a fixed gain and an affine bias, the force MuJoCo computes is

        τ = clip(kp ctrl - kp q - kv q̇, -limit, limit)

    i.e. MuJoCo's ``position`` actuator (kp, kv) with a force range. A ``position`` actuator
    damps towards zero joint velocity; the plant makes it a PD on the set point's position
    *and* velocity by commanding ctrl = q_s + (kv/kp) q̇_s, which gives exactly
    τ = kp (q_s - q) + kv (q̇_s - q̇) inside the limit (see actuation.py). One actuator per
    joint (rather than a position plus a velocity actuator) keeps the torque limit on the
    total torque, as a real servo's current limit is. With ``implicitfast`` MuJoCo integrates
    the -kv q̇ term implicitly (except while the force is clamped, where it does not depend on
    q̇). Actuators are added in joint order, so actuator r (N-1) + i - 1 drives robot r's
    joint i (:class:`Layout` checks it).
    """
    for i in range(1, n_joints + 1):
        act = spec.add_actuator(name=f"{prefix}servo{i}", target=f"{prefix}joint{i}",
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.dyntype = mujoco.mjtDyn.mjDYN_NONE
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gain = [0.0] * len(act.gainprm)
        bias = [0.0] * len(act.biasprm)
        gain[0] = float(kp)
        bias[1], bias[2] = -float(kp), -float(kv)
        act.gainprm, act.biasprm = gain, bias
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-float(limit), float(limit)]


LOCK_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
"""solimp of the joint locks: impedance 0.9999, the hardest MuJoCo allows (its default 0.9 .. 0.95)."""


def add_locks(spec: mujoco.MjSpec, n_joints: int, *, timestep: float, prefix: str = "") -> None:
    """Add one inactive joint equality ``{prefix}lock{i}`` per hinge ``{prefix}joint{i}``: while
    active (``data.eq_active``) it holds the hinge at q = ``eq_data[0]`` (relative to qpos0, 0
    here), as stiff as MuJoCo's soft constraints allow at this step (solref time constant
    2 ``timestep``, the smallest MuJoCo keeps, critically damped; :data:`LOCK_SOLIMP`). The
    plant's joint-lock fault (docs/plant_faults.md); default scenes have none."""
    for i in range(1, n_joints + 1):
        spec.add_equality(name=f"{prefix}lock{i}", type=mujoco.mjtEq.mjEQ_JOINT,
                          objtype=mujoco.mjtObj.mjOBJ_JOINT, name1=f"{prefix}joint{i}",
                          active=False, solref=[2.0 * timestep, 1.0], solimp=list(LOCK_SOLIMP),
                          data=[0.0] * 12)


def _new_spec(model_name: str, timestep: float) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = model_name
    spec.compiler.degree = False
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    # a diverging run must stay diverged (PlantDiverged), not be reset silently
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    return spec


def robot_spec(geom: SnakeGeometry, root: str = "free", timestep: float = 0.001) -> mujoco.MjSpec:
    """The robot alone (models/snake/snake.xml): one snake at the origin, heading +x."""
    spec = _new_spec("snake", timestep)
    z = geom.link_radius if root == "free" else 0.0
    add_snake(spec.worldbody, geom, root=root, pos=(0.0, 0.0, z))
    return spec


def scene_spec(scenario: Scenario, friction: str | None = None,
               actuation: str | None = None, *, lockable: bool = False) -> mujoco.MjSpec:
    """The scene of ``scenario``: one snake per robot, floor, path markers, cameras, and for
    ``actuation = "servo"`` the joint servos (``friction`` / ``actuation`` default to the
    scenario's own); ``lockable``: one inactive joint lock per hinge (:func:`add_locks`)."""
    mj = scenario.mujoco
    friction = mj.friction if friction is None else friction
    actuation = mj.actuation if actuation is None else actuation
    if friction not in ("viscous", "coulomb"):
        raise ValueError(f"friction = {friction!r}: allowed values are 'viscous', 'coulomb'")
    if actuation not in ACTUATIONS:
        raise ValueError(f"actuation = {actuation!r}: allowed values are "
                         f"{', '.join(map(repr, ACTUATIONS))}")
    root = root_for(friction)
    geom = SnakeGeometry.from_scenario(scenario)
    suffix = "_servo" if actuation == "servo" else ""
    spec = _new_spec(f"{scenario.name}_{friction}{suffix}", mj.timestep)
    if actuation == "servo":
        spec.option.integrator = SERVO_INTEGRATOR
    spec.visual.global_.offwidth, spec.visual.global_.offheight = OFFSCREEN
    if friction == "viscous":
        spec.option.gravity = [0.0, 0.0, 0.0]
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    else:
        spec.option.gravity = [0.0, 0.0, -9.81]
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC

    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                     rgb1=[0.82, 0.82, 0.80], rgb2=[0.72, 0.72, 0.70])
    mat = spec.add_material(name="grid", texrepeat=[1.0, 1.0], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    wb = spec.worldbody
    wb.add_light(name="sun", pos=[0.0, 0.0, 10.0], dir=[0.0, 0.0, -1.0],
                 type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
                material="grid", contype=0, conaffinity=0, condim=3)

    robots = scenario.formation.robots
    x_end = max(rb.x0 for rb in robots) + scenario.formation.v_d * scenario.simulation.duration
    x_lo = min(rb.x0 for rb in robots) - geom.n_links * geom.link_length
    x_hi = x_end + geom.n_links * geom.link_length
    for rb in robots:
        wb.add_geom(name=f"path{rb.id}", type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.5 * (x_hi - x_lo) + 1.0, 0.005, 0.0005],
                    pos=[0.5 * (x_lo + x_hi), rb.y_path, 0.0005],
                    contype=0, conaffinity=0, group=PATH_GROUP, rgba=[0.1, 0.1, 0.1, 0.6])

    z = geom.link_radius
    for k, rb in enumerate(robots):
        theta = math.radians(rb.theta0_deg)
        xt, yt = tail_pose(geom, rb.x0, rb.y0, theta)
        add_snake(wb, geom, root=root, prefix=f"r{rb.id}_", pos=(xt, yt, z), yaw=theta,
                  color=k)
        if friction == "coulomb":
            for i in range(1, geom.n_links + 1):
                name = f"r{rb.id}_link{i}"
                spec.add_pair(name=name, geomname1="floor", geomname2=name, condim=3,
                              friction=[mj.mu_t, mj.mu_n, 0.0, 0.0, 0.0])
        if actuation == "servo":
            add_servos(spec, geom.n_links - 1, kp=mj.servo_kp, kv=mj.servo_kd,
                       limit=mj.torque_limit, prefix=f"r{rb.id}_")
    if lockable:
        for rb in robots:
            add_locks(spec, geom.n_links - 1, timestep=mj.timestep, prefix=f"r{rb.id}_")

    # per-link sensors the plant reads every physics step (contiguous blocks, robot-major):
    # centre-of-mass linear velocity and link axis (tail -> head), both in the world frame
    for kind, stype in (("vel", mujoco.mjtSensor.mjSENS_FRAMELINVEL),
                        ("axis", mujoco.mjtSensor.mjSENS_FRAMEXAXIS)):
        for rb in robots:
            for i in range(1, geom.n_links + 1):
                spec.add_sensor(name=f"r{rb.id}_link{i}_{kind}", type=stype,
                                objtype=mujoco.mjtObj.mjOBJ_BODY, objname=f"r{rb.id}_link{i}")

    # cameras: "track" follows the centre of mass of everything, "top" sees the whole run
    xs = [rb.x0 for rb in robots]
    ys = [rb.y0 for rb in robots] + [rb.y_path for rb in robots]
    cx0, cy0 = float(np.mean(xs)), float(np.mean([rb.y0 for rb in robots]))
    wb.add_camera(name="track", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
                  pos=[cx0, cy0 - 3.0, 3.0], quat=_look_down_quat(math.radians(45.0)), fovy=45.0)
    width = (x_hi - x_lo) + 1.0
    height = (max(ys) - min(ys)) + 2.0
    fovy = 45.0
    aspect = OFFSCREEN[0] / OFFSCREEN[1]
    half_v = math.tan(math.radians(fovy) / 2.0)
    h = max(0.5 * height / half_v, 0.5 * width / (half_v * aspect))
    wb.add_camera(name="top", mode=mujoco.mjtCamLight.mjCAMLIGHT_FIXED,
                  pos=[0.5 * (x_lo + x_hi), 0.5 * (max(ys) + min(ys)), round(h, 3)],
                  quat=[1.0, 0.0, 0.0, 0.0], fovy=fovy)
    return spec


def _look_down_quat(tilt: float) -> list[float]:
    """Camera quaternion: looking along +y, pitched down by ``tilt`` from the horizontal.

    A MuJoCo camera looks along its -z axis; the identity looks straight down. Rotating it
    by (π/2 - tilt) about x makes it look along +y, ``tilt`` below the horizon.
    """
    a = 0.5 * (0.5 * math.pi - tilt)
    return [math.cos(a), math.sin(a), 0.0, 0.0]


def build_model(scenario: Scenario) -> mujoco.MjModel:
    """The compiled scene of ``scenario`` (its own friction model)."""
    return scene_spec(scenario).compile()


# ----------------------------------------------------------------------------------------------
# committed models
# ----------------------------------------------------------------------------------------------

EXPERIMENTS = Path(__file__).resolve().parents[3] / "experiments"

_SCENES = {"paper_single": "paper_single.toml", "paper_formation": "paper_formation.toml"}


def generated_files(experiments: Path = EXPERIMENTS) -> dict[str, str]:
    """Relative path (under models/) -> MJCF text of every committed model."""
    sc = load(experiments / "paper_single.toml")
    geom = SnakeGeometry.from_scenario(sc)
    files = {
        "snake/snake.xml": robot_spec(geom, "free", sc.mujoco.timestep),
        "snake/snake_planar.xml": robot_spec(geom, "planar", sc.mujoco.timestep),
    }
    for name, toml in _SCENES.items():
        scenario = load(experiments / toml)
        for friction in ("viscous", "coulomb"):
            files[f"scenes/{name}_{friction}.xml"] = scene_spec(scenario, friction,
                                                                "computed_torque")
            files[f"scenes/{name}_{friction}_servo.xml"] = scene_spec(scenario, friction, "servo")
    out = {}
    for rel, spec in files.items():
        spec.compile()  # to_xml needs a compiled spec; also checks the model
        out[rel] = _header(rel) + spec.to_xml()
    return out


def _header(rel: str) -> str:
    return ("<!-- Generated by `snake-mj models --write models/` "
            f"({rel}); do not edit. -->\n")


def write_models(out_dir: str | Path, *, check: bool = False) -> list[str]:
    """Write (or with ``check`` only compare) the committed models; returns the paths that
    differ from what is on disk (all written ones when not checking)."""
    out_dir = Path(out_dir)
    changed = []
    for rel, text in generated_files().items():
        path = out_dir / rel
        old = path.read_text(encoding="utf-8") if path.exists() else None
        if old != text:
            changed.append(rel)
            if not check:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(text, encoding="utf-8")
    return changed


# ----------------------------------------------------------------------------------------------
# layout of a compiled scene
# ----------------------------------------------------------------------------------------------


L_R, L_N, L_BODY0, L_VEL, L_AXIS, L_NQ, L_NV, L_ROOT_NQ, L_ROOT_NV = range(9)
"""Positions in :meth:`Layout.packed`."""


@dataclass(frozen=True)
class Layout:
    """Where each robot lives in a compiled scene (as :func:`scene_spec` builds it).

    Robots are stored one after the other: the bodies of robot r (0-based) are
    ``body0 + r N ... body0 + r N + N - 1`` (tail to head), its generalised coordinates
    ``qpos[r nq_r : (r+1) nq_r]`` (root first, then joint1..joint{N-1}) and its velocities
    ``qvel[r nv_r : (r+1) nv_r]``. These blocks let every per-step quantity be a numpy view
    (``reshape(R, ...)``) instead of a gather.
    """

    n_robots: int
    n_links: int
    root: str
    body0: int
    nq_r: int
    nv_r: int
    root_nq: int
    root_nv: int
    vel_adr: int
    """sensordata address of the (R, N, 3) block of link centre velocities [m/s]."""
    axis_adr: int
    """sensordata address of the (R, N, 3) block of link axes (unit, tail -> head)."""
    n_servos: int = 0
    """Number of joint servos (0, or R (N-1): actuator r (N-1) + i - 1 drives robot r's joint i)."""

    @property
    def bodies(self) -> slice:
        return slice(self.body0, self.body0 + self.n_robots * self.n_links)

    @property
    def n_joints(self) -> int:
        return self.n_links - 1

    @classmethod
    def of(cls, model: mujoco.MjModel, robot_ids: list[int], n_links: int) -> "Layout":
        n_r = len(robot_ids)
        root = "free" if model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE else "planar"
        root_nq, root_nv = (7, 6) if root == "free" else (3, 3)
        nq_r, nv_r = root_nq + n_links - 1, root_nv + n_links - 1
        body0 = model.body(f"r{robot_ids[0]}_link1").id
        if model.nq != n_r * nq_r or model.nv != n_r * nv_r:
            raise ValueError(f"scene has nq = {model.nq}, nv = {model.nv}; expected "
                             f"{n_r} robots of nq = {nq_r}, nv = {nv_r}")
        for r, rid in enumerate(robot_ids):
            for i in range(1, n_links + 1):
                if model.body(f"r{rid}_link{i}").id != body0 + r * n_links + i - 1:
                    raise ValueError(f"body r{rid}_link{i} is out of order")
            for i in range(1, n_links):
                jid = model.joint(f"r{rid}_joint{i}").id
                if (model.jnt_qposadr[jid] != r * nq_r + root_nq + i - 1
                        or model.jnt_dofadr[jid] != r * nv_r + root_nv + i - 1):
                    raise ValueError(f"joint r{rid}_joint{i} is out of order")
        adr = {}
        for kind, stype in (("vel", mujoco.mjtSensor.mjSENS_FRAMELINVEL),
                            ("axis", mujoco.mjtSensor.mjSENS_FRAMEXAXIS)):
            first = model.sensor(f"r{robot_ids[0]}_link1_{kind}")
            adr[kind] = int(first.adr[0])
            for r, rid in enumerate(robot_ids):
                for i in range(1, n_links + 1):
                    sen = model.sensor(f"r{rid}_link{i}_{kind}")
                    if (sen.type[0] != stype or sen.objid[0] != body0 + r * n_links + i - 1
                            or sen.adr[0] != adr[kind] + 3 * (r * n_links + i - 1)):
                        raise ValueError(f"sensor r{rid}_link{i}_{kind} is out of order")
        if model.nu not in (0, n_r * (n_links - 1)):
            raise ValueError(f"scene has {model.nu} actuators; expected 0 or one per joint "
                             f"({n_r * (n_links - 1)})")
        for a in range(model.nu):
            r, i = divmod(a, n_links - 1)
            jid = model.joint(f"r{robot_ids[r]}_joint{i + 1}").id
            if (model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT
                    or model.actuator_trnid[a, 0] != jid):
                raise ValueError(f"actuator {a} does not drive joint r{robot_ids[r]}_joint{i + 1}")
        return cls(n_r, n_links, root, body0, nq_r, nv_r, root_nq, root_nv, adr["vel"], adr["axis"],
                   int(model.nu))

    def packed(self) -> np.ndarray:
        """The integers of the layout as one int64 array, indexed by the ``L_*`` constants
        (what the compiled kernels take)."""
        return np.array([self.n_robots, self.n_links, self.body0, self.vel_adr, self.axis_adr,
                         self.nq_r, self.nv_r, self.root_nq, self.root_nv], dtype=np.int64)

    def link_velocity(self, data: mujoco.MjData) -> np.ndarray:
        """(R, N, 3) view of the link centre velocity sensors (valid after mj_step1 / mj_forward)."""
        n = self.n_robots * self.n_links * 3
        return data.sensordata[self.vel_adr:self.vel_adr + n].reshape(self.n_robots, self.n_links, 3)

    def link_axis(self, data: mujoco.MjData) -> np.ndarray:
        """(R, N, 3) view of the link axis sensors."""
        n = self.n_robots * self.n_links * 3
        return data.sensordata[self.axis_adr:self.axis_adr + n].reshape(self.n_robots, self.n_links, 3)
