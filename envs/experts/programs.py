"""Goal predicates -> programs: where an On/In target puts an object, pick-and-place (or a push,
for what cannot be grasped), and the ordered plan and program for a task's BDDL goal.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from envs.experts.grasping import graspable
from envs.experts.motion import Hand
from envs.experts.scene import Program, Scene, wrap_half_turn, yaw_of
from envs.experts.skills import operate_drawer, pick, place, push, turn_knob

# ----------------------------------------------------------------------------------------------
# goal predicates -> programs
# ----------------------------------------------------------------------------------------------


def site_owner(s: Scene, site: str) -> str | None:
    """The object a region site belongs to (`basket_1_contain_region` -> `basket_1`)."""
    owners = [o for o in s.raw.obj_body_id if site.startswith(o + "_")]
    return max(owners, key=len) if owners else None


def free_spot(
    s: Scene, site: str, obj: str, owner: str | None, margin: float = 0.015, enough: float = 0.01
) -> np.ndarray:
    """Where in a region site (its own frame, xy) `obj` fits clear of what already stands there:
    the center when that has `enough` room, else the roomiest point (a second moka pot beside
    the first on the stove)."""
    pos, _, mat = s.site(site)
    half = np.abs(np.asarray(s.raw.object_sites_dict[site].size, dtype=float))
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
    grid = [
        np.array([x, y])
        for x in np.arange(-half[0] + margin, half[0] - margin + 1e-9, 0.01)
        for y in np.arange(-half[1] + margin, half[1] - margin + 1e-9, 0.01)
    ]
    return max(grid, key=lambda p: min(room(p), enough) - 0.1 * np.linalg.norm(p)) if grid else np.zeros(2)


def place_target(
    s: Scene, target: str, obj: str | None = None, kind: str = "in"
) -> tuple[Callable[[], np.ndarray], float, tuple[str, ...]]:
    """Where to put `obj` so that On/In(target) holds: the xy to aim at (re-read every step),
    the height to release the object's bottom at (just above the surface under that xy), and the
    objects that stop counting as obstacles. On a region, it goes where it has room."""
    if target in s.raw.obj_body_id:
        owner, xy = target, (lambda: s.pos(target)[:2])
    else:
        owner = site_owner(s, target)
        local = (
            free_spot(s, target, obj, owner)
            if kind == "on" and obj is not None and target in s.raw.object_sites_dict
            else np.zeros(2)
        )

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


def pick_and_place(s: Scene, hand: Hand, obj: str, target: str, kind: str = "in", attempts: int = 2) -> Program:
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
