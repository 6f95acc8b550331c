"""Scripted experts for LIBERO tasks, from simulator object poses and OSC_POSE delta actions.

An expert is a small program over reusable primitives (move, descend with a stall detector, grasp
with a stall detector, lift, carry, release, retreat, drawer pull/push, knob turn), composed per task
from the task's BDDL goal predicates; a few tasks add a per-task override in `TASK_OVERRIDES`.
Every target is read from the simulator while the episode runs (object poses, collision-geometry
bounding boxes, region sites), so the experts also work from E_aug-perturbed initial states; they
use no randomness, so an episode is a deterministic function of its initial state.

Actions are LIBERO's 7-D OSC_POSE deltas at 20 Hz: a position delta in [-1, 1]^3 (x 0.05 m by the
controller), an axis-angle rotation delta in [-1, 1]^3 (x 0.5 rad, world frame) and the gripper
(-1 open, +1 close).

Primitives are generators: they `yield` one action per env step and `return` an outcome, so a
program reads top to bottom (`ok = yield from pick(s, obj)`) and each phase carries its own timeout:
a failing episode ends instead of spinning to the horizon.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

GRIP_OPEN, GRIP_CLOSE = -1.0, 1.0
POS_SCALE = 0.05   # m per unit of position action (LIBERO's OSC_POSE output_max)
ROT_SCALE = 0.5    # rad per unit of rotation action
R_DOWN = np.diag([1.0, -1.0, -1.0])  # gripper pointing down, fingers closing along world y
FINGER_BELOW_EEF = 0.010  # m: fingertips reach this far below the eef site (Panda, pointing down)
GRIPPER_MAX_WIDTH = 0.075  # m between the finger pads when fully open
GRIPPER_FULL_OPENING = 0.08  # m: finger joint travel, both fingers (the command's range)
GRIPPER_COMMAND_STEP = 0.25  # change of the gripper command per step (0.01 x 25 substeps)
CLEARANCE = 0.03   # m kept between a carried object and anything it passes over
SETTLE_AFTER_DONE = 15  # steps an episode goes on after the expert's program ends (objects settle)
MAX_ACTION_STEP = 0.25  # largest change of an arm action component from one step to the next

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
        parts = [v @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g]
                 for g, v in self._collision_geoms(name)]
        return np.concatenate(parts) if parts else self.pos(name)[None]

    def surface_points(self, name: str) -> np.ndarray:
        """World points covering each collision geom's bounding box surface (<= 1 cm apart): what
        an obstacle is made of for clearance checks (a big box's 8 corners alone would let a
        footprint sit inside it)."""
        if name not in self._surfaces:
            self._surfaces[name] = [(g, _box_surface_grid(v.min(0), v.max(0)))
                                    for g, v in self._collision_geoms(name)]
        parts = [p @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g]
                 for g, p in self._surfaces[name]]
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
    axes = [np.linspace(l, h, max(2, int(np.ceil((h - l) / spacing)) + 1)) for l, h in zip(lo, hi)]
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
        return np.asarray(m.mesh_vert[a:a + n], dtype=float)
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


# ----------------------------------------------------------------------------------------------
# servo: one action towards a pose
# ----------------------------------------------------------------------------------------------

def servo(s: Scene, target: np.ndarray, orientation: float | np.ndarray, grip: float,
          vmax: float = 1.0, gain: float = 1.0) -> Action:
    """P-control towards a target position and orientation (a downward gripper's yaw, or a
    rotation matrix), speed-limited to vmax."""
    d = (np.asarray(target, dtype=float) - s.eef()) / POS_SCALE * gain
    n = np.linalg.norm(d)
    if n > vmax:
        d *= vmax / n
    r_des = orientation if np.ndim(orientation) == 2 else rotz(orientation) @ R_DOWN
    r = np.clip(rot_error(r_des, s.eef_rot()) / ROT_SCALE * 1.5, -1.0, 1.0)
    return np.concatenate([d, r, [grip]])


# ----------------------------------------------------------------------------------------------
# primitives
# ----------------------------------------------------------------------------------------------

@dataclass
class Hand:
    """What the gripper is doing between primitives: its yaw and gripper command, or a finger
    opening to hold (`width`, m: a pre-shape for tight spots)."""
    yaw: float = 0.0
    grip: float = GRIP_OPEN
    width: float | None = None
    rot: np.ndarray | None = None  # a full orientation instead of pointing down at `yaw`

    def orientation(self) -> float | np.ndarray:
        return self.yaw if self.rot is None else self.rot

    def rot_matrix(self) -> np.ndarray:
        return rotz(self.yaw) @ R_DOWN if self.rot is None else self.rot

    def command(self, s: Scene) -> float:
        """The gripper action this step. The Panda gripper's command c in [-1, 1] (fingers'
        position target: opening 0.08 * (1 - c) / 2) integrates the action's sign, a quarter of
        its range per step, and holds at 0: a width is reached by stepping c to it, then 0."""
        if self.width is None:
            return self.grip
        diff = (1.0 - 2.0 * self.width / GRIPPER_FULL_OPENING) - s.gripper_command()
        return 0.0 if abs(diff) <= GRIPPER_COMMAND_STEP / 2 else math.copysign(1.0, diff)


def move_to(s: Scene, hand: Hand, target: Callable[[], np.ndarray] | np.ndarray, tol: float = 0.008,
            timeout: int = 80, vmax: float = 1.0, rot_tol: float = 0.08,
            settle: float | None = None) -> Program:
    """Go to a position (fixed, or re-read every step) keeping the hand's yaw and grip; with
    `settle`, also wait until the hand moves less than that per step (no overshoot carried on)."""
    last = s.eef()
    for _ in range(timeout):
        tgt = target() if callable(target) else target
        e = s.eef()
        err = np.linalg.norm(tgt - e)
        rerr = np.linalg.norm(rot_error(hand.rot_matrix(), s.eef_rot()))
        still = settle is None or np.linalg.norm(e - last) < settle
        last = e
        if err < tol and rerr < rot_tol and still:
            return True
        yield servo(s, tgt, hand.orientation(), hand.command(s), vmax)
    return False


ABORTED = "aborted"


def guarded(prog: Program, guard: Callable[[], bool]) -> Program:
    """Run a primitive while guard() holds; ABORTED as soon as it does not."""
    while True:
        if not guard():
            prog.close()
            return ABORTED
        try:
            action = next(prog)
        except StopIteration as stop:
            return stop.value
        yield action


def descend(s: Scene, hand: Hand, xy: Callable[[], np.ndarray], z: float, timeout: int = 60,
            vmax: float = 0.5, stall_steps: int = 4, stall_dz: float = 0.0015) -> Program:
    """Go down to height z above xy; stop early once the hand stalls (fingers on something)."""
    hist: list[float] = []
    for _ in range(timeout):
        e = s.eef()
        if e[2] - z < 0.004:
            return "reached"
        hist.append(e[2])
        if len(hist) > stall_steps and hist[-stall_steps - 1] - hist[-1] < stall_dz:
            return "stalled"
        yield servo(s, np.array([*xy()[:2], z]), hand.orientation(), hand.command(s), vmax)
    return "timeout"


def actuate_gripper(s: Scene, hand: Hand, grip: float, hold: np.ndarray | None = None,
                    min_steps: int = 4, timeout: int = 25) -> Program:
    """Close or open the gripper in place; done once the fingers stop moving (stall detector)."""
    hand.grip, hand.width = grip, None
    hold = s.eef() if hold is None else hold
    widths = []
    for t in range(timeout):
        widths.append(s.finger_width())
        if grip < 0 and widths[-1] > GRIPPER_MAX_WIDTH:
            break
        # the fingers take a few steps to start moving: only a stall after they moved counts
        moved = abs(widths[-1] - widths[0]) > 0.004
        if t >= min_steps and (moved or t >= 10) and abs(widths[-1] - widths[-4]) < 4e-4:
            break
        yield servo(s, hold, hand.orientation(), grip, vmax=0.3)
    return s.finger_width()


# ----------------------------------------------------------------------------------------------
# grasp planning
# ----------------------------------------------------------------------------------------------

@dataclass
class Grasp:
    point: np.ndarray     # eef position at the grasp (world)
    yaw: float            # gripper yaw
    approach_z: float     # eef height to come down from
    width: float | None = None  # finger opening to come down with (None: fully open)


# The open gripper seen from above, in its own frame (a: the fingers' closing axis, b: across it):
# half-extents of the fingers and of the hand, and where they start above the eef site.
FINGERS_HALF = (0.066, 0.013)
FINGER_THICKNESS = 0.028  # from a finger pad's face to the finger's outer side
FINGER_HEIGHT = 0.045     # fingers reach this far above the eef site
RIM_PRESHAPE = 0.03       # finger opening for rim grasps: the wall plus room for error
# The Panda's elbow straightens (joint 4 at its limit, a singularity OSC cannot leave) when the
# wrist is ~0.76 m from the shoulder; grasps beyond COMFORT_REACH pay REACH_PENALTY per metre.
COMFORT_REACH = 0.68
REACH_PENALTY = 1.0
HAND_HALF = (0.105, 0.036)
HAND_ABOVE_EEF = 0.03


def closing_axis(yaw: float) -> np.ndarray:
    """World xy direction the fingers close along when the downward gripper has this yaw."""
    return np.array([math.sin(yaw), -math.cos(yaw)])


def extent(v: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    p = v[:, :2] @ u
    return float(p.min()), float(p.max())


def grasp_clearance(point: np.ndarray, yaw: float, obstacles: list[np.ndarray],
                    width: float | None = None) -> float:
    """Smallest horizontal gap between the gripper coming straight down onto `point` (fingers,
    open or pre-shaped to `width`, and hand as boxes, each from its lower edge up) and any
    obstacle point it could hit."""
    a = closing_axis(yaw)
    b = np.array([-a[1], a[0]])
    fingers = FINGERS_HALF if width is None else (width / 2 + FINGER_THICKNESS, FINGERS_HALF[1])
    best = np.inf
    for v in obstacles:
        rel = v[:, :2] - point[:2]
        pa, pb = np.abs(rel @ a), np.abs(rel @ b)
        for (ha, hb), z0 in ((fingers, -FINGER_BELOW_EEF), (HAND_HALF, HAND_ABOVE_EEF)):
            m = v[:, 2] > point[2] + z0
            if m.any():
                d = np.hypot(np.maximum(pa[m] - ha, 0.0), np.maximum(pb[m] - hb, 0.0))
                best = min(best, float(d.min()))
    return best


def grasp_candidates(s: Scene, obj: str, hand: Hand, toward: np.ndarray | None = None,
                     height_frac: float = 0.6,
                     top_margin: float = 0.025, rim_depths: tuple[float, ...] = (0.022, 0.016, 0.011),
                     rim_inset: float = 0.012) -> list[tuple[Grasp, float]]:
    """(grasp, penalty) pairs. Objects narrow enough in some direction are grasped through the
    body, fingers across it at any yaw that fits, shifted along the other axis if that gives room;
    wider ones (bowls, plates) by pinching the rim, fingers radial."""
    v = s.vertices(obj)
    lo, hi = v.min(0), v.max(0)
    h = hi[2] - lo[2]
    out = []
    for k in range(12):
        yaw = wrap_half_turn(math.pi * k / 12, hand.yaw)
        a = closing_axis(yaw)
        b = np.array([-a[1], a[0]])
        alo, ahi = extent(v, a)
        if ahi - alo > GRIPPER_MAX_WIDTH - 0.01:
            continue
        blo, bhi = extent(v, b)
        z = lo[2] + max(FINGER_BELOW_EEF + 0.002, min(h * height_frac, h - top_margin))
        half_room = max(0.0, (bhi - blo) / 2 - 0.02)
        for off in np.arange(-half_room, half_room + 1e-9, 0.01) if half_room > 0 else [0.0]:
            xy = a * (alo + ahi) / 2 + b * ((blo + bhi) / 2 + off)
            pen = 0.3 * abs(off) + 0.01 * abs(yaw - hand.yaw) + 0.2 * (ahi - alo)
            out.append((Grasp(np.array([*xy, z]), yaw, hi[2] + 0.06), pen))
    if out:
        return out
    # Too wide as a whole: a part narrow enough over the fingers' height (a lid knob, a neck)
    dense = s.surface_points(obj)
    for z in np.arange(lo[2] + FINGER_BELOW_EEF + 0.002, hi[2] - 0.008, 0.005):
        part = dense[(dense[:, 2] > z - FINGER_BELOW_EEF) & (dense[:, 2] < z + FINGER_HEIGHT)]
        if len(part) < 4:
            continue
        for k in range(12):
            yaw = wrap_half_turn(math.pi * k / 12, hand.yaw)
            a = closing_axis(yaw)
            b = np.array([-a[1], a[0]])
            alo, ahi = extent(part, a)
            if ahi - alo > GRIPPER_MAX_WIDTH - 0.01:
                continue
            blo, bhi = extent(part, b)
            xy = a * (alo + ahi) / 2 + b * (blo + bhi) / 2
            pen = 0.01 * abs(yaw - hand.yaw) + 0.2 * (ahi - alo) + 0.1 * abs(z - (lo[2] + h * height_frac))
            out.append((Grasp(np.array([*xy, z]), yaw, hi[2] + 0.06), pen))
    if out:
        return out
    out = handle_grasps(dense, hand)
    if out:
        return out
    c = (lo[:2] + hi[:2]) / 2
    rim_radius = extent(v[v[:, 2] > hi[2] - 0.01], np.array([1.0, 0.0]))
    rim_radius = (rim_radius[1] - rim_radius[0]) / 2
    for k in range(24):
        ang = math.pi + 2 * math.pi * k / 24
        u = np.array([math.cos(ang), math.sin(ang)])
        rel = v[:, :2] - c
        r = rel @ u
        sector = (r > 0.6 * (extent(v, u)[1] - c @ u)) & (np.abs(rel @ np.array([-u[1], u[0]])) < 0.3 * r)
        if sector.sum() < 3 or r[sector].max() > rim_radius + 0.015:
            continue  # (something sticks out on this side: a mug's handle)
        # the rim's own height on this side (a bowl resting on something can be tilted)
        top = v[sector, 2].max()
        zs, rs = v[sector, 2], r[sector]
        fit = np.polyfit(zs, rs, 1) if np.ptp(zs) > 0.005 else None
        yaw = wrap_half_turn(ang + math.pi / 2, hand.yaw)
        # prefer the side facing the robot (-x): shorter reach, the arm stays clear of the object
        pen = 0.01 * abs(yaw - hand.yaw) + 0.005 * (1 - math.cos(ang - math.pi))
        if toward is not None and np.linalg.norm(toward[:2] - c) > 1e-6:
            # held by a side the carry moves along, the object swings less
            d = (toward[:2] - c) / np.linalg.norm(toward[:2] - c)
            pen += 0.01 * abs(u[0] * d[1] - u[1] * d[0])
        # deeper grips hold better; shallower ones keep the hand above whatever the object is in
        for depth in rim_depths:
            z = max(top - depth, lo[2] + FINGER_BELOW_EEF + 0.002)
            # the wall's mid-line r(z) (a least-squares line through its vertices on this side)
            # at the finger pads' height: the fingers close on both faces of the wall at once
            radius = fit[0] * (z + 0.0035) + fit[1] if fit is not None else rs.max() - rim_inset
            out.append((Grasp(np.array([*(c + u * radius), z]), yaw, hi[2] + 0.06, width=RIM_PRESHAPE),
                        pen + 1.0 * (rim_depths[0] - depth)))
    return out


def handle_grasps(pts: np.ndarray, hand: Hand) -> list[tuple[Grasp, float]]:
    """A lidded object too wide to grasp (a moka pot) by its handle: what sticks out sideways
    beyond the body, gripped across near its top, fingers closing tangentially."""
    lo, hi = pts.min(0), pts.max(0)
    base = pts[pts[:, 2] < lo[2] + 0.02]
    c = base[:, :2].mean(0)
    r = np.linalg.norm(pts[:, :2] - c, axis=1)
    r_body = float(np.percentile(np.linalg.norm(base[:, :2] - c, axis=1), 95))
    top = pts[pts[:, 2] > hi[2] - 0.015]
    if not (np.linalg.norm(top[:, :2] - c, axis=1) < 0.4 * r_body).any():
        return []  # an open top (a mug, a bowl): the rim is the better grip
    body_top = pts[r <= r_body + 0.01, 2].max()
    out_pts = pts[r > r_body + 0.02]
    if len(out_pts) < 4:
        return []
    u = out_pts[:, :2].mean(0) - c
    u /= np.linalg.norm(u)
    a = np.array([-u[1], u[0]])  # closing axis: across the handle's plane
    yaw = wrap_half_turn(math.atan2(a[1], a[0]) + math.pi / 2, hand.yaw)
    out = []
    for z in np.arange(out_pts[:, 2].max() - 0.012, np.median(out_pts[:, 2]), -0.005):
        band = out_pts[(out_pts[:, 2] > z - FINGER_BELOW_EEF) & (out_pts[:, 2] < z + FINGER_HEIGHT)]
        if len(band) < 4:
            continue
        alo, ahi = extent(band, a)
        if ahi - alo > GRIPPER_MAX_WIDTH - 0.02:
            continue
        radial = band[:, :2] @ u - c @ u
        xy = c + u * (radial.max() - 0.012) + a * ((alo + ahi) / 2 - c @ a)
        # the hand (HAND_ABOVE_EEF up) must pass over the body's top beside the handle
        pen = 0.3 * max(0.0, body_top + 0.005 - (z + HAND_ABOVE_EEF)) + 0.1 * (out_pts[:, 2].max() - z)
        out.append((Grasp(np.array([*xy, z]), yaw, hi[2] + 0.06), pen))
    return out


def grasp_for(s: Scene, obj: str, hand: Hand, toward: np.ndarray | None = None,
              enough_room: float = 0.025) -> Grasp:
    """The candidate grasp with the best room around the gripper (capped: beyond `enough_room`
    the penalties decide)."""
    obstacles = [s.surface_points(o) for o in s.object_names() if o != obj]
    best, best_score = None, -np.inf
    for g, pen in grasp_candidates(s, obj, hand, toward):
        score = min(grasp_clearance(g.point, g.yaw, obstacles, g.width), enough_room) - pen
        score -= REACH_PENALTY * max(0.0, s.reach(g.point) - COMFORT_REACH)
        if score > best_score:
            best, best_score = g, score
    return best


# ----------------------------------------------------------------------------------------------
# clearance
# ----------------------------------------------------------------------------------------------

def obstacle_top(s: Scene, a_xy: np.ndarray, b_xy: np.ndarray, radius: float,
                 exclude: tuple[str, ...] = ()) -> float:
    """Highest top of any object whose bounding box comes within `radius` of the segment a-b."""
    top = -np.inf
    for o in s.object_names():
        if o in exclude:
            continue
        lo, hi = s.aabb(o)
        if _segment_box_dist2d(a_xy, b_xy, lo, hi) < radius:
            top = max(top, hi[2])
    return top


def _box_dist2d(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    d = np.maximum(np.maximum(lo[:2] - p, p - hi[:2]), 0.0)
    return float(np.linalg.norm(d))


def _segment_box_dist2d(a, b, lo, hi, n: int = 12) -> float:
    return min(_box_dist2d(a + (b - a) * t, lo, hi) for t in np.linspace(0.0, 1.0, n))


@dataclass
class Footprint:
    """Something moving with the hand, seen from above: a rectangle (half-extents along the
    fingers' closing axis and across it, at the hand's yaw) or a disc (radius), centred at
    `offset` from the eef in xy, whose lowest point is `bottom` metres relative to the eef."""
    bottom: float
    half: tuple[float, float] | None = None
    radius: float | None = None
    offset: np.ndarray = field(default_factory=lambda: np.zeros(2))


def required_z(points: np.ndarray, obstacles: np.ndarray, yaw: float,
               footprints: list[Footprint]) -> np.ndarray:
    """For each eef xy in `points`, the lowest eef height keeping every footprint CLEARANCE above
    the obstacle vertices beneath it."""
    a = closing_axis(yaw)
    b = np.array([-a[1], a[0]])
    z = np.full(len(points), -np.inf)
    if len(obstacles) == 0:
        return z
    for fp in footprints:
        rel = obstacles[None, :, :2] - (points[:, None, :2] + fp.offset)
        if fp.radius is not None:
            inside = np.linalg.norm(rel, axis=-1) < fp.radius
        else:
            inside = (np.abs(rel @ a) < fp.half[0]) & (np.abs(rel @ b) < fp.half[1])
        top = np.where(inside, obstacles[None, :, 2], -np.inf).max(axis=1)
        z = np.maximum(z, top + CLEARANCE - fp.bottom)
    return z


def clear_path(s: Scene, start: np.ndarray, goal: np.ndarray, yaw: float, footprints: list[Footprint],
               exclude: tuple[str, ...], spacing: float = 0.01, window: int = 2) -> np.ndarray:
    """Waypoints (K, 3) from `start` to above `goal` (xy; its z is the lowest height allowed at
    the end), straight in xy, each as low as the footprints' clearance over other objects allows."""
    obstacles = [s.surface_points(o) for o in s.object_names() if o not in exclude]
    obstacles = np.concatenate(obstacles) if obstacles else np.zeros((0, 3))
    n = max(2, int(np.linalg.norm(goal[:2] - start[:2]) / spacing) + 1)
    xy = start[:2] + (goal[:2] - start[:2]) * np.linspace(0.0, 1.0, n)[:, None]
    z = required_z(xy, obstacles, yaw, footprints)
    z = np.array([z[max(0, i - window):i + window + 1].max() for i in range(n)])
    z = np.maximum(z, goal[2])
    z[0] = max(z[0], start[2])
    pts = np.column_stack([xy, z])
    return np.vstack([start[None], pts])


def follow(s: Scene, hand: Hand, path: np.ndarray, lookahead: float = 0.05, tol: float = 0.01,
           timeout: int = 200, vmax: float = 1.0) -> Program:
    """Pure pursuit along a polyline: aim `lookahead` metres ahead of the closest point reached."""
    seg = np.diff(path, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]
    progress = 0.0
    for _ in range(timeout):
        e = s.eef()
        if np.linalg.norm(path[-1] - e) < tol:
            return True
        # closest point on the path, never going back
        best_d, best_s = np.inf, progress
        for i in range(len(seg)):
            if seg_len[i] < 1e-9 or cum[i + 1] < progress - 1e-9:
                continue
            u = np.clip((e - path[i]) @ seg[i] / seg_len[i] ** 2, 0.0, 1.0)
            d = np.linalg.norm(path[i] + u * seg[i] - e)
            if d < best_d:
                best_d, best_s = d, cum[i] + u * seg_len[i]
        progress = max(progress, best_s)
        at = min(progress + lookahead, total)
        i = min(int(np.searchsorted(cum, at, side="right")) - 1, len(seg) - 1)
        u = 0.0 if seg_len[i] < 1e-9 else (at - cum[i]) / seg_len[i]
        yield servo(s, path[i] + u * seg[i], hand.orientation(), hand.command(s), vmax)
    return False


# ----------------------------------------------------------------------------------------------
# skills
# ----------------------------------------------------------------------------------------------

def pick(s: Scene, hand: Hand, obj: str, toward: np.ndarray | None = None,
         grasp: Grasp | None = None, retries: int = 1) -> Program:
    """Approach above the object, descend, grasp, lift; True when the object came up with the hand.
    `toward`: where it will be carried (xy), which a rim grasp takes into account."""
    for _ in range(retries + 1):
        g = grasp or grasp_for(s, obj, hand, toward)
        if g is None:
            s.note(f"pick {obj}: no grasp fits")
            return False
        hand.yaw = g.yaw
        e = s.eef()
        lo, hi = s.aabb(obj)
        # come in above everything between here and the object (the hand is ~10 cm tall)
        over = obstacle_top(s, e[:2], g.point[:2], 0.06, exclude=(obj,))
        pre_z = max(g.approach_z, over + CLEARANCE + FINGER_BELOW_EEF)
        if e[2] < pre_z - 0.02:
            yield from move_to(s, hand, np.array([*e[:2], pre_z]), tol=0.02, timeout=40)
        hand.grip, hand.width = GRIP_OPEN, g.width
        yield from move_to(s, hand, np.array([*g.point[:2], pre_z]), tol=0.006, timeout=100, settle=0.002)
        s.note(f"pick {obj}: grasp {np.round(g.point, 3).tolist()} yaw {g.yaw:.2f}, object at "
               f"{np.round(s.pos(obj), 3).tolist()}")
        r = yield from descend(s, hand, lambda: g.point, g.point[2], timeout=60)
        width = yield from actuate_gripper(s, hand, GRIP_CLOSE)
        yield from slide_clear(s, hand, obj)
        z0_obj, z0_eef = s.pos(obj)[2], s.eef()[2]
        lift_z = z0_eef + 0.06
        yield from move_to(s, hand, np.array([*s.eef()[:2], lift_z]), tol=0.01, timeout=30, vmax=0.6)
        held = (s.pos(obj)[2] - z0_obj) > 0.75 * (s.eef()[2] - z0_eef) and s.finger_width() > 0.002
        s.note(f"descend {r} at z {z0_eef:.3f}, closed to {width:.4f}, held={held}")
        if held:
            return True
        yield from actuate_gripper(s, hand, GRIP_OPEN)
        grasp = None
    return False


def slide_clear(s: Scene, hand: Hand, obj: str, max_shift: float = 0.05) -> Program:
    """Before lifting a grasped object straight up: if something overhangs it (a bowl at the back
    of a half-open drawer, under the cabinet's top), slide it out from under first, along the
    floor it stands on, by the shortest shift that clears the overhang."""
    v = s.vertices(obj)
    c = s.pos(obj)
    top = v[:, 2].max()
    radius = float(np.max(np.linalg.norm(v[:, :2] - c[:2], axis=1))) + 0.01
    pts = np.concatenate([s.surface_points(o) for o in s.object_names() if o != obj])
    over = pts[(pts[:, 2] > top - 0.003) & (pts[:, 2] < top + 0.15)]
    if not (np.linalg.norm(over[:, :2] - c[:2], axis=1) < radius).any():
        return False
    best = None
    for k in range(16):
        d = np.array([math.cos(2 * math.pi * k / 16), math.sin(2 * math.pi * k / 16)])
        for shift in np.arange(0.005, max_shift + 1e-9, 0.005):
            if not (np.linalg.norm(over[:, :2] - (c[:2] + d * shift), axis=1) < radius).any():
                if best is None or shift < best[0]:
                    best = (shift, d)
                break
    if best is None:
        return False
    shift, d = best
    e = s.eef()
    s.note(f"slide {obj} by {shift:.3f} m towards {np.round(d, 2).tolist()} (overhang)")
    yield from move_to(s, hand, np.array([*(e[:2] + d * (shift + 0.005)), e[2] + 0.003]), tol=0.004,
                       timeout=40, vmax=0.3)
    return True


def place(s: Scene, hand: Hand, obj: str, target_xy: Callable[[], np.ndarray], release_bottom_z: float,
          exclude: tuple[str, ...] = ()) -> Program:
    """Carry the held object over target_xy (the object's own position, not the hand's), lower it
    until its bottom is at release_bottom_z or it touches down, open, and back off upwards."""
    def offset() -> np.ndarray:
        return s.eef() - s.pos(obj)

    def bottom_gap() -> float:
        return s.eef()[2] - s.aabb(obj)[0][2]

    gap = bottom_gap()
    off = offset()
    v = s.vertices(obj)
    radius = float(np.max(np.linalg.norm(v[:, :2] - s.pos(obj)[:2], axis=1))) + 0.01
    footprints = [Footprint(bottom=-gap, radius=radius, offset=-off[:2]),
                  Footprint(bottom=HAND_ABOVE_EEF, half=HAND_HALF)]
    goal = np.array([*(target_xy()[:2] + off[:2]), release_bottom_z + gap + 0.03])
    path = clear_path(s, s.eef(), goal, hand.yaw, footprints, exclude=(obj,))

    def holding() -> bool:  # the object still hangs where it was grasped (give or take a swing)
        d = offset() - off
        return abs(d[2]) < 0.03 and np.linalg.norm(d[:2]) < 0.07

    r = yield from guarded(follow(s, hand, path, timeout=200, vmax=0.8), holding)
    # A rim-held object can swing in the grasp on the way: aim the object, not the hand.
    if r is not ABORTED:
        r = yield from guarded(move_to(s, hand, lambda: np.array([*(target_xy()[:2] + offset()[:2]), goal[2]]),
                                       tol=0.008, timeout=40, vmax=0.5), holding)
    if r is not ABORTED:
        r = yield from guarded(descend(s, hand, lambda: target_xy()[:2] + offset()[:2],
                                       release_bottom_z + gap, timeout=60, vmax=0.4), holding)
    if r is ABORTED:
        s.note(f"place {obj}: dropped on the way (offset moved by {np.round(offset() - off, 3).tolist()})")
        yield from actuate_gripper(s, hand, GRIP_OPEN)
        return False
    s.note(f"place {obj}: released at {np.round(s.pos(obj), 3).tolist()}, target "
           f"{np.round(target_xy(), 3).tolist()}")
    yield from actuate_gripper(s, hand, GRIP_OPEN)
    e = s.eef()
    yield from move_to(s, hand, np.array([*e[:2], e[2] + 0.06]), tol=0.015, timeout=25)
    return True


# ----------------------------------------------------------------------------------------------
# goal predicates -> programs
# ----------------------------------------------------------------------------------------------

def site_owner(s: Scene, site: str) -> str | None:
    """The object a region site belongs to (`basket_1_contain_region` -> `basket_1`)."""
    owners = [o for o in s.raw.obj_body_id if site.startswith(o + "_")]
    return max(owners, key=len) if owners else None


def free_spot(s: Scene, site: str, obj: str, owner: str | None, margin: float = 0.015,
              enough: float = 0.01) -> np.ndarray:
    """Where in a region site (its own frame, xy) `obj` fits clear of what already stands there:
    the center when that has `enough` room, else the roomiest point (a second moka pot beside
    the first on the stove)."""
    pos, _, mat = s.site(site)
    half = np.abs(np.asarray(getattr(s.raw.object_sites_dict[site], "size"), dtype=float))
    v = s.vertices(obj)
    radius = float(np.max(np.linalg.norm(v[:, :2] - s.pos(obj)[:2], axis=1)))
    others = [s.surface_points(o) for o in s.object_names() if o not in (obj, owner)]
    others = np.concatenate(others) if others else np.zeros((0, 3))
    others = others[(others[:, 2] > pos[2]) & (others[:, 2] < pos[2] + 0.3)]
    if len(others) == 0:
        return np.zeros(2)

    def room(local: np.ndarray) -> float:
        w = pos + mat @ np.array([local[0], local[1], 0.0])
        return float(np.min(np.linalg.norm(others[:, :2] - w[:2], axis=1))) - radius

    if room(np.zeros(2)) >= enough:
        return np.zeros(2)
    grid = [np.array([x, y]) for x in np.arange(-half[0] + margin, half[0] - margin + 1e-9, 0.01)
            for y in np.arange(-half[1] + margin, half[1] - margin + 1e-9, 0.01)]
    return max(grid, key=lambda p: min(room(p), enough) - 0.1 * np.linalg.norm(p)) if grid else np.zeros(2)


def place_target(s: Scene, target: str, obj: str | None = None,
                 kind: str = "in") -> tuple[Callable[[], np.ndarray], float, tuple[str, ...]]:
    """Where to put `obj` so that On/In(target) holds: the xy to aim at (re-read every step),
    the height to release the object's bottom at (just above the surface under that xy), and the
    objects that stop counting as obstacles. On a region, it goes where it has room."""
    if target in s.raw.obj_body_id:
        owner, xy = target, (lambda: s.pos(target)[:2])
    else:
        owner = site_owner(s, target)
        local = (free_spot(s, target, obj, owner) if kind == "on" and obj is not None
                 and target in s.raw.object_sites_dict else np.zeros(2))

        def xy() -> np.ndarray:
            pos, _, mat = s.site(target)
            return (pos + mat @ np.array([local[0], local[1], 0.0]))[:2]
    if owner is None:
        pos, half, _ = s.site(target)
        return xy, pos[2] - half[2] + 0.01, ()
    pts = s.surface_points(owner)
    near = np.linalg.norm(pts[:, :2] - xy(), axis=1) < 0.03
    surface = pts[near, 2].max() if near.any() else s.aabb(owner)[1][2]
    return xy, surface + 0.01, (owner,)


def push(s: Scene, hand: Hand, obj: str, target_xy: Callable[[], np.ndarray], tol: float = 0.012,
         timeout: int = 250) -> Program:
    """Slide an object over the table to target_xy with the closed fingers, fingertips just above
    the surface, re-aiming behind the object every step."""
    def aim() -> tuple[np.ndarray, np.ndarray, float]:
        c = s.pos(obj)[:2]
        err = target_xy() - c
        u = err / max(np.linalg.norm(err), 1e-6)
        back = -extent(s.vertices(obj), -u)[0] - c @ u  # the object's extent behind its center
        return c, u, back

    lo, hi = s.aabb(obj)
    z = lo[2] + 0.004 + FINGER_BELOW_EEF
    c, u, back = aim()
    hand.yaw = wrap_half_turn(math.atan2(u[1], u[0]), hand.yaw)  # fingers side by side across u
    start = c - u * (back + 0.02)
    s.note(f"push {obj} from {np.round(c, 3).tolist()} to {np.round(target_xy(), 3).tolist()}")
    yield from actuate_gripper(s, hand, GRIP_CLOSE)
    e = s.eef()
    pre_z = max(e[2], hi[2] + 0.05)
    yield from move_to(s, hand, np.array([*e[:2], pre_z]), tol=0.02, timeout=30)
    yield from move_to(s, hand, np.array([*start, pre_z]), tol=0.008, timeout=100, settle=0.002)
    yield from descend(s, hand, lambda: start, z, timeout=50)
    ok = False
    for _ in range(timeout):
        c, u, back = aim()
        if np.linalg.norm(target_xy() - c) < tol:
            ok = True
            break
        yield servo(s, np.array([*(c - u * (back + 0.005) + u * 0.03), z]), hand.orientation(),
                    hand.command(s), vmax=0.5)
    s.note(f"push {obj}: ended at {np.round(s.pos(obj)[:2], 3).tolist()}, ok={ok}")
    e = s.eef()
    yield from move_to(s, hand, np.array([*(e[:2] - u * 0.02), e[2] + 0.05]), tol=0.015, timeout=25)
    return ok


def graspable(s: Scene, obj: str, hand: Hand) -> bool:
    """Whether some top-down grasp fits the object (a plate, flat and wide, does not)."""
    v = s.vertices(obj)
    if np.ptp(v[:, 2]) > 0.03:
        return True
    return any(extent(v, closing_axis(math.pi * k / 12))[1] - extent(v, closing_axis(math.pi * k / 12))[0]
               < GRIPPER_MAX_WIDTH - 0.01 for k in range(12))


def pick_and_place(s: Scene, hand: Hand, obj: str, target: str, kind: str = "in",
                   attempts: int = 2) -> Program:
    """Pick obj and put it on/in target (or push it there, when it is flat and too wide to
    grasp); a drop on the way starts over (up to `attempts`)."""
    if not graspable(s, obj, hand):
        xy, _, _ = place_target(s, target, obj, kind)
        return (yield from push(s, hand, obj, xy))
    for _ in range(attempts):
        xy, release_z, excl = place_target(s, target, obj, kind)
        if not (yield from pick(s, hand, obj, toward=xy())):
            return False
        if (yield from place(s, hand, obj, xy, release_z, exclude=excl)):
            return True
    return False


def turn_knob(s: Scene, hand: Hand, obj: str, on: bool = True, angle: float = 1.0,
              timeout: int = 60) -> Program:
    """TurnOn/TurnOff: close the fingers around the knob's grip and turn the wrist about the
    knob's hinge until LIBERO's check holds."""
    joint, body = s.joint(obj)
    state = s.raw.object_states_dict[obj]
    done = (lambda: state.turn_on()) if on else (lambda: state.turn_off())
    if done():
        return True
    v = s.body_vertices(body)
    top = v[:, 2].max()
    grip = v[v[:, 2] > top - 0.015]
    center = s.data.xpos[body][:2].copy()
    # fingers across the grip's narrow side
    best = min((extent(grip, closing_axis(math.pi * k / 12))[1] - extent(grip, closing_axis(math.pi * k / 12))[0],
                wrap_half_turn(math.pi * k / 12, hand.yaw)) for k in range(12))
    hand.yaw = best[1]
    hand.grip, hand.width = GRIP_OPEN, None
    point = np.array([*center, top - 0.012])
    s.note(f"knob {obj}: grip {np.round(point, 3).tolist()} yaw {hand.yaw:.2f}, {joint}="
           f"{s.sim.data.get_joint_qpos(joint):.2f}")
    e = s.eef()
    pre = np.array([*center, max(top + 0.06, e[2] if np.linalg.norm(e[:2] - center) < 0.05 else top + 0.06)])
    yield from move_to(s, hand, np.array([*e[:2], max(e[2], pre[2])]), tol=0.02, timeout=30)
    yield from move_to(s, hand, pre, tol=0.006, timeout=100, settle=0.002)
    yield from descend(s, hand, lambda: point, point[2], timeout=50)
    yield from actuate_gripper(s, hand, GRIP_CLOSE)
    # the hinge's axis decides which way the wrist turns
    axis = s.data.xmat[body].reshape(3, 3) @ s.model.jnt_axis[s.model.joint(joint).id]
    sign = (1.0 if on else -1.0) * (1.0 if axis[2] > 0 else -1.0)
    yaw0, hold = hand.yaw, s.eef()
    ok = False
    for t in range(timeout):
        if done():
            ok = True
            break
        hand.yaw = yaw0 + sign * min(angle, 0.08 * (t + 1))
        yield servo(s, hold, hand.orientation(), hand.command(s), vmax=0.3)
    s.note(f"knob {obj}: {joint}={s.sim.data.get_joint_qpos(joint):.2f}, done={ok}")
    yield from actuate_gripper(s, hand, GRIP_OPEN)
    e = s.eef()
    yield from move_to(s, hand, np.array([*e[:2], e[2] + 0.05]), tol=0.015, timeout=20)
    return ok or done()


def operate_drawer(s: Scene, hand: Hand, region: str, opening: bool = True,
                   timeout: int = 120) -> Program:
    """Open (or close) a sliding drawer by its handle: the gripper horizontal, pointing into the
    drawer with the fingers closing vertically on the handle's bar, pulls (or, closed, pushes)
    along the slide until LIBERO's Open/Close check holds."""
    state = s.raw.object_states_dict[region]
    check = state.is_open if opening else state.is_close
    if check():
        return True
    joint, body = s.joint(region)
    jid = s.model.joint(joint).id
    art = s.raw.get_object(state.parent_name).object_properties["articulation"]
    q_open, q_close = np.mean(art["default_open_ranges"]), np.mean(art["default_close_ranges"])
    axis = s.data.xmat[body].reshape(3, 3) @ s.model.jnt_axis[jid]
    front = np.sign(q_open - q_close) * np.array([axis[0], axis[1], 0.0])
    front /= np.linalg.norm(front)
    # the handle: the drawer's geom farthest out front
    geoms = [g for g in range(s.model.ngeom) if s.model.geom_bodyid[g] == body
             and (s.model.geom_contype[g] or s.model.geom_conaffinity[g])]
    handle = max(geoms, key=lambda g: s.data.geom_xpos[g] @ front)
    grip_at = s.data.geom_xpos[handle].copy()
    z_e = -front
    rots = []
    for up in (1.0, -1.0):
        # opening: fingers close vertically on the bar; closing: the closed fingers push, the
        # hand lying flat along the cabinet's face (clear of the table below a bottom drawer)
        y_e = np.array([0.0, 0.0, up]) if opening else up * np.cross([0.0, 0.0, 1.0], z_e)
        rots.append(np.column_stack([np.cross(y_e, z_e), y_e, z_e]))
    hand.rot = min(rots, key=lambda r: np.linalg.norm(rot_error(r, s.eef_rot())))
    q0 = s.sim.data.get_joint_qpos(joint)
    travel = abs((q_open if opening else q_close) - q0) + 0.02
    s.note(f"drawer {region}: {'open' if opening else 'close'} {joint}={q0:.3f}, handle at "
           f"{np.round(grip_at, 3).tolist()}, front {np.round(front, 2).tolist()}")
    pre = grip_at + front * 0.10
    e = s.eef()
    yield from move_to(s, hand, np.array([*pre[:2], max(e[2], pre[2] + 0.05)]), tol=0.02, timeout=80)
    if opening:
        hand.grip, hand.width = GRIP_OPEN, None
    else:
        yield from actuate_gripper(s, hand, GRIP_CLOSE)
    yield from move_to(s, hand, pre, tol=0.008, timeout=60, settle=0.002)
    # fingers around the bar (opening), or the fingertips on it (closing)
    reach_in = grip_at if opening else grip_at + front * 0.012
    yield from move_to(s, hand, reach_in, tol=0.006, timeout=60, vmax=0.3)
    if opening:
        yield from actuate_gripper(s, hand, GRIP_CLOSE)
    start = s.eef()
    direction = front if opening else -front
    ok = False
    for t in range(timeout):
        if check():
            ok = True
            break
        goal = start + direction * min(travel, 0.006 * (t + 1) + 0.01)
        yield servo(s, goal, hand.orientation(), hand.command(s), vmax=0.5)
    s.note(f"drawer {region}: {joint}={s.sim.data.get_joint_qpos(joint):.3f}, ok={ok}")
    if opening:
        yield from actuate_gripper(s, hand, GRIP_OPEN)
    e = s.eef()
    yield from move_to(s, hand, e + front * 0.06, tol=0.015, timeout=25)
    hand.rot = None
    e = s.eef()
    yield from move_to(s, hand, e + np.array([0.0, 0.0, 0.08]), tol=0.02, timeout=40)
    return ok or check()


def articulated_region(s: Scene, name: str) -> bool:
    site = s.raw.object_sites_dict.get(name)
    return site is not None and bool(getattr(site, "joints", None))


def plan_from_goal(s: Scene, goal: list[tuple]) -> list[tuple]:
    """The goal predicates as an ordered list of steps: a closed drawer something must go into
    is opened first, and closing comes after everything put inside."""
    steps, closing = [], []
    for pred in goal:
        kind, args = pred[0].lower(), pred[1:]
        if kind == "close":
            closing.append(("close", args[0]))
            continue
        if kind == "in" and articulated_region(s, args[1]) and not s.raw.object_states_dict[args[1]].is_open():
            steps.append(("open", args[1]))
        steps.append((kind, *args))
    return steps + closing


def program_from_goal(s: Scene, goal: list[tuple]) -> Program:
    hand = Hand(yaw=yaw_of(s.eef_rot()))
    hand.yaw = wrap_half_turn(hand.yaw, 0.0)
    for pred in plan_from_goal(s, goal):
        kind, args = pred[0].lower(), pred[1:]
        if kind in ("on", "in"):
            ok = yield from pick_and_place(s, hand, args[0], args[1], kind)
        elif kind in ("turnon", "turnoff"):
            ok = yield from turn_knob(s, hand, args[0], on=kind == "turnon")
        elif kind in ("open", "close") and articulated_region(s, args[0]):
            ok = yield from operate_drawer(s, hand, args[0], opening=kind == "open")
        else:
            raise NotImplementedError(f"no expert primitive for predicate {pred}")
        if not ok:
            return False
    return True


# ----------------------------------------------------------------------------------------------
# expert + episode runner
# ----------------------------------------------------------------------------------------------

TASK_OVERRIDES: dict[str, Callable[[Scene], Program]] = {}


class Expert:
    """A scripted expert for one task: `reset(env)` at the start of each episode, then `act(env)`
    once per step. `done` turns True when its program has finished (or given up)."""

    def __init__(self, task_name: str, program: Callable[[Scene], Program]):
        self.task_name = task_name
        self._program = program
        self._gen: Iterator[Action] | None = None
        self.scene: Scene | None = None
        self.done = False
        self.outcome: Any = None
        self._last: Action | None = None

    def reset(self, env) -> None:
        self.scene = Scene(env)
        self._gen = self._program(self.scene)
        self.done = False
        self.outcome = None
        self._last = np.zeros(7)

    def act(self, obs_or_env=None) -> Action:
        if self._gen is None:
            raise RuntimeError("Expert.act before Expert.reset(env)")
        a = None
        if not self.done:
            try:
                a = np.asarray(next(self._gen), dtype=np.float64)
            except StopIteration as stop:
                self.done = True
                self.outcome = stop.value
        if a is None:
            s = self.scene
            a = servo(s, s.eef(), yaw_of(s.eef_rot()), GRIP_OPEN, vmax=0.2)
        # Rate-limit the arm part: smooth demos, and no jerk to shake a rim-held object loose.
        if self._last is not None:
            a[:6] = self._last[:6] + np.clip(a[:6] - self._last[:6], -MAX_ACTION_STEP, MAX_ACTION_STEP)
        self._last = a
        return a


def expert_for(env) -> Expert:
    """The expert for the env's task: a per-task override, else composed from its goal predicates."""
    name = env.spec.name
    if name in TASK_OVERRIDES:
        return Expert(name, TASK_OVERRIDES[name])
    goal = [tuple(p) for p in env.goal_predicates]
    return Expert(name, lambda s: program_from_goal(s, goal))


def run_expert_episode(env, init_state, eaug=None, seed=None, record=True, max_steps=None,
                       stop_on_success=False):
    """One expert episode from an initial state (index or flattened state), optionally E_aug-
    perturbed. Returns (observations, actions, success, info): observations[t] is what the expert
    saw before actions[t]; success is LIBERO's check, ever true within the horizon."""
    kwargs = {}
    if eaug is not None:
        kwargs["eaug"] = eaug
    if seed is not None:
        kwargs["seed"] = seed
    obs = env.reset(init_state=init_state, **kwargs)
    expert = expert_for(env)
    expert.reset(env)
    horizon = max_steps or env.spec.horizon
    observations, actions = [], []
    success, step_info = False, {}
    steps = 0
    settle = 0
    for steps in range(1, horizon + 1):
        a = expert.act(env)
        if expert.done:
            # what was just released may still be settling into place: watch a little longer
            settle += 1
            if settle > SETTLE_AFTER_DONE:
                steps -= 1
                break
        if record:
            observations.append(obs)
            actions.append(a)
        obs, done, step_info = env.step(a)
        success = success or bool(step_info.get("success", False))
        if done or (stop_on_success and success):
            break
    info = {"steps": steps, "expert_outcome": expert.outcome, "expert_finished": expert.done,
            "expert_events": list(expert.scene.events),
            "task": env.spec.name, **{k: v for k, v in step_info.items() if k != "success"}}
    return observations, np.asarray(actions, dtype=np.float64).reshape(-1, 7), success, info
