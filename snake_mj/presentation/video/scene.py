"""The video's visual-only MuJoCo scene: a model built with ``MjSpec`` from a scenario (floor,
capsule links in the robots' palette colours, path stripes, centre-of-mass trail meshes) and
its posing, frame by frame, from link poses, a camera and the trail points so far.

Nothing collides and nothing is stepped: links, floor, stripes and light are mocap bodies,
the trails are meshes whose vertices are rewritten (the renderer re-uploads them). A run's
faults (:mod:`~snake_mj.presentation.video.fault_overlay`) add ground patches, joint markers and push
arrows, shown frame by frame. Lengths in metres, times in seconds.
"""

from __future__ import annotations

import bisect
import math

import mujoco
import numpy as np

from snake_mj.core import palette
from snake_mj.presentation.video import cameras
from snake_mj.presentation.video import fault_overlay
from snake_mj.presentation.video.cameras import FOVY_DEG, AZIMUTH_DEG

__all__ = ["SceneModel", "TrailPoints", "floor_levels", "FLOOR_LEVELS", "MIN_RADIUS_PX"]

FLOOR_SQUARE = 1.0
"""Side of the floor's checker squares [m]."""
FLOOR_LEVELS: tuple[float, ...] = (4.0, 8.0, 16.0, 32.0, 64.0)
"""Half-sides [m] of the floor patches a moving camera picks from, frame by frame: the
smallest that covers the view (a view wider than the largest shows the background beyond)."""
FLOOR_PAD = 0.5
"""Floor kept beyond the edges of the view [m]."""
MIN_RADIUS_PX = 2.0
"""Smallest drawn link radius [px] at the frame's camera distance; links are drawn at
``mujoco.link_radius`` unless that is thinner."""
PATH_PALE = 0.35
"""A path stripe's colour: the robot's colour moved this far towards white."""
TRAIL_SHADE = 0.85
"""A trail's colour: the robot's colour scaled by this."""
GHOST_ALPHA = 0.4
"""Opacity of the ghost links (a second plant's snakes drawn over the first: transfer)."""
GHOST_LIFT = 0.6
"""A ghost's colour: the robot's colour moved this far towards white (paler than the solid)."""

_FLOOR_LIGHT = (0.87, 0.87, 0.85)
_FLOOR_DARK = (0.76, 0.77, 0.76)
_TRAIL_Z = 0.003
_PATCH_Z = (0.0005, 0.0015)  # a ground patch's light and dark squares: each over its floor's
_PATCH_TRANSLUCENT_Z = 0.005  # a patch too large to tile: one blended quad over the trails
_PATCH_MAX_SQUARES = 4096
_JOINT_R = 2.2  # a faulted joint's marker radius [link radii]
_ARROW_SHAFT, _ARROW_BARB = 3.0, 0.8  # push arrow lengths [link lengths]
_BARB_RAD = math.radians(30)
_ARROW_PARTS = ("shaft", "barb1", "barb2")
_PATH_Z = 0.002
_FREE = dict(contype=0, conaffinity=0)


def floor_patch(fwd, rays, lookat, distance) -> tuple[float, float, float, tuple]:
    """Where the floor patch goes for one view (:func:`cameras.view_rays`, look-at (3,),
    distance): (centre x, centre y, half-side it needs, the view's footprint). The centre is
    the footprint's, snapped to a 2-square grid so that the checker stays in place."""
    fp = cameras.footprint(fwd, rays, np.asarray(lookat, float)[None],
                           np.array([float(distance)]))
    x0, x1, y0, y1 = fp
    grid = 2 * FLOOR_SQUARE
    cx = grid * round((x0 + x1) / 2 / grid)
    cy = grid * round((y0 + y1) / 2 / grid)
    need = max(cx - x0, x1 - cx, cy - y0, y1 - cy) + FLOOR_PAD
    return cx, cy, need, fp


def floor_levels(path: cameras.CameraPath, aspect: float) -> tuple[float, ...]:
    """The floor patches a whole moving camera path needs: the prefix of
    :data:`FLOOR_LEVELS` up to the first that covers every view (the same frames as all of
    them, fewer meshes)."""
    fwd, rays = cameras.view_rays(path.elevation, path.azimuth, FOVY_DEG, aspect)
    need = max(floor_patch(fwd, rays, a, d)[2] for a, d in zip(path.lookat, path.distance))
    n = next((i for i, h in enumerate(FLOOR_LEVELS) if h >= need), len(FLOOR_LEVELS) - 1)
    return FLOOR_LEVELS[:n + 1]


def _quat_z(angle: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) of rotations by ``angle`` [rad] about z."""
    h = 0.5 * np.asarray(angle, float)
    z = np.zeros_like(h)
    return np.stack([np.cos(h), z, z, np.sin(h)], -1)


def _quad_faces(n: int) -> np.ndarray:
    """Triangles (2n, 3) of n quads whose vertices are 4 in a row, counter-clockwise."""
    base = 4 * np.arange(n)[:, None]
    return np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=0)


def _checker_squares(x0: float, x1: float, y0: float, y1: float, side: float, parity: int,
                     grow: float = 0.0):
    """Vertices (V, 3) and triangles (F, 3) of the squares with (i + j) % 2 == parity of a
    checkerboard of squares centred on (i side, j side), covering [x0, x1] x [y0, y1], at
    z = 0, each grown by ``grow`` [m] on every side."""
    i0, i1 = math.floor(x0 / side - 0.5), math.ceil(x1 / side + 0.5)
    j0, j1 = math.floor(y0 / side - 0.5), math.ceil(y1 / side + 0.5)
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    sel = (ii + jj) % 2 == parity
    cx, cy = ii[sel] * side, jj[sel] * side
    h = side / 2 + grow
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    v = np.zeros((len(cx), 4, 3))
    v[..., 0] = cx[:, None] + corners[:, 0]
    v[..., 1] = cy[:, None] + corners[:, 1]
    return v.reshape(-1, 3), _quad_faces(len(cx))


def _ribbon_quads(a: np.ndarray, b: np.ndarray, half_width: float) -> np.ndarray:
    """Corners (S, 4, 2) of flat quads along the segments a -> b (S, 2), ``half_width``
    either side and extended by it past both ends (no gaps at the joints), counter-clockwise
    seen from above."""
    v = b - a
    length = np.hypot(v[:, 0], v[:, 1])
    u = v / np.where(length > 0, length, 1.0)[:, None]
    n = np.stack([-u[:, 1], u[:, 0]], -1) * half_width
    a, b = a - u * half_width, b + u * half_width
    return np.stack([a - n, b - n, b + n, a + n], 1)


def _add_flat_mesh(spec: mujoco.MjSpec, name: str, v: np.ndarray, f: np.ndarray) -> None:
    """A mesh of upward-facing triangles at z = 0, plus one vertex 1 cm below used by no
    face (the compiler's convex hull needs a volume)."""
    v = np.concatenate([v, [[v[0, 0], v[0, 1], -0.01]]])
    mesh = spec.add_mesh(name=name)
    mesh.uservert = v.ravel().tolist()
    mesh.userface = np.asarray(f).ravel().tolist()
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL


class TrailPoints:
    """The trail's points as they come: times [s] (increasing) and centres of mass (R, 2)."""

    def __init__(self):
        self.t: list[float] = []
        self.p: list[np.ndarray] = []

    def add(self, t: float, p: np.ndarray) -> None:
        self.t.append(float(t))
        self.p.append(np.asarray(p, float))


class SceneModel:
    """The visual-only MuJoCo model of a scenario's robots and its per-frame posing.

    Built from the scenario and the video settings only (nothing of the run but its planned
    end ``t_end``, which sizes the trail meshes, and, for a fixed camera, its one ``view``),
    so a streaming worker builds it before the run's end; :meth:`apply` poses one frame from
    that frame's link poses, camera and the trail points so far.

    Args:
      scenario: the run's scenario (robots, links, paths).
      width, height, camera, trail, reflections: as in :func:`write_video`.
      t_end: the run's end [s] (trail capacity: segments past it are not drawn).
      view: (look-at, distance) of a fixed camera; None for a moving one.
      levels: the floor patches' half-sides for a moving camera (default
        :data:`FLOOR_LEVELS`; a prefix of it gives the same frames where no larger is needed).
      show_robots: draw the snakes (False gives the empty scene, for comparisons).
      ghosts: a second, translucent set of the robots' links (:data:`GHOST_ALPHA`), posed by
        ``apply(ghost_poses=)``: the other plant of a transfer video.
      faults: the run's :class:`~snake_mj.presentation.video.fault_overlay.FaultMarks` (None: no
        fault geoms, the fault-free model); each frame's are shown by ``apply(faults_on=)``.
    """

    def __init__(self, scenario, *, width: int, height: int, camera: str, t_end: float,
                 trail: bool = True, reflections: bool = False, show_robots: bool = True,
                 ghosts: bool = False, faults=None,
                 view: tuple[np.ndarray, float] | None = None,
                 levels: tuple[float, ...] = FLOOR_LEVELS):
        self.elevation = cameras.elevation(camera)
        sc = scenario
        self.width, self.height = int(width), int(height)
        self.aspect = self.width / self.height
        self.n_robots, self.n_links = sc.n_robots, sc.robot.n_links
        self._fwd, self._rays = cameras.view_rays(self.elevation, AZIMUTH_DEG, FOVY_DEG,
                                                    self.aspect)
        self._tan_half = math.tan(math.radians(FOVY_DEG) / 2)
        self.l_link, self.r_link = sc.robot.link_length, sc.mujoco.link_radius
        self.reflections = bool(reflections)
        if view is not None:
            d_low = float(view[1])
            levels = (floor_patch(self._fwd, self._rays, view[0], view[1])[2],)
        else:
            d_low = cameras.closest_distance(self.elevation, self.aspect)
        self.levels = tuple(float(h) for h in levels)
        self.n_trail = max(len(cameras.trail_times(float(t_end))) - 1, 1) if trail else 0
        self.ghosts = bool(ghosts)
        self.fault_marks = faults
        self.model = self._build(sc, d_low, show_robots)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)  # lights, static geoms (the trails' frames)
        self._trail_frames = [(self.data.geom_xpos[g].copy(),
                               self.data.geom_xmat[g].reshape(3, 3).copy())
                              for g in self._trail_geoms]
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.elevation = self.elevation
        self.cam.azimuth = AZIMUTH_DEG
        self._level = None
        self._link_r = None
        self._trail_key = None
        self.dirty_meshes: list[int] = []
        """Meshes whose vertices changed since the last render (to upload)."""

    # -- model -----------------------------------------------------------------------------------

    def _build(self, sc, d_low: float, show_robots: bool) -> mujoco.MjModel:
        spec = mujoco.MjSpec()
        spec.modelname = "snake_mj_video"
        vis = spec.visual
        vis.global_.offwidth = max(self.width, 640)
        vis.global_.offheight = max(self.height, 480)
        vis.global_.fovy = FOVY_DEG
        # llvmpipe is vertex- and fill-bound: no multisampling (its resolve alone costs more
        # than the scene), capsules tessellated just enough for their size on screen at the
        # closest the camera comes, box faces and planes as single quads
        q = vis.quality
        q.offsamples, q.numquads = 0, 1
        mpp_near = 2 * d_low * self._tan_half / self.height
        r_px = self._link_radius(mpp_near) / mpp_near  # largest link radius on screen [px]
        q.numslices, q.numstacks = (8, 2) if r_px < 6 else (12, 4) if r_px < 12 else (16, 6)
        vis.headlight.ambient = [0.32, 0.32, 0.32]
        vis.headlight.diffuse = [0.36, 0.36, 0.36]
        vis.headlight.specular = [0.05, 0.05, 0.05]
        # near clipping plane at 0.01 extents; the extent and the far plane follow the camera
        # distance frame by frame (apply)
        spec.stat.extent = max(0.5, d_low / 2)
        vis.map.znear = 0.01

        sun = spec.worldbody.add_body(name="sun", mocap=True, pos=[0.0, 0.0, 20.0])
        light = sun.add_light(name="sun", pos=[0.0, 0.0, 0.0], dir=[0.25, 0.4, -1.0])
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        light.diffuse = [0.4, 0.4, 0.4]
        light.ambient = [0.0, 0.0, 0.0]
        light.specular = [0.15, 0.15, 0.15]
        light.castshadow = True  # drawn only when the scene's shadow flag is on

        spec.add_material(name="flat", specular=0.0, shininess=0.0, reflectance=0.0)
        spec.add_material(name="body", specular=0.35, shininess=0.4, reflectance=0.0)
        level_geoms = self._add_floor(spec)
        path_bodies = self._add_paths(spec, sc)
        trail_names = self._add_trails(spec)
        link_names = self._add_links(spec, show_robots)
        ghost_names = self._add_links(spec, show_robots, ghost=True) if self.ghosts else []
        fault_names = self._add_faults(spec) if self.fault_marks is not None else None
        model = spec.compile()

        def ids(kind, names):
            return np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=int)

        geom, body, mesh = (mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY,
                            mujoco.mjtObj.mjOBJ_MESH)
        self._level_geoms = [ids(geom, names) for names in level_geoms]
        self._floor_mocap = int(model.body_mocapid[ids(body, ["floor"])[0]])
        self._sun_mocap = int(model.body_mocapid[ids(body, ["sun"])[0]])
        self._path_geoms = ids(geom, path_bodies)
        self._path_mocap = model.body_mocapid[ids(body, path_bodies)]
        self._trail_geoms = ids(geom, trail_names)
        self._trail_meshes = ids(mesh, trail_names)
        for m_id in self._trail_meshes:
            if model.mesh_vertnum[m_id] != 4 * self.n_trail + 1:
                raise AssertionError("the trail mesh's vertices were changed by the compiler")
        self._link_geoms = ids(geom, link_names)
        self._link_mocap = model.body_mocapid[ids(body, link_names)]
        self._ghost_geoms = ids(geom, ghost_names)
        self._ghost_mocap = model.body_mocapid[ids(body, ghost_names)]
        if fault_names is not None:
            patches, joints, arrows = fault_names
            self._patch_geoms = ids(geom, patches)
            self._patch_of = np.array([p for p, _ in self._patch_alpha], int)
            self._patch_alpha = np.array([a for _, a in self._patch_alpha], float)
            self._joint_geoms = ids(geom, joints)
            self._joint_mocap = model.body_mocapid[ids(body, joints)]
            self._arrow_geoms = [ids(geom, [f"{a}_{p}" for p in _ARROW_PARTS]) for a in arrows]
            self._arrow_mocap = model.body_mocapid[ids(body, arrows)]
        return model

    def _add_faults(self, spec: mujoco.MjSpec) -> tuple[list[str], list[str], list[str]]:
        """The fault geoms: each ground patch's (:meth:`_add_patch`), a sphere per faulted
        joint, an arrow (a shaft and two barbs, capsules, tip at the body's origin pointing
        along its x axis) per push; all hidden until a frame shows them. Returns the patches'
        geom names and the joints' and arrows' body names."""
        fm = self.fault_marks
        patch_rgb = [c / 255 for c in fault_overlay.PATCH_RGB]
        fault_rgb = [c / 255 for c in fault_overlay.FAULT_RGB]
        patches, self._patch_alpha = [], []
        for p, rect in enumerate(fm.patches):
            names, alpha = self._add_patch(spec, f"fault_patch{p}", rect, patch_rgb)
            patches += names
            self._patch_alpha += [(p, a) for a in alpha]
        joints = []
        for s in range(len(fm.joints)):
            body = spec.worldbody.add_body(name=f"fault_joint{s}", mocap=True, pos=[0, 0, -1.0])
            body.add_geom(name=body.name, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                          size=[self.r_link, 0, 0], material="body", rgba=[*fault_rgb, 1.0],
                          **_FREE)
            joints.append(body.name)
        arrows = []
        shaft, barb = _ARROW_SHAFT * self.l_link, _ARROW_BARB * self.l_link
        for a in range(len(fm.pushes)):
            body = spec.worldbody.add_body(name=f"fault_push{a}", mocap=True, pos=[0, 0, -1.0])
            for part, (length, ang) in zip(_ARROW_PARTS, ((shaft, 0.0), (barb, _BARB_RAD),
                                                          (barb, -_BARB_RAD))):
                # a capsule along -(cos ang, sin ang) from the origin: its axis z turned to x,
                # then about z
                quat = np.zeros(4)
                mujoco.mju_mulQuat(quat, _quat_z(np.pi + ang),
                                   np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]))
                body.add_geom(name=f"{body.name}_{part}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                              pos=[-length / 2 * math.cos(ang), -length / 2 * math.sin(ang), 0.0],
                              size=[self.r_link, length / 2, 0.0], quat=quat.tolist(),
                              material="body", rgba=[*fault_rgb, 1.0], **_FREE)
            arrows.append(body.name)
        return patches, joints, arrows

    def _add_floor(self, spec: mujoco.MjSpec) -> list[list[str]]:
        """The floor: square patches centred on the floor body (moved under the view each
        frame, on a 2 m grid), one of them shown; returns each patch's geom names."""
        floor = spec.worldbody.add_body(name="floor", mocap=True, pos=[0.0, 0.0, 0.0])
        if self.reflections:
            tex = spec.add_texture(name="checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                   builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=64,
                                   height=64, rgb1=list(_FLOOR_LIGHT), rgb2=list(_FLOOR_DARK))
            mat = spec.add_material(name="floor", texrepeat=[1 / FLOOR_SQUARE] * 2,
                                    texuniform=True, reflectance=0.15, specular=0.0,
                                    shininess=0.0)
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
            # one plane, resized to the patch each frame; the texture's square edges lie
            # half a square from the plane's centre, which sits on the grid
            h = self.levels[0]
            floor.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[h, h, 1.0],
                           material="floor", rgba=[1, 1, 1, 1], **_FREE)
            return [["floor"]]
        # the light and the dark squares as two meshes per patch (no texture sampling, no
        # full-screen plane under them: two draw calls and one layer of pixels); the light
        # squares are grown by 5 mm under the dark ones so that no crack shows
        level_geoms = []
        for i, h in enumerate(self.levels):
            names = []
            for name, parity, grow, z, col in (("floor", 0, 0.005, 0.0, _FLOOR_LIGHT),
                                               ("checker", 1, 0.0, 0.001, _FLOOR_DARK)):
                v, f = _checker_squares(-h, h, -h, h, FLOOR_SQUARE, parity, grow)
                _add_flat_mesh(spec, f"{name}{i}", v, f)
                floor.add_geom(name=f"{name}{i}", type=mujoco.mjtGeom.mjGEOM_MESH,
                               meshname=f"{name}{i}", pos=[0.0, 0.0, z], material="flat",
                               rgba=[*col, 0.0], **_FREE)
                names.append(f"{name}{i}")
            level_geoms.append(names)
        return level_geoms

    def _add_paths(self, spec: mujoco.MjSpec, sc) -> list[str]:
        """The paths y = y_j: pale stripes across the floor patch; returns their names."""
        names = []
        for j, rb in enumerate(sc.formation.robots):
            col = np.array(palette.robot_rgb01(j))
            pale = col + (1 - col) * PATH_PALE
            body = spec.worldbody.add_body(name=f"path{rb.id}", mocap=True,
                                           pos=[0.0, rb.y_path, _PATH_Z])
            body.add_geom(name=f"path{rb.id}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=[1.0, 0.01, 0.0003], material="flat", rgba=[*pale, 1.0], **_FREE)
            names.append(body.name)
        self._path_y = np.array([rb.y_path for rb in sc.formation.robots], float)
        return names

    def _add_trails(self, spec: mujoco.MjSpec) -> list[str]:
        """The centre-of-mass trails: one mesh per robot, one quad per segment; the vertices
        of the segments not drawn yet are collapsed onto one point, the others rewritten when
        the trail grows (or the camera zooms: the width is in pixels) and re-uploaded."""
        names = []
        for j in range(self.n_robots if self.n_trail else 0):
            col = [*(np.array(palette.robot_rgb01(j)) * TRAIL_SHADE), 1.0]
            s = np.arange(self.n_trail, dtype=float)[:, None]
            quads = np.stack([np.concatenate([2 * s + dx, 0 * s + dy], -1)
                              for dx, dy in ((0, 0), (1, 0), (1, 1), (0, 1))], 1)  # (S, 4, 2)
            v = np.concatenate([quads.reshape(-1, 2), np.zeros((4 * self.n_trail, 1))], -1)
            name = f"trail{j + 1}"
            _add_flat_mesh(spec, name, v, _quad_faces(self.n_trail))
            spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                                    pos=[0.0, 0.0, 0.0], material="flat", rgba=col, **_FREE)
            names.append(name)
        return names

    def _add_links(self, spec: mujoco.MjSpec, show_robots: bool, ghost: bool = False
                   ) -> list[str]:
        """The links: mocap bodies, each holding a capsule along the body's x axis, in the
        robot's colour, the head (link N) in its head colour; returns the bodies' names.
        ``ghost``: the translucent, paler set (``g<j>_link<i>``)."""
        names = []
        alpha = (GHOST_ALPHA if ghost else 1.0) if show_robots else 0.0
        for j in range(self.n_robots):
            for i in range(self.n_links):
                body = spec.worldbody.add_body(name=f"{'g' if ghost else 'r'}{j + 1}_link{i + 1}",
                                               mocap=True, pos=[0, 0, -1.0])
                head = i == self.n_links - 1
                rgb = np.array(palette.head_rgb01(j) if head else palette.robot_rgb01(j))
                if ghost:
                    rgb = rgb + (1 - rgb) * GHOST_LIFT
                body.add_geom(name=body.name, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                              size=[self.r_link, self.l_link / 4, 0.0],
                              quat=[math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0], material="body",
                              rgba=[*rgb, alpha], **_FREE)
                names.append(body.name)
        return names

    def _add_patch(self, spec: mujoco.MjSpec, name: str, rect, rgb: list[float]
                   ) -> tuple[list[str], list[float]]:
        """A ground patch (x_min, x_max, y_min, y_max) [m]: its own light and dark checker
        squares, opaque, in the floor's colours blended with ``rgb`` by
        :data:`~snake_mj.presentation.video.fault_overlay.PATCH_ALPHA`, each just above the floor's
        (lighting is linear in the colour, so this is the look of a translucent patch without
        blending, which llvmpipe pays per pixel: +1.0 ms a frame against +0.2 ms, measured with
        experiments/bench_video.py); one blended quad for a patch of more than
        :data:`_PATCH_MAX_SQUARES` squares. Returns the geoms' names and shown opacities."""
        x0, x1, y0, y1 = (float(v) for v in rect)
        a = fault_overlay.PATCH_ALPHA
        n_sq = ((x1 - x0) / FLOOR_SQUARE + 2) * ((y1 - y0) / FLOOR_SQUARE + 2)
        if self.reflections or n_sq > _PATCH_MAX_SQUARES:  # one blended quad over it all
            hx, hy = (x1 - x0) / 2, (y1 - y0) / 2
            _add_flat_mesh(spec, name, np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0],
                                                 [-hx, hy, 0]], float), _quad_faces(1))
            spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                                    pos=[(x0 + x1) / 2, (y0 + y1) / 2, _PATCH_TRANSLUCENT_Z],
                                    material="flat", rgba=[*rgb, 0.0], **_FREE)
            return [name], [a]
        names = []
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        for part, parity, grow, z, floor in (("light", 0, 0.005, _PATCH_Z[0], _FLOOR_LIGHT),
                                             ("dark", 1, 0.0, _PATCH_Z[1], _FLOOR_DARK)):
            v, _ = _checker_squares(x0, x1, y0, y1, FLOOR_SQUARE, parity, grow)
            v[:, 0] = np.clip(v[:, 0], x0, x1) - cx  # squares clipped to the rectangle,
            v[:, 1] = np.clip(v[:, 1], y0, y1) - cy  # about its centre
            q = v.reshape(-1, 4, 3)
            q = q[(np.ptp(q[..., 0], 1) > 0) & (np.ptp(q[..., 1], 1) > 0)]
            if not len(q):
                continue
            verts = q.reshape(-1, 3)  # (the compiler recentres a mesh and moves its geom too)
            col = [(1 - a) * f + a * c for f, c in zip(floor, rgb)]
            _add_flat_mesh(spec, f"{name}_{part}", verts, _quad_faces(len(q)))
            spec.worldbody.add_geom(name=f"{name}_{part}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                    meshname=f"{name}_{part}", pos=[cx, cy, z], material="flat",
                                    rgba=[*col, 0.0], **_FREE)
            names.append(f"{name}_{part}")
        return names, [1.0] * len(names)

    def _link_radius(self, mpp: float) -> float:
        """Drawn link radius [m]: at least MIN_RADIUS_PX pixels, at most 0.45 link lengths."""
        return min(max(self.r_link, MIN_RADIUS_PX * mpp), 0.45 * self.l_link)

    # -- per frame -------------------------------------------------------------------------------

    def apply(self, t: float, poses: np.ndarray, lookat: np.ndarray, distance: float,
              trail: TrailPoints | None, ghost_poses: np.ndarray | None = None,
              faults_on: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
              ) -> mujoco.MjvCamera:
        """Pose the model for the frame at time ``t`` [s] with link poses ``poses`` (R, N, 3),
        camera look-at (3,) and distance [m], and the trail points in ``trail`` (those after
        ``t`` are ignored), the ghosts (when built) at ``ghost_poses`` (R, N, 3), the fault
        geoms (when built) shown where ``faults_on`` (:meth:`FaultMarks.frame`) says; return
        the camera. Meshes to upload are in :attr:`dirty_meshes`."""
        m, d = self.model, self.data
        distance = float(distance)
        mpp = 2 * distance * self._tan_half / self.height  # metres per pixel at the look-at

        # links
        r = self._link_radius(mpp)
        if r != self._link_r:
            for geoms in (self._link_geoms, self._ghost_geoms):
                m.geom_size[geoms, 0] = r
                m.geom_size[geoms, 1] = max(self.l_link / 2 - r, 1e-4)
            self._link_r = r
        self._pose_links(self._link_mocap, poses, r)
        if self.ghosts:
            self._pose_links(self._ghost_mocap, ghost_poses, r * 1.02)  # on top, no z-fight
        if self.fault_marks is not None:
            self._pose_faults(poses, r, faults_on)

        # floor patch, stripes, light, clipping planes
        cx, cy, need, (x0, x1, y0, y1) = floor_patch(self._fwd, self._rays, lookat, distance)
        level = next((i for i, h in enumerate(self.levels) if h >= need), len(self.levels) - 1)
        half = self.levels[level]
        if self.reflections:
            m.geom_size[self._level_geoms[0], :2] = half
        elif level != self._level:
            for i, g in enumerate(self._level_geoms):
                m.geom_rgba[g, 3] = 1.0 if i == level else 0.0
            self._level = level
        d.mocap_pos[self._floor_mocap] = [cx, cy, 0.0]
        d.mocap_pos[self._sun_mocap] = [cx, cy, 20.0]
        d.mocap_pos[self._path_mocap, 0] = cx
        d.mocap_pos[self._path_mocap, 1] = self._path_y
        m.geom_size[self._path_geoms, 0] = half
        m.geom_size[self._path_geoms, 1] = max(0.01, 1.0 * mpp)
        m.stat.extent = max(0.5, distance / 2)
        m.vis.map.zfar = 4 * (distance + max(x1 - x0, y1 - y0)) / m.stat.extent

        if self.n_trail:
            self._pose_trail(t, trail, max(0.006, 0.6 * mpp))
        mujoco.mj_kinematics(m, d)
        self.cam.lookat[:] = lookat
        self.cam.distance = distance
        return self.cam

    def _pose_links(self, mocap: np.ndarray, poses: np.ndarray | None, z: float) -> None:
        """Links at ``poses`` (R, N, 3), their axes at height ``z`` [m]; a non-finite link
        (or all of them, for None) is hidden under the floor."""
        if poses is None:
            poses = np.full((len(mocap), 3), np.nan)
        p = np.asarray(poses, float).reshape(-1, 3)
        ok = np.isfinite(p).all(-1)
        pos = np.empty((len(p), 3))
        pos[:, 0] = np.where(ok, p[:, 0], 0.0)
        pos[:, 1] = np.where(ok, p[:, 1], 0.0)
        pos[:, 2] = np.where(ok, z, -1.0)
        self.data.mocap_pos[mocap] = pos
        self.data.mocap_quat[mocap] = _quat_z(np.where(ok, p[:, 2], 0.0))

    def _pose_faults(self, poses: np.ndarray, r: float, on) -> None:
        """Show the active patches, the markers of the active joints (radius
        :data:`_JOINT_R` link radii, between the links' ends) and the active pushes' arrows
        (tip at the link's centre, or the centre of mass) at link radius ``r``."""
        fm, m, d = self.fault_marks, self.model, self.data
        if on is None:
            on = (np.zeros(len(fm.patches), bool), np.zeros(len(fm.joints), bool),
                  np.zeros(len(fm.pushes), bool))
        patch_on, joint_on, push_on = on
        if len(self._patch_geoms):
            m.geom_rgba[self._patch_geoms, 3] = np.where(np.asarray(patch_on)[self._patch_of],
                                                         self._patch_alpha, 0.0)
        p = np.asarray(poses, float)
        if len(fm.joints):
            m.geom_size[self._joint_geoms, 0] = _JOINT_R * r
            rr, jj = fm.joints[:, 0], fm.joints[:, 1]
            half = 0.5 * self.l_link
            a, b = p[rr, jj], p[rr, jj + 1]  # the links either side: their ends meet there
            x = 0.5 * (a[:, 0] + half * np.cos(a[:, 2]) + b[:, 0] - half * np.cos(b[:, 2]))
            y = 0.5 * (a[:, 1] + half * np.sin(a[:, 2]) + b[:, 1] - half * np.sin(b[:, 2]))
            show = joint_on & np.isfinite(x) & np.isfinite(y)
            d.mocap_pos[self._joint_mocap] = np.stack(
                [np.where(show, x, 0.0), np.where(show, y, 0.0), np.where(show, r, -1.0)], -1)
        for a, ((robot, link), ang, show) in enumerate(zip(fm.pushes, fm.push_angle, push_on)):
            at = p[robot, link, :2] if link >= 0 else p[robot, :, :2].mean(0)
            show = bool(show) and bool(np.isfinite(at).all())
            m.geom_size[self._arrow_geoms[a], 0] = 0.8 * r
            d.mocap_pos[self._arrow_mocap[a]] = [*at, 1.5 * r] if show else [0.0, 0.0, -1.0]
            d.mocap_quat[self._arrow_mocap[a]] = _quat_z(ang)

    def _pose_trail(self, t: float, trail: TrailPoints | None, width: float) -> None:
        n_pts = bisect.bisect_right(trail.t, t + 1e-9) if trail is not None else 0
        n_seg = min(max(n_pts - 1, 0), self.n_trail)
        key = (n_seg, width)
        if key == self._trail_key:
            return
        self._trail_key = key
        pts = np.array(trail.p[:n_seg + 1]) if n_seg else np.zeros((0, self.n_robots, 2))
        for j, (g_pos, g_mat) in enumerate(self._trail_frames):
            m_id = self._trail_meshes[j]
            adr = self.model.mesh_vertadr[m_id]
            verts = self.model.mesh_vert[adr:adr + 4 * self.n_trail + 1]
            hidden = verts[-1].copy()  # the spare vertex below the floor: quads collapse onto it
            local = np.tile(hidden, (4 * self.n_trail, 1))
            if n_seg:
                a, b = pts[:-1, j], pts[1:, j]
                ok = (np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
                      & (np.hypot(*(b - a).T) > 1e-6))
                if ok.any():
                    q = _ribbon_quads(a[ok], b[ok], width).reshape(-1, 2)
                    world = np.concatenate([q, np.full((len(q), 1), _TRAIL_Z)], -1)
                    sel = np.repeat(np.nonzero(ok)[0] * 4, 4) + np.tile(np.arange(4), ok.sum())
                    local[sel] = (world - g_pos) @ g_mat
            verts[:-1] = local
            self.dirty_meshes.append(int(m_id))


