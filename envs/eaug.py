"""E_aug, the paper's environment-level augmentation: each movable object's initial x, y moved by
a bounded uniform offset (z kept), the scene settled, and any placement that collides or topples
resampled.

An object that starts on or in another movable object (LIBERO's BDDL `:init`, e.g. the bowl on the
cookie box) moves with its support: its default position is defined relative to that support.
Resampling is per object: only the objects involved in a collision or a topple get new offsets.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from envs.errors import SeilError

if TYPE_CHECKING:
    from envs.libero_env import LiberoEnv


class EAugError(SeilError, RuntimeError):
    """No valid perturbed placement was found within `max_tries` (a simulator failure)."""

    exit_code = 1


@dataclass(frozen=True)
class EAug:
    magnitude: float = 0.03  # metres: max |dx| and |dy| of each object's offset
    max_tries: int = 20  # placements tried (per reset) before giving up with EAugError
    settle_steps: int = 10  # zero-action control steps (0.5 s) to let a placement settle
    penetration_tol: float = 0.002  # metres of new interpenetration that count as a collision
    max_tilt: float = 0.35  # radians (~20 deg) an object may tilt while settling
    max_drift: float = 0.02  # metres an object may end from its placement (x, y) or from
    # its unperturbed rest height (z) after settling

    def __post_init__(self):
        if not (0.0 <= self.magnitude <= 0.2):
            raise ValueError(f"E_aug magnitude must be in [0, 0.2] metres, got {self.magnitude}")
        if self.max_tries < 1 or self.settle_steps < 1:
            raise ValueError(
                f"E_aug max_tries and settle_steps must be >= 1, got {self.max_tries}, {self.settle_steps}"
            )


def _supports(env: LiberoEnv) -> dict[str, str]:
    """object -> the movable object it starts on or in (BDDL `:init`), for objects that have one."""
    problem = env.raw.parsed_problem
    movable = set(env.object_names)
    out = {}
    for pred in problem["initial_state"]:
        if pred[0] not in ("on", "in") or pred[1] not in movable:
            continue
        target = pred[2]
        if target not in movable:
            target = problem["regions"].get(target, {}).get("target")
        if target in movable:
            out[pred[1]] = target
    return out


def _root(support: dict[str, str], name: str) -> str:
    seen = {name}
    while name in support and support[name] not in seen:
        name = support[name]
        seen.add(name)
    return name


class _Scene:
    """Which entity each geom belongs to, for classifying contacts."""

    def __init__(self, env: LiberoEnv):
        m = env._model
        entity_of_root: dict[int, str] = {}
        for name in [*env.raw.objects_dict, *env.raw.fixtures_dict]:
            entity_of_root[m.body_rootid[env.raw.obj_body_id[name]]] = name
        robot_root = m.body(env._robot.robot_model.root_body).id
        self.movable = set(env.object_names)
        self.geom_entity = []
        for g in range(m.ngeom):
            root = m.body_rootid[m.geom_bodyid[g]]
            if root in entity_of_root:
                self.geom_entity.append(entity_of_root[root])
            elif root == robot_root or m.body_rootid[robot_root] == root:
                self.geom_entity.append("<robot>")
            else:
                self.geom_entity.append("<arena>")  # table, floor, walls

    def contacts(self, data) -> dict[tuple[str, str], float]:
        """Deepest signed distance per entity pair touching a movable object."""
        out: dict[tuple[str, str], float] = {}
        for c in data.contact[: data.ncon]:
            a, b = self.geom_entity[c.geom1], self.geom_entity[c.geom2]
            if a == b or not (a in self.movable or b in self.movable):
                continue
            key = (a, b) if a < b else (b, a)
            out[key] = min(out.get(key, np.inf), float(c.dist))
        return out


def _tilt(q0_wxyz: np.ndarray, q1_wxyz: np.ndarray) -> float:
    """Angle between the z axes of two orientations."""
    z = np.empty((2, 9))
    mujoco.mju_quat2Mat(z[0], q0_wxyz)
    mujoco.mju_quat2Mat(z[1], q1_wxyz)
    cos = float(np.dot(z[0].reshape(3, 3)[:, 2], z[1].reshape(3, 3)[:, 2]))
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def perturb(
    env: LiberoEnv, eaug: EAug, state: np.ndarray, *, seed: int, context: str
) -> tuple[dict[str, list[float]], int]:
    """Perturb the scene of `env` (already set to `state`) and settle it. Returns the applied
    offsets {object: [dx, dy]} and the number of placements tried.

    The offsets are a function of (task, `state`, `seed`, `eaug`) alone, the same in every
    process: every draw from the seeded RNG goes to the objects in `env.object_names` order
    (LIBERO's BDDL declaration order, the same in every process), first the initial offsets, then
    on each retry the redrawn ones."""
    rng = np.random.default_rng(seed)
    m, d = env._model, env._data
    cache = env._eaug_cache
    if "scene" not in cache:
        cache["scene"], cache["support"] = _Scene(env), _supports(env)
    scene, support = cache["scene"], cache["support"]
    names = env.object_names
    free = [n for n in names if n not in support]  # objects that get their own offset
    qadr = {}
    for n in names:
        jid = m.joint(env.raw.objects_dict[n].joints[-1]).id
        if m.jnt_type[jid] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"{context}: object {n} has no free joint; E_aug cannot move it")
        qadr[n] = m.jnt_qposadr[jid]
    zero = np.zeros(env.action_dim)
    key = (hashlib.sha1(np.ascontiguousarray(state).tobytes()).hexdigest(), eaug.settle_steps)
    if key not in cache:
        reference = scene.contacts(d)
        # Official initial states are not at rest (LIBERO drops objects from a few cm): heights
        # are judged against where the unperturbed scene comes to rest.
        for _ in range(eaug.settle_steps):
            env.advance(zero)
        rest = {
            n: (d.qpos[qadr[n] : qadr[n] + 3].copy(), d.qpos[qadr[n] + 3 : qadr[n] + 7].copy()) for n in names
        }  # where the unperturbed scene comes to rest
        cache[key] = reference, rest
    reference, rest = cache[key]
    own = {n: rng.uniform(-eaug.magnitude, eaug.magnitude, 2) for n in free}
    problems: list[str] = []
    for attempt in range(1, eaug.max_tries + 1):
        offsets = {n: own[_root(support, n)] for n in names}
        env.set_state(state)
        for n in names:
            d.qpos[qadr[n] : qadr[n] + 2] += offsets[n]
        mujoco.mj_forward(m, d)
        bad = set()
        for pair, dist in scene.contacts(d).items():
            allowed = reference.get(pair, 0.0 if "<arena>" in pair else None)
            if allowed is None or dist < min(allowed, 0.0) - eaug.penetration_tol:
                bad.update(e for e in pair if e in scene.movable)
                problems.append(f"collision {pair[0]}-{pair[1]}")
        if not bad:
            for _ in range(eaug.settle_steps):
                env.advance(zero)
            for n in names:
                pos, quat = d.qpos[qadr[n] : qadr[n] + 3], d.qpos[qadr[n] + 3 : qadr[n] + 7]
                # x, y against the placement; z against the unperturbed rest height (objects are
                # dropped from a few cm); tilt against either orientation. Some official states
                # interpenetrate and eject an object: judged against the placement, not that.
                placed_xy = state[1 + qadr[n] : 3 + qadr[n]] + offsets[n]
                drift = max(float(np.abs(pos[:2] - placed_xy).max()), abs(pos[2] - rest[n][0][2]))
                if not np.isfinite(drift):
                    drift = np.inf
                tilt = min(_tilt(rest[n][1], quat), _tilt(state[4 + qadr[n] : 8 + qadr[n]], quat))
                if drift > eaug.max_drift or tilt > eaug.max_tilt:
                    bad.add(n)
                    problems.append(f"{n} off by {drift * 100:.1f} cm, tilted {np.degrees(tilt):.0f} deg")
        if not bad:
            return {n: [float(v) for v in offsets[n]] for n in names}, attempt
        # Redrawn in `free` order, never in a set's: a set of names iterates in an order set by
        # the process's string-hash randomisation (PYTHONHASHSEED), which handed the same draws to
        # different objects in two workers given the same seed.
        redraw = {_root(support, b) for b in bad}
        for n in free:
            if n in redraw:
                own[n] = rng.uniform(-eaug.magnitude, eaug.magnitude, 2)
    recent = "; ".join(problems[-5:])
    raise EAugError(
        f"E_aug found no valid placement for {context} seed {seed} in {eaug.max_tries} "
        f"tries (magnitude {eaug.magnitude} m); last problems: {recent}"
    )
