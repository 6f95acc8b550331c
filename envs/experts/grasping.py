"""Grasp planning: the open gripper's footprint, candidate top-down grasps of an object (through
its body, by a narrow part, by a handle, or pinching a rim) and the one with the best room
around the gripper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from envs.experts.motion import Hand
from envs.experts.scene import FINGER_BELOW_EEF, GRIPPER_MAX_WIDTH, Scene, wrap_half_turn

# ----------------------------------------------------------------------------------------------
# grasp planning
# ----------------------------------------------------------------------------------------------


@dataclass
class Grasp:
    point: np.ndarray  # eef position at the grasp (world)
    yaw: float  # gripper yaw
    approach_z: float  # eef height to come down from
    width: float | None = None  # finger opening to come down with (None: fully open)


# The open gripper seen from above, in its own frame (a: the fingers' closing axis, b: across it):
# half-extents of the fingers and of the hand, and where they start above the eef site.
FINGERS_HALF = (0.066, 0.013)
FINGER_THICKNESS = 0.028  # from a finger pad's face to the finger's outer side
FINGER_HEIGHT = 0.045  # fingers reach this far above the eef site
RIM_PRESHAPE = 0.03  # finger opening for rim grasps: the wall plus room for error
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


def grasp_clearance(point: np.ndarray, yaw: float, obstacles: list[np.ndarray], width: float | None = None) -> float:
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


def grasp_candidates(
    s: Scene,
    obj: str,
    hand: Hand,
    toward: np.ndarray | None = None,
    height_frac: float = 0.6,
    top_margin: float = 0.025,
    rim_depths: tuple[float, ...] = (0.022, 0.016, 0.011),
    rim_inset: float = 0.012,
) -> list[tuple[Grasp, float]]:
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
            out.append(
                (
                    Grasp(np.array([*(c + u * radius), z]), yaw, hi[2] + 0.06, width=RIM_PRESHAPE),
                    pen + 1.0 * (rim_depths[0] - depth),
                )
            )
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


def grasp_for(s: Scene, obj: str, hand: Hand, toward: np.ndarray | None = None, enough_room: float = 0.025) -> Grasp:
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


def graspable(s: Scene, obj: str, hand: Hand) -> bool:
    """Whether some top-down grasp fits the object (a plate, flat and wide, does not)."""
    v = s.vertices(obj)
    if np.ptp(v[:, 2]) > 0.03:
        return True
    return any(
        extent(v, closing_axis(math.pi * k / 12))[1] - extent(v, closing_axis(math.pi * k / 12))[0]
        < GRIPPER_MAX_WIDTH - 0.01
        for k in range(12)
    )
