"""Clearance while moving and carrying: the highest obstacle along a segment, the `Footprint` of
what moves with the hand, and a path to above a goal that keeps every footprint CLEARANCE above
the other objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from envs.experts.grasping import closing_axis
from envs.experts.scene import CLEARANCE, Scene

# ----------------------------------------------------------------------------------------------
# clearance
# ----------------------------------------------------------------------------------------------


def obstacle_top(s: Scene, a_xy: np.ndarray, b_xy: np.ndarray, radius: float, exclude: tuple[str, ...] = ()) -> float:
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


def required_z(points: np.ndarray, obstacles: np.ndarray, yaw: float, footprints: list[Footprint]) -> np.ndarray:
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


def clear_path(
    s: Scene,
    start: np.ndarray,
    goal: np.ndarray,
    yaw: float,
    footprints: list[Footprint],
    exclude: tuple[str, ...],
    spacing: float = 0.01,
    window: int = 2,
) -> np.ndarray:
    """Waypoints (K, 3) from `start` to above `goal` (xy; its z is the lowest height allowed at
    the end), straight in xy, each as low as the footprints' clearance over other objects allows."""
    obstacles = [s.surface_points(o) for o in s.object_names() if o not in exclude]
    obstacles = np.concatenate(obstacles) if obstacles else np.zeros((0, 3))
    n = max(2, int(np.linalg.norm(goal[:2] - start[:2]) / spacing) + 1)
    xy = start[:2] + (goal[:2] - start[:2]) * np.linspace(0.0, 1.0, n)[:, None]
    z = required_z(xy, obstacles, yaw, footprints)
    z = np.array([z[max(0, i - window) : i + window + 1].max() for i in range(n)])
    z = np.maximum(z, goal[2])
    z[0] = max(z[0], start[2])
    pts = np.column_stack([xy, z])
    return np.vstack([start[None], pts])
