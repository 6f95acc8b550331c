"""Skills: programs over one object, composed from the primitives: pick (sliding the object out
from under an overhang first), place, push, turn a knob, open or close a drawer.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from envs.experts.clearance import Footprint, clear_path, obstacle_top
from envs.experts.grasping import HAND_ABOVE_EEF, HAND_HALF, Grasp, closing_axis, extent, grasp_for
from envs.experts.motion import ABORTED, Hand, actuate_gripper, descend, follow, guarded, move_to, servo
from envs.experts.scene import (
    CLEARANCE,
    FINGER_BELOW_EEF,
    GRIP_CLOSE,
    GRIP_OPEN,
    Program,
    Scene,
    rot_error,
    wrap_half_turn,
)

# ----------------------------------------------------------------------------------------------
# skills
# ----------------------------------------------------------------------------------------------


def pick(
    s: Scene, hand: Hand, obj: str, toward: np.ndarray | None = None, grasp: Grasp | None = None, retries: int = 1
) -> Program:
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
        s.note(
            f"pick {obj}: grasp {np.round(g.point, 3).tolist()} yaw {g.yaw:.2f}, object at "
            f"{np.round(s.pos(obj), 3).tolist()}"
        )
        r = yield from descend(s, hand, lambda: g.point, g.point[2], timeout=60)  # noqa: B023 (runs in this pass)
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
    yield from move_to(
        s, hand, np.array([*(e[:2] + d * (shift + 0.005)), e[2] + 0.003]), tol=0.004, timeout=40, vmax=0.3
    )
    return True


def place(
    s: Scene,
    hand: Hand,
    obj: str,
    target_xy: Callable[[], np.ndarray],
    release_bottom_z: float,
    exclude: tuple[str, ...] = (),
) -> Program:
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
    footprints = [
        Footprint(bottom=-gap, radius=radius, offset=-off[:2]),
        Footprint(bottom=HAND_ABOVE_EEF, half=HAND_HALF),
    ]
    goal = np.array([*(target_xy()[:2] + off[:2]), release_bottom_z + gap + 0.03])
    path = clear_path(s, s.eef(), goal, hand.yaw, footprints, exclude=(obj,))

    def holding() -> bool:  # the object still hangs where it was grasped (give or take a swing)
        d = offset() - off
        return abs(d[2]) < 0.03 and np.linalg.norm(d[:2]) < 0.07

    r = yield from guarded(follow(s, hand, path, timeout=200, vmax=0.8), holding)
    # A rim-held object can swing in the grasp on the way: aim the object, not the hand.
    if r is not ABORTED:
        r = yield from guarded(
            move_to(
                s, hand, lambda: np.array([*(target_xy()[:2] + offset()[:2]), goal[2]]), tol=0.008, timeout=40, vmax=0.5
            ),
            holding,
        )
    if r is not ABORTED:
        r = yield from guarded(
            descend(s, hand, lambda: target_xy()[:2] + offset()[:2], release_bottom_z + gap, timeout=60, vmax=0.4),
            holding,
        )
    if r is ABORTED:
        s.note(f"place {obj}: dropped on the way (offset moved by {np.round(offset() - off, 3).tolist()})")
        yield from actuate_gripper(s, hand, GRIP_OPEN)
        return False
    s.note(f"place {obj}: released at {np.round(s.pos(obj), 3).tolist()}, target {np.round(target_xy(), 3).tolist()}")
    yield from actuate_gripper(s, hand, GRIP_OPEN)
    e = s.eef()
    yield from move_to(s, hand, np.array([*e[:2], e[2] + 0.06]), tol=0.015, timeout=25)
    return True


def push(
    s: Scene, hand: Hand, obj: str, target_xy: Callable[[], np.ndarray], tol: float = 0.012, timeout: int = 250
) -> Program:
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
        yield servo(
            s, np.array([*(c - u * (back + 0.005) + u * 0.03), z]), hand.orientation(), hand.command(s), vmax=0.5
        )
    s.note(f"push {obj}: ended at {np.round(s.pos(obj)[:2], 3).tolist()}, ok={ok}")
    e = s.eef()
    yield from move_to(s, hand, np.array([*(e[:2] - u * 0.02), e[2] + 0.05]), tol=0.015, timeout=25)
    return ok


def turn_knob(s: Scene, hand: Hand, obj: str, on: bool = True, angle: float = 1.0, timeout: int = 60) -> Program:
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
    best = min(
        (
            extent(grip, closing_axis(math.pi * k / 12))[1] - extent(grip, closing_axis(math.pi * k / 12))[0],
            wrap_half_turn(math.pi * k / 12, hand.yaw),
        )
        for k in range(12)
    )
    hand.yaw = best[1]
    hand.grip, hand.width = GRIP_OPEN, None
    point = np.array([*center, top - 0.012])
    s.note(
        f"knob {obj}: grip {np.round(point, 3).tolist()} yaw {hand.yaw:.2f}, {joint}="
        f"{s.sim.data.get_joint_qpos(joint):.2f}"
    )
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


def operate_drawer(s: Scene, hand: Hand, region: str, opening: bool = True, timeout: int = 120) -> Program:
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
    geoms = [
        g
        for g in range(s.model.ngeom)
        if s.model.geom_bodyid[g] == body and (s.model.geom_contype[g] or s.model.geom_conaffinity[g])
    ]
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
    s.note(
        f"drawer {region}: {'open' if opening else 'close'} {joint}={q0:.3f}, handle at "
        f"{np.round(grip_at, 3).tolist()}, front {np.round(front, 2).tolist()}"
    )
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
