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
CLEARANCE = 0.03   # m kept between a carried object and anything it passes over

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
        raw = env.raw
        self.raw = getattr(raw, "env", raw) if not hasattr(raw, "obj_body_id") else raw
        self.sim = self.raw.sim
        self.model = self.sim.model._model
        self.data = self.sim.data._data
        self._geoms: dict[str, list[tuple[int, np.ndarray]]] = {}

    # robot ------------------------------------------------------------------------------------
    def eef(self) -> np.ndarray:
        return np.asarray(self.env.eef_pos(), dtype=float)

    def eef_rot(self) -> np.ndarray:
        x, y, z, w = self.env.eef_quat()
        r = np.empty(9)
        mujoco.mju_quat2Mat(r, np.array([w, x, y, z], dtype=float))
        return r.reshape(3, 3)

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

    def rot(self, name: str) -> np.ndarray:
        return self.data.xmat[self.body_id(name)].reshape(3, 3).copy()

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

    def vertices(self, name: str) -> np.ndarray:
        """World-frame vertices (mesh vertices, primitive corners) of the object's collision geoms."""
        parts = [v @ self.data.geom_xmat[g].reshape(3, 3).T + self.data.geom_xpos[g]
                 for g, v in self._collision_geoms(name)]
        return np.concatenate(parts) if parts else self.pos(name)[None]

    def aabb(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        v = self.vertices(name)
        return v.min(0), v.max(0)

    def site(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A region site's world position, half-size (world axes) and rotation."""
        sid = self.model.site(name).id
        pos = self.data.site_xpos[sid].copy()
        mat = self.data.site_xmat[sid].reshape(3, 3).copy()
        obj = self.raw.object_sites_dict.get(name)
        size = np.asarray(getattr(obj, "size", None) if obj is not None else None or self.model.site_size[sid])
        return pos, np.abs(mat @ np.asarray(size, dtype=float)), mat

    def joint_qpos(self, name: str) -> float:
        """The first joint of an articulated object (drawer slide, door hinge, knob)."""
        obj = self.raw.get_object(name) if name in self.raw.objects_dict or name in self.raw.fixtures_dict else None
        joints = obj.joints if obj is not None else self.raw.object_sites_dict[name].joints
        return float(self.sim.data.get_joint_qpos(joints[0]))

    def object_names(self) -> list[str]:
        return list(self.raw.obj_body_id)


def _is_descendant(m, body: int, root: int) -> bool:
    while body != root and body != 0:
        body = m.body_parentid[body]
    return body == root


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

def servo(s: Scene, target: np.ndarray, yaw: float, grip: float, vmax: float = 1.0,
          gain: float = 1.0) -> Action:
    """P-control towards (target position, downward gripper at `yaw`), speed-limited to vmax."""
    d = (np.asarray(target, dtype=float) - s.eef()) / POS_SCALE * gain
    n = np.linalg.norm(d)
    if n > vmax:
        d *= vmax / n
    r = np.clip(rot_error(rotz(yaw) @ R_DOWN, s.eef_rot()) / ROT_SCALE * 1.5, -1.0, 1.0)
    return np.concatenate([d, r, [grip]])


# ----------------------------------------------------------------------------------------------
# primitives
# ----------------------------------------------------------------------------------------------

@dataclass
class Hand:
    """What the gripper is doing between primitives: its yaw and gripper command."""
    yaw: float = 0.0
    grip: float = GRIP_OPEN


def move_to(s: Scene, hand: Hand, target: Callable[[], np.ndarray] | np.ndarray, tol: float = 0.008,
            timeout: int = 80, vmax: float = 1.0, rot_tol: float = 0.08) -> Program:
    """Go to a position (fixed, or re-read every step) keeping the hand's yaw and grip."""
    for _ in range(timeout):
        tgt = target() if callable(target) else target
        err = np.linalg.norm(tgt - s.eef())
        rerr = np.linalg.norm(rot_error(rotz(hand.yaw) @ R_DOWN, s.eef_rot()))
        if err < tol and rerr < rot_tol:
            return True
        yield servo(s, tgt, hand.yaw, hand.grip, vmax)
    return False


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
        yield servo(s, np.array([*xy()[:2], z]), hand.yaw, hand.grip, vmax)
    return "timeout"


def actuate_gripper(s: Scene, hand: Hand, grip: float, hold: np.ndarray | None = None,
                    min_steps: int = 4, timeout: int = 25) -> Program:
    """Close or open the gripper in place; done once the fingers stop moving (stall detector)."""
    hand.grip = grip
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
        yield servo(s, hold, hand.yaw, grip, vmax=0.3)
    return s.finger_width()


def hold_still(s: Scene, hand: Hand, steps: int) -> Program:
    hold = s.eef()
    for _ in range(steps):
        yield servo(s, hold, hand.yaw, hand.grip, vmax=0.3)


# ----------------------------------------------------------------------------------------------
# grasp planning
# ----------------------------------------------------------------------------------------------

@dataclass
class Grasp:
    point: np.ndarray     # eef position at the grasp (world)
    yaw: float            # gripper yaw
    approach_z: float     # eef height to come down from


# The open gripper seen from above, in its own frame (a: the fingers' closing axis, b: across it):
# half-extents of the fingers and of the hand, and where they start above the eef site.
FINGERS_HALF = (0.066, 0.013)
HAND_HALF = (0.105, 0.036)
HAND_ABOVE_EEF = 0.03


def closing_axis(yaw: float) -> np.ndarray:
    """World xy direction the fingers close along when the downward gripper has this yaw."""
    return np.array([math.sin(yaw), -math.cos(yaw)])


def extent(v: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    p = v[:, :2] @ u
    return float(p.min()), float(p.max())


def grasp_clearance(point: np.ndarray, yaw: float, obstacles: list[np.ndarray]) -> float:
    """Smallest horizontal gap between the gripper coming straight down onto `point` (fingers and
    hand as boxes, each from its lower edge up) and any obstacle vertex it could hit."""
    a = closing_axis(yaw)
    b = np.array([-a[1], a[0]])
    best = np.inf
    for v in obstacles:
        rel = v[:, :2] - point[:2]
        pa, pb = np.abs(rel @ a), np.abs(rel @ b)
        for (ha, hb), z0 in ((FINGERS_HALF, -FINGER_BELOW_EEF), (HAND_HALF, HAND_ABOVE_EEF)):
            m = v[:, 2] > point[2] + z0
            if m.any():
                d = np.hypot(np.maximum(pa[m] - ha, 0.0), np.maximum(pb[m] - hb, 0.0))
                best = min(best, float(d.min()))
    return best


def grasp_candidates(s: Scene, obj: str, hand: Hand, height_frac: float = 0.6,
                     top_margin: float = 0.025, rim_depth: float = 0.025,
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
    c = (lo[:2] + hi[:2]) / 2
    for k in range(12):
        ang = math.pi + 2 * math.pi * k / 12
        u = np.array([math.cos(ang), math.sin(ang)])
        radius = extent(v, u)[1] - c @ u
        xy = c + u * (radius - rim_inset)
        yaw = wrap_half_turn(ang + math.pi / 2, hand.yaw)
        z = max(hi[2] - rim_depth, lo[2] + FINGER_BELOW_EEF + 0.002)
        # prefer the side facing the robot (-x): shorter reach, the arm stays clear of the object
        pen = 0.01 * abs(yaw - hand.yaw) + 0.005 * (1 - math.cos(ang - math.pi))
        out.append((Grasp(np.array([*xy, z]), yaw, hi[2] + 0.06), pen))
    return out


def grasp_for(s: Scene, obj: str, hand: Hand, enough_room: float = 0.025) -> Grasp:
    """The candidate grasp with the best room around the gripper (capped: beyond `enough_room`
    the penalties decide)."""
    obstacles = [s.vertices(o) for o in s.object_names() if o != obj]
    best, best_score = None, -np.inf
    for g, pen in grasp_candidates(s, obj, hand):
        score = min(grasp_clearance(g.point, g.yaw, obstacles), enough_room) - pen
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


# ----------------------------------------------------------------------------------------------
# skills
# ----------------------------------------------------------------------------------------------

def pick(s: Scene, hand: Hand, obj: str, grasp: Grasp | None = None, retries: int = 1) -> Program:
    """Approach above the object, descend, grasp, lift; True when the object came up with the hand."""
    for _ in range(retries + 1):
        g = grasp or grasp_for(s, obj, hand)
        hand.yaw = g.yaw
        e = s.eef()
        lo, hi = s.aabb(obj)
        # come in above everything between here and the object (the hand is ~10 cm tall)
        over = obstacle_top(s, e[:2], g.point[:2], 0.06, exclude=(obj,))
        pre_z = max(g.approach_z, over + CLEARANCE + FINGER_BELOW_EEF)
        if e[2] < pre_z - 0.02:
            yield from move_to(s, hand, np.array([*e[:2], pre_z]), tol=0.02, timeout=40)
        hand.grip = GRIP_OPEN
        yield from move_to(s, hand, np.array([*g.point[:2], pre_z]), tol=0.01, timeout=100)
        yield from descend(s, hand, lambda: g.point, g.point[2], timeout=60)
        width = yield from actuate_gripper(s, hand, GRIP_CLOSE)
        z0_obj, z0_eef = s.pos(obj)[2], s.eef()[2]
        lift_z = z0_eef + 0.06
        yield from move_to(s, hand, np.array([*s.eef()[:2], lift_z]), tol=0.01, timeout=30, vmax=0.6)
        held = (s.pos(obj)[2] - z0_obj) > 0.5 * (s.eef()[2] - z0_eef) and s.finger_width() > 0.002
        if held:
            return True
        yield from actuate_gripper(s, hand, GRIP_OPEN)
        grasp = None
    return False


def place(s: Scene, hand: Hand, obj: str, target_xy: Callable[[], np.ndarray], release_bottom_z: float,
          exclude: tuple[str, ...] = ()) -> Program:
    """Carry the held object over target_xy (the object's own position, not the hand's), lower it
    until its bottom is at release_bottom_z or it touches down, open, and back off upwards."""
    def offset() -> np.ndarray:
        return s.eef() - s.pos(obj)

    def bottom_gap() -> float:
        return s.eef()[2] - s.aabb(obj)[0][2]

    gap = bottom_gap()
    lo, hi = s.aabb(obj)
    radius = max(hi[:2] - lo[:2]) / 2 + 0.02
    over = obstacle_top(s, s.pos(obj)[:2], target_xy()[:2], radius, exclude=(obj,))
    carry_z = max(s.eef()[2], over + CLEARANCE + gap, release_bottom_z + gap + 0.03)
    yield from move_to(s, hand, np.array([*s.eef()[:2], carry_z]), tol=0.015, timeout=40)
    off = offset()
    yield from move_to(s, hand, lambda: np.array([*(target_xy()[:2] + off[:2]), carry_z]),
                       tol=0.01, timeout=120)
    yield from descend(s, hand, lambda: target_xy()[:2] + off[:2], release_bottom_z + gap,
                       timeout=60, vmax=0.4)
    yield from actuate_gripper(s, hand, GRIP_OPEN)
    e = s.eef()
    yield from move_to(s, hand, np.array([*e[:2], e[2] + 0.06]), tol=0.015, timeout=25)
    return True


# ----------------------------------------------------------------------------------------------
# goal predicates -> programs
# ----------------------------------------------------------------------------------------------

def place_target(s: Scene, target: str) -> tuple[Callable[[], np.ndarray], float, tuple[str, ...]]:
    """Where to put an object so that On/In(target) holds: the xy to aim at (re-read every step),
    the height to release the object's bottom at, and the objects that stop counting as obstacles."""
    if target in s.raw.obj_body_id:
        lo, hi = s.aabb(target)
        return (lambda: s.pos(target)[:2]), hi[2] + 0.005, (target,)
    pos, half, _ = s.site(target)
    parent = target.rsplit("_", 2)[0] if target.endswith("_region") else target
    parent = next((o for o in s.object_names() if target.startswith(o + "_")), parent)
    excl = (parent,) if parent in s.raw.obj_body_id else ()
    bottom = pos[2] - half[2]
    if excl:
        bottom = max(bottom, s.aabb(parent)[0][2]) + 0.02
    return (lambda: s.site(target)[0][:2]), bottom + 0.01, excl


def pick_and_place(s: Scene, hand: Hand, obj: str, target: str) -> Program:
    ok = yield from pick(s, hand, obj)
    if not ok:
        return False
    xy, release_z, excl = place_target(s, target)
    yield from place(s, hand, obj, xy, release_z, exclude=excl)
    return True


def program_from_goal(s: Scene, goal: list[tuple]) -> Program:
    hand = Hand(yaw=yaw_of(s.eef_rot()))
    hand.yaw = wrap_half_turn(hand.yaw, 0.0)
    for pred in goal:
        kind, args = pred[0].lower(), pred[1:]
        if kind in ("on", "in"):
            ok = yield from pick_and_place(s, hand, args[0], args[1])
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

    def reset(self, env) -> None:
        self.scene = Scene(env)
        self._gen = self._program(self.scene)
        self.done = False
        self.outcome = None

    def act(self, obs_or_env=None) -> Action:
        if self._gen is None:
            raise RuntimeError("Expert.act before Expert.reset(env)")
        if not self.done:
            try:
                return np.asarray(next(self._gen), dtype=np.float64)
            except StopIteration as stop:
                self.done = True
                self.outcome = stop.value
        s = self.scene
        return np.array([0, 0, 0, 0, 0, 0, GRIP_OPEN], dtype=np.float64) if s is None else \
            servo(s, s.eef(), yaw_of(s.eef_rot()), GRIP_OPEN, vmax=0.2)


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
    for steps in range(1, horizon + 1):
        a = expert.act(env)
        if expert.done:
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
            "task": env.spec.name, **{k: v for k, v in step_info.items() if k != "success"}}
    return observations, np.asarray(actions, dtype=np.float64).reshape(-1, 7), success, info
