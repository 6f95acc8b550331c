"""Scene geometry for the scripted experts: the shared constants (action scales, gripper
dimensions, clearance), rotations of a downward gripper, and `Scene`, what an expert may read
from the simulator (eef and finger state, object poses, collision-geometry vertices and surface
points, region sites).

Actions are LIBERO's 7-D OSC_POSE deltas at 20 Hz: a position delta in [-1, 1]^3 (x 0.05 m by the
controller), an axis-angle rotation delta in [-1, 1]^3 (x 0.5 rad, world frame) and the gripper
(-1 open, +1 close).
"""

from __future__ import annotations

import math
from collections.abc import Generator
from typing import Any

import mujoco
import numpy as np

GRIP_OPEN, GRIP_CLOSE = -1.0, 1.0
POS_SCALE = 0.05  # m per unit of position action (LIBERO's OSC_POSE output_max)
ROT_SCALE = 0.5  # rad per unit of rotation action
R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper pointing down, fingers closing along world y
FINGER_BELOW_EEF = 0.010  # m: fingertips reach this far below the eef site (Panda, pointing down)
GRIPPER_MAX_WIDTH = 0.075  # m between the finger pads when fully open
GRIPPER_FULL_OPENING = 0.08  # m: finger joint travel, both fingers (the command's range)
GRIPPER_COMMAND_STEP = 0.25  # change of the gripper command per step (0.01 x 25 substeps)
CLEARANCE = 0.03  # m kept between a carried object and anything it passes over

Action = np.ndarray
Program = Generator[Action, None, Any]


# ----------------------------------------------------------------------------------------------
# geometry
# ----------------------------------------------------------------------------------------------


def rotz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_error(r_des: np.ndarray, r_cur: np.ndarray) -> np.ndarray:
    """World-frame axis-angle vector rotating r_cur onto r_des."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, (r_des @ r_cur.T).reshape(-1))  # w, x, y, z
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-9:
        return np.zeros(3)
    return q[1:] / s * 2.0 * math.atan2(s, q[0])


def wrap_half_turn(yaw: float, ref: float = 0.0) -> float:
    """The yaw equivalent to `yaw` modulo pi (the gripper is symmetric) closest to `ref`."""
    return ref + (yaw - ref + math.pi / 2) % math.pi - math.pi / 2


def yaw_of(r: np.ndarray) -> float:
    """Yaw of a downward gripper orientation r = rotz(yaw) @ R_DOWN."""
    return math.atan2(r[1, 0], r[0, 0])


class Scene:
    """What an expert may read from the simulator: eef and finger state, object poses, collision
    bounding boxes and region sites. `env` is the project's LiberoEnv (`envs.libero_env`)."""

    def __init__(self, env):
        self.env = env
        self.raw = env.raw  # the LIBERO problem env (robosuite MujocoEnv)
        self.sim = self.raw.sim
        self.model = self.sim.model._model
        self.data = self.sim.data._data
        self._geoms: dict[str, list[tuple[int, np.ndarray]]] = {}
        self._surfaces: dict[str, list[tuple[int, np.ndarray]]] = {}
        self.events: list[str] = []  # what the expert decided and saw, for debugging failures

    def note(self, what: str) -> None:
        self.events.append(f"t={self.env.t} {what}")

    # robot ------------------------------------------------------------------------------------
    def eef(self) -> np.ndarray:
        return np.asarray(self.env.eef_pos(), dtype=float)

    def eef_rot(self) -> np.ndarray:
        x, y, z, w = self.env.eef_quat()
        r = np.empty(9)
        mujoco.mju_quat2Mat(r, np.array([w, x, y, z], dtype=float))
        return r.reshape(3, 3)

    def reach(self, eef_pos: np.ndarray) -> float:
        """Shoulder-to-wrist distance with the eef at eef_pos, gripper pointing down."""
        base = self.data.xpos[self.model.body("robot0_base").id]
        shoulder = base + np.array([0.0, 0.0, 0.333])
        wrist = np.asarray(eef_pos, dtype=float) + np.array([0.0, 0.0, 0.2])
        return float(np.linalg.norm(wrist - shoulder))

    def gripper_command(self) -> float:
        """The gripper's integrated command c (robosuite's PandaGripper.current_action)."""
        return float(np.ravel(self.raw.robots[0].gripper.current_action)[-1])

    def finger_width(self) -> float:
        q = self.env.gripper_qpos()
        return float(q[0] - q[1])

    # objects ----------------------------------------------------------------------------------
    def body_id(self, name: str) -> int:
        return self.raw.obj_body_id[name]

    def pos(self, name: str) -> np.ndarray:
        if name in self.raw.obj_body_id:
            return self.data.xpos[self.body_id(name)].copy()
        return self.site(name)[0]

    def _collision_geoms(self, name: str) -> list[tuple[int, np.ndarray]]:
        """(geom id, vertices in the geom's frame) of the object's collision geoms."""
        if name not in self._geoms:
            m = self.model
            root = self.body_id(name)
            bodies = {b for b in range(m.nbody) if _is_descendant(m, b, root)}
            out = []
            for g in range(m.ngeom):
                if m.geom_bodyid[g] not in bodies or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
                    continue
                verts = _geom_local_vertices(m, g)
                if verts is not None:
                    out.append((g, verts))
            self._geoms[name] = out
        return self._geoms[name]

    def body_vertices(self, body: int) -> np.ndarray:
        """World vertices of the collision geoms attached to one body (a knob, a drawer)."""
        m = self.model
        parts = []
        for g in range(m.ngeom):
            if m.geom_bodyid[g] != body or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
                continue
            v = _geom_local_vertices(m, g)
            if v is not None:
                parts.append(v @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g])
        return np.concatenate(parts) if parts else self.data.xpos[body][None].copy()

    def joint(self, name: str) -> tuple[str, int]:
        """The (first) joint of an articulated object or region site, and the body it moves."""
        if name in self.raw.object_sites_dict and self.raw.object_sites_dict[name].joints:
            joint = self.raw.object_sites_dict[name].joints[0]
        else:
            joint = self.raw.get_object(name).joints[0]
        return joint, int(self.model.jnt_bodyid[self.model.joint(joint).id])

    def vertices(self, name: str) -> np.ndarray:
        """World-frame vertices (mesh vertices, primitive corners) of the object's collision geoms."""
        parts = [
            v @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g] for g, v in self._collision_geoms(name)
        ]
        return np.concatenate(parts) if parts else self.pos(name)[None]

    def surface_points(self, name: str) -> np.ndarray:
        """World points covering each collision geom's bounding box surface (<= 1 cm apart): what
        an obstacle is made of for clearance checks (a big box's 8 corners alone would let a
        footprint sit inside it)."""
        if name not in self._surfaces:
            self._surfaces[name] = [(g, _box_surface_grid(v.min(0), v.max(0))) for g, v in self._collision_geoms(name)]
        parts = [p @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g] for g, p in self._surfaces[name]]
        return np.concatenate(parts) if parts else self.pos(name)[None]

    def aabb(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        v = self.vertices(name)
        return v.min(0), v.max(0)

    def site(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A region site's world position, half-size (world axes) and rotation."""
        sid = self.model.site(name).id
        pos = self.data.site_xpos[sid].copy()
        mat = self.data.site_xmat[sid].reshape(3, 3).copy()
        size = getattr(self.raw.object_sites_dict.get(name), "size", None)
        size = np.asarray(self.model.site_size[sid] if size is None else size, dtype=float)
        return pos, np.abs(mat @ size), mat

    def object_names(self) -> list[str]:
        return list(self.raw.obj_body_id)


def _is_descendant(m, body: int, root: int) -> bool:
    while body != root and body != 0:
        body = m.body_parentid[body]
    return body == root


def _box_surface_grid(lo: np.ndarray, hi: np.ndarray, spacing: float = 0.01) -> np.ndarray:
    axes = [np.linspace(l, h, max(2, int(np.ceil((h - l) / spacing)) + 1)) for l, h in zip(lo, hi)]  # noqa: E741
    faces = []
    for k in range(3):
        i, j = [a for a in range(3) if a != k]
        gi, gj = np.meshgrid(axes[i], axes[j], indexing="ij")
        for side in (lo[k], hi[k]):
            f = np.empty((gi.size, 3))
            f[:, i], f[:, j], f[:, k] = gi.ravel(), gj.ravel(), side
            faces.append(f)
    return np.concatenate(faces)


def _geom_local_vertices(m, g: int) -> np.ndarray | None:
    t, s = m.geom_type[g], m.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = m.geom_dataid[g]
        a, n = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        return np.asarray(m.mesh_vert[a : a + n], dtype=float)
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        half = s
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        half = np.full(3, s[0])
    elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        half = np.array([s[0], s[0], s[1]])
    elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        half = np.array([s[0], s[0], s[1] + s[0]])
    else:
        return None
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    return corners * half
