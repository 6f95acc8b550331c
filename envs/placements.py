"""Fresh initial states: object placements sampled from the task's own BDDL regions by LIBERO's
sampler, seeded, never near an official initial state.

Evaluation starts from LIBERO's official initial states (the benchmark's protocol). Demos and
rollouts must start elsewhere, or the evaluation scores replay. `sample_placement(env, seed)`
draws a new scene the way LIBERO made its official ones: the problem env's non-deterministic reset
(`BDDLBaseDomain._reset_internal`: the open/close and on/off joint samplers, then the
placement initializer over the BDDL regions, then the placements conditioned on sites and on
other objects), under the global numpy RNG seeded with `seed` (the caller's RNG state is kept).
The arm starts from its nominal pose plus robosuite's initialisation noise, gaussian 0.02 rad per
joint (`ARM_NOISE`), as in LIBERO's official states, which its BDDL domain made with robosuite's
"default" noise (their arm joints spread 0.018-0.021 rad about the nominal pose, libero_object task
0). LIBERO's env wrapper, which this project's env is, builds the robot with no noise, so until
this was added every demo and rollout started with the arm exactly at the nominal pose while the
evaluation's states did not: a round-0 libero_object policy scored 75 of 100 official states as
they are and 90 of the same states with the arm set to the nominal pose
(results/diagnose_start_pose.py). Same seed, same draws: the noise only scales the numbers
robosuite already drew, so the objects land where they did before.
Two things differ from LIBERO's reset:
- fixtures (cabinets, stoves, racks...) keep the poses every env of the task has
  (`envs.libero_env.FIXTURE_SEED`): their samplers return those poses instead of drawing, so the
  movable objects are placed around the same fixtures the official states and the policy see;
- a draw closer to one of the task's official states than the two closest official states are
  to each other (capped at `MIN_DISTANCE`) is refused and redrawn (sub-seed k + 1), as is one
  LIBERO's sampler cannot place (`RandomizationError`). Distance between two scenes: the largest
  xy distance any movable object moved between them.

How near "near" is, measured on the regions themselves: LIBERO's BDDL regions are small (objects
vary over 1-3 cm in libero_object, libero_goal and libero_spatial, 5 cm in libero_10; several
libero_object objects not at all), and the 50 official states fill them: an official state's
nearest other official state is a median 0.6 cm away in libero_object task 0, 1.3 cm in
libero_goal task 1 and libero_spatial task 2, 2.8 cm in libero_10 task 0. Fresh draws land as far
from the official states as those are from each other (medians 0.6, 1.2, 1.2, 2.7 cm). So a
sampled start is a new draw from the distribution the benchmark's states come from (a held-out
sample, as a test split is), not a scene far from them.

The state's identity is `state_digest(state)` (sha1 of the float64 bytes): the run manifest
records it for every episode so a test can check that no demo or rollout started from an
evaluation state.
"""

from __future__ import annotations

import hashlib
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from envs.libero_env import LiberoEnv

MIN_DISTANCE = 0.01  # m: the most a refusal threshold can be (module docstring)
ARM_NOISE = 0.02  # rad, gaussian per arm joint: robosuite's "default" initialization_noise, LIBERO's
MAX_DRAWS = 50  # redraws before giving up (the message names the task and the seed)


class PlacementError(RuntimeError):
    """No acceptable placement in MAX_DRAWS draws."""


def state_digest(state: np.ndarray) -> str:
    """sha1 of a flattened MuJoCo state's float64 bytes: the identity of an initial state."""
    return hashlib.sha1(np.ascontiguousarray(state, dtype=np.float64).tobytes()).hexdigest()


def object_xy(env: LiberoEnv, states: np.ndarray) -> np.ndarray:
    """(n_states, n_objects, 2) xy of every movable object (env.object_names order) in flattened
    states [time, qpos, qvel], read from the objects' free-joint qpos (no simulation)."""
    states = np.atleast_2d(np.asarray(states, dtype=np.float64))
    m = env._model
    cols = []
    for name in env.object_names:
        jid = m.joint(env.raw.objects_dict[name].joints[-1]).id
        adr = 1 + int(m.jnt_qposadr[jid])  # +1: the state's leading time
        cols.append(states[:, adr : adr + 2])
    return np.stack(cols, axis=1)


def scene_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between scenes given as object_xy arrays (..., n_objects, 2): the largest xy
    distance any object is apart, in metres."""
    return np.linalg.norm(a - b, axis=-1).max(axis=-1)


def _official_xy(env: LiberoEnv) -> np.ndarray:
    cache = env._eaug_cache
    if "official_xy" not in cache:
        cache["official_xy"] = object_xy(env, env._init_states)
    return cache["official_xy"]


def refusal_distance(env: LiberoEnv) -> float:
    """The distance under which a draw counts as an official state: the smallest distance
    between two of the task's official states, at most MIN_DISTANCE."""
    xy = _official_xy(env)
    d = scene_distance(xy[:, None], xy[None])
    np.fill_diagonal(d, np.inf)
    return float(min(MIN_DISTANCE, d.min())) if len(xy) > 1 else MIN_DISTANCE


def nearest_official(env: LiberoEnv, state: np.ndarray) -> tuple[int, float]:
    """(index, distance): the official initial state nearest to `state` (scene_distance), and
    that distance in metres."""
    official = _official_xy(env)
    d = scene_distance(official, object_xy(env, state)[0])
    i = int(np.argmin(d))
    return i, float(d[i])


@contextmanager
def _arm_noise(env: LiberoEnv):
    # The robots' initialisation noise as LIBERO's official states had it (ARM_NOISE), for the one
    # reset that draws a placement; restored afterwards (episodes then start from the drawn state).
    robots = env.raw.robots
    before = [r.initialization_noise for r in robots]
    for r in robots:
        r.initialization_noise = {"magnitude": ARM_NOISE, "type": "gaussian"}
    try:
        yield
    finally:
        for r, noise in zip(robots, before):
            r.initialization_noise = noise


@contextmanager
def _fixed_fixtures(env: LiberoEnv):
    # A fixture sampler returns the fixture's current pose (the one FIXTURE_SEED gave every env of
    # the task) instead of drawing one; restored afterwards.
    # While sampling, the fixtures sit at the origin, unrotated, as after the hard reset (a model
    # built from its XML) under which LIBERO made the official states: its site-conditioned
    # samplers (an object on a stove's cook region, in a cabinet's drawer) add the fixture's
    # sampled pose to the site's position in the sim, so a fixture already in place counted twice
    # (libero_spatial task 7: both bowls 40 cm off and 70 cm above the table; every expert failed).
    raw, m = env.raw, env._model
    patched = []
    moved = []
    for sampler in raw.placement_initializer.samplers.values():
        objs = sampler.mujoco_objects
        if not objs or not all(o.name in raw.fixtures_dict for o in objs):
            continue
        poses = {}
        for o in objs:
            bid = m.body(o.root_body).id
            poses[o.name] = (m.body_pos[bid].copy(), m.body_quat[bid].copy(), o)

        def fixed(fixtures=None, reference=None, on_top=True, poses=poses):
            return {k: (p.copy(), q.copy(), o) for k, (p, q, o) in poses.items()}

        sampler.sample = fixed
        patched.append(sampler)
        for o in objs:
            bid = m.body(o.root_body).id
            moved.append((bid, m.body_pos[bid].copy(), m.body_quat[bid].copy()))
            m.body_pos[bid] = 0.0
            m.body_quat[bid] = (1.0, 0.0, 0.0, 0.0)
    try:
        yield
    finally:
        for sampler in patched:
            del sampler.sample
        for bid, pos, quat in moved:  # LIBERO's reset puts them back too, unless it raised
            m.body_pos[bid] = pos
            m.body_quat[bid] = quat


def sample_placement(env: LiberoEnv, seed: int, *, min_distance: float | None = None) -> tuple[np.ndarray, dict]:
    """A fresh initial state of `env`'s task from LIBERO's sampler seeded with `seed` (module
    docstring). Returns (flattened state, info: draws, nearest official state and its distance).
    `min_distance`: the refusal distance in metres (None: `refusal_distance(env)`).
    The env is left at that state (not settled); `LiberoEnv.reset(placement=seed)` is the way to
    start an episode from it."""
    from robosuite.utils.placement_samplers import RandomizationError

    from envs.suites import quiet_stdout

    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"placement seed must be an int >= 0, got {seed!r}")
    raw = env.raw
    if min_distance is None:
        min_distance = refusal_distance(env)
    why = []
    for k in range(MAX_DRAWS):
        draw_seed = int(np.random.SeedSequence([int(seed), k]).generate_state(1)[0])
        rng_state = np.random.get_state()
        np.random.seed(draw_seed)
        try:
            with quiet_stdout(), _fixed_fixtures(env), _arm_noise(env):
                raw.deterministic_reset = False
                raw.reset()
        except RandomizationError as e:
            why.append(f"draw {k}: {e}")
            continue
        finally:
            raw.deterministic_reset = False
            np.random.set_state(rng_state)
        state = env.get_state()
        state[0] = 0.0  # time: official states start at 0 as well
        index, dist = nearest_official(env, state)
        if dist < min_distance:
            why.append(f"draw {k}: within {dist * 100:.2f} cm of official state {index}")
            continue
        return state, {"draws": k + 1, "nearest_official": index, "nearest_official_m": round(dist, 4)}
    raise PlacementError(
        f"{env.spec.suite}/{env.spec.name}: no placement with seed {seed} in {MAX_DRAWS} draws "
        f"(each must be placeable and at least {min_distance * 100:.2f} cm from every official state): "
        + "; ".join(why[-3:])
    )
