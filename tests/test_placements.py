"""Fresh initial states (envs/placements.py): LIBERO's sampler over the BDDL regions, seeded,
around the task's fixed fixtures, never an official initial state; and the run manifest's check
that no demo or rollout starts where an evaluation episode does (seil_core/manifest.py)."""

from __future__ import annotations

import numpy as np
import pytest

from envs.libero_env import make
from envs.placements import nearest_official, object_xy, refusal_distance, sample_placement, state_digest
from envs.suites import init_states
from seil_core import manifest


@pytest.fixture(scope="module")
def goal_env():
    # libero_goal has fixtures (a stove, a cabinet, a rack) the sampler must leave where they are
    env = make("libero_goal", 1, textures=False)
    yield env
    env.close()


@pytest.mark.slow
def test_placements_are_seeded_new_and_leave_the_fixtures(goal_env):
    env = goal_env
    fixtures = env._model.body_pos.copy(), env._model.body_quat.copy()
    a, info = sample_placement(env, 11)
    b, _ = sample_placement(env, 11)
    c, _ = sample_placement(env, 12)
    np.testing.assert_array_equal(a, b)  # a function of the seed
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(env._model.body_pos, fixtures[0])
    np.testing.assert_array_equal(env._model.body_quat, fixtures[1])
    official = init_states("libero_goal", 1)
    assert state_digest(a) not in {state_digest(s) for s in official}
    index, dist = nearest_official(env, a)
    assert dist >= refusal_distance(env) > 0 and info["nearest_official"] == index
    # the objects stay in their BDDL regions: within the span the official states cover, plus a margin
    xy, ref = object_xy(env, np.stack([a, c])), object_xy(env, official)
    assert (xy >= ref.min(0) - 0.02).all() and (xy <= ref.max(0) + 0.02).all()


@pytest.mark.slow
def test_the_arm_starts_with_the_official_states_noise_and_the_objects_where_they_were(goal_env):
    """The official states' arm joints spread about the nominal pose by robosuite's default noise
    (gaussian 0.02 rad); fresh placements draw the same noise, and only the arm differs from a
    draw without it (the noise scales numbers robosuite draws anyway)."""
    from envs import placements

    env = goal_env
    cols = [1 + int(i) for i in env.raw.robots[0]._ref_joint_pos_indexes]
    nominal = np.asarray(env.raw.robots[0].init_qpos)
    official = init_states("libero_goal", 1)[:, cols] - nominal
    drawn = np.stack([sample_placement(env, s)[0] for s in range(30)])
    arm = drawn[:, cols] - nominal
    for spread in (official.std(axis=0), arm.std(axis=0)):
        assert (0.01 < spread).all() and (spread < 0.03).all(), spread
    assert env.raw.robots[0].initialization_noise["magnitude"] == 0.0  # restored: episodes add none
    quiet = placements.ARM_NOISE
    try:
        placements.ARM_NOISE = 0.0
        still = np.stack([sample_placement(env, s)[0] for s in range(3)])
    finally:
        placements.ARM_NOISE = quiet
    np.testing.assert_array_equal(still[:, cols], np.broadcast_to(nominal, (3, len(cols))))
    others = np.setdiff1d(np.arange(drawn.shape[1]), cols)
    np.testing.assert_array_equal(still[:, others], drawn[:3, others])


@pytest.mark.slow
def test_reset_from_a_placement_is_reproducible_and_recorded(goal_env):
    env = goal_env
    env.reset(placement=5)
    first, info = env.get_state(), dict(env.last_reset_info)
    assert info["init_source"] == "sampled" and info["init_state_index"] is None and info["placement_seed"] == 5
    assert info["start_digest"] == state_digest(sample_placement(env, 5)[0])
    env.step(np.r_[0.5, 0, 0, 0, 0, 0, -1.0])
    env.reset(placement=5)
    np.testing.assert_array_equal(env.get_state(), first)
    env.reset(init_state=0)
    assert env.last_reset_info["init_source"] == "official"
    with pytest.raises(ValueError, match="not both"):
        env.reset(init_state=0, placement=5)
    with pytest.raises(ValueError, match="placement seed must be an int >= 0"):
        env.reset(placement=-1)


def _rows(*digests, source="sampled"):
    return [{"episode": i, "task_index": 0, "init_source": source, "start_digest": d} for i, d in enumerate(digests)]


def test_manifest_check_finds_overlaps_and_unknown_starts():
    evaluation = {"round-000/eval-base.json:official": _rows("e1", "e2", source="official")}
    ok = manifest.check({"demos.zarr": _rows("d1")}, {"round-000/rollouts-base.zarr": _rows("r1", "r2")}, evaluation)
    assert ok["disjoint"] is True and ok["training_starts_by_source"] == {"sampled": 3}
    bad = manifest.check({"demos.zarr": _rows("d1", "e2", source="official")}, {}, evaluation)
    assert bad["disjoint"] is False and bad["overlaps"] == [{"artifact": "demos.zarr", "episode": 1, "task_index": 0}]
    assert "1 of 2 demo/rollout starts are evaluation starts" in manifest.describe(bad)
    unknown = manifest.check({"demos.zarr": _rows(None, source="unknown")}, {}, evaluation)
    assert unknown["disjoint"] is None and "unknown" in manifest.describe(unknown)


def test_placement_seeds_differ_by_run_seed_purpose_task_and_index():
    from seil_core.demos import placement_seed

    seeds = {
        placement_seed(s, purpose, task, i, *extra)
        for s in (0, 1)
        for purpose in ("demos", "rollouts")
        for task in (0, 3)
        for i in (0, 1)
        for extra in ((), (1,))
    }
    assert len(seeds) == 32 and all(0 <= x < 2**31 for x in seeds)  # the run's seed chooses the demo set
    assert placement_seed(0, "demos", 0, 0) == placement_seed(0, "demos", 0, 0)
    with pytest.raises(KeyError):
        placement_seed(0, "eval", 0, 0)  # evaluation never samples: it uses the official states


def _object_positions(env, states: np.ndarray) -> np.ndarray:
    """(n_states, n_objects, 3) world positions of the movable objects' root bodies in each state."""
    import mujoco

    m, d = env._model, env._data
    bodies = [m.body(env.raw.objects_dict[n].root_body).id for n in env.object_names]
    out = []
    for s in states:
        env.set_state(s)
        mujoco.mj_forward(m, d)
        out.append(d.xpos[bodies].copy())
    return np.stack(out)


@pytest.mark.slow
def test_objects_placed_on_a_fixture_site_land_where_the_official_states_put_them():
    """libero_spatial task 7 places a bowl on the stove's cook region and one on the cabinet, through
    LIBERO's site-conditioned sampler: every movable object of a fresh placement lies within the 3-D
    span the official states cover, plus 2 cm (before the fix both bowls were 40 cm off and 70 cm up)."""
    env = make("libero_spatial", 7, textures=False)
    try:
        official = _object_positions(env, init_states("libero_spatial", 7))
        fresh = _object_positions(env, np.stack([sample_placement(env, seed)[0] for seed in (1, 2, 3)]))
        lo, hi = official.min(0) - 0.02, official.max(0) + 0.02
        assert (fresh >= lo).all() and (fresh <= hi).all(), (fresh, lo, hi)
    finally:
        env.close()
