"""Motion primitives: `servo` (one action towards a pose), the `Hand` state carried from one
primitive to the next, and the primitives that move (to a point, down with a stall detector,
along a path), actuate the gripper, or run another primitive under a guard.

Primitives are generators: they `yield` one action per env step and `return` an outcome, so a
program reads top to bottom (`ok = yield from pick(s, obj)`) and each phase carries its own timeout:
a failing episode ends instead of spinning to the horizon.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from envs.experts.scene import (
    GRIP_OPEN,
    GRIPPER_COMMAND_STEP,
    GRIPPER_FULL_OPENING,
    GRIPPER_MAX_WIDTH,
    POS_SCALE,
    R_DOWN,
    ROT_SCALE,
    Action,
    Program,
    Scene,
    rot_error,
    rotz,
)

# ----------------------------------------------------------------------------------------------
# servo: one action towards a pose
# ----------------------------------------------------------------------------------------------


def servo(
    s: Scene, target: np.ndarray, orientation: float | np.ndarray, grip: float, vmax: float = 1.0, gain: float = 1.0
) -> Action:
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


def move_to(
    s: Scene,
    hand: Hand,
    target: Callable[[], np.ndarray] | np.ndarray,
    tol: float = 0.008,
    timeout: int = 80,
    vmax: float = 1.0,
    rot_tol: float = 0.08,
    settle: float | None = None,
) -> Program:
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


def descend(
    s: Scene,
    hand: Hand,
    xy: Callable[[], np.ndarray],
    z: float,
    timeout: int = 60,
    vmax: float = 0.5,
    stall_steps: int = 4,
    stall_dz: float = 0.0015,
) -> Program:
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


def actuate_gripper(
    s: Scene, hand: Hand, grip: float, hold: np.ndarray | None = None, min_steps: int = 4, timeout: int = 25
) -> Program:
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


def follow(
    s: Scene,
    hand: Hand,
    path: np.ndarray,
    lookahead: float = 0.05,
    tol: float = 0.01,
    timeout: int = 200,
    vmax: float = 1.0,
) -> Program:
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
