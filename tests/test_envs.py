"""LIBERO suites and LiberoEnv against the real simulator (one task, a few steps each)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs.eaug import EAug, EAugError
from envs.libero_env import make, object_states_size
from envs.placements import state_digest
from envs.suites import HORIZON, SUITES, get_task, init_states, list_tasks

PROPRIO = {"joint_states": (7,), "gripper_states": (2,), "ee_states": (6,)}


@pytest.fixture(scope="module")
def env():
    e = make("libero_object", 0)
    yield e
    e.close()


def _qadr(env, name):
    m = env._model
    return m.jnt_qposadr[m.joint(env.raw.objects_dict[name].joints[-1]).id]


def test_suites_have_ten_tasks_with_instructions_and_50_init_states():
    for suite in SUITES:
        tasks = list_tasks(suite)
        assert [t.index for t in tasks] == list(range(10))
        for t in tasks:
            assert t.instruction and t.instruction == t.instruction.strip()
            assert t.n_init_states == 50 and t.horizon == HORIZON[suite] == 600
            states = init_states(suite, t.index)
            assert states.shape[0] == 50 and states.dtype == np.float64
            assert get_task(suite, t.name) == t
    assert list_tasks("libero_object")[0].instruction == ("pick up the alphabet soup and place it in the basket")


def test_suite_lookups_from_threads_leave_stdout_alone(monkeypatch):
    """A round's base and EMA evaluations look their suite up at the same moment, in two threads;
    the benchmark's print is silenced by swapping sys.stdout, which must come back every time (the
    benchmark made slow here, so that the two swaps overlap unless they are serialised)."""
    import sys
    import threading
    import time

    from libero.libero import benchmark

    from envs import suites

    def slow_benchmark(task_order_index):
        print("[info] task order")
        time.sleep(0.05)
        return object()

    monkeypatch.setattr(benchmark, "get_benchmark_dict", lambda: {"libero_object": slow_benchmark})
    before = sys.stdout
    barrier = threading.Barrier(2)

    def lookup():
        barrier.wait()
        suites._benchmark("libero_object")

    suites._benchmark.cache_clear()
    try:
        threads = [threading.Thread(target=lookup) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sys.stdout is before
    finally:
        sys.stdout = before
        suites._benchmark.cache_clear()


def test_unknown_suite_or_task_lists_valid_names():
    with pytest.raises(ValueError, match="libero_spatial, libero_object, libero_goal, libero_10"):
        list_tasks("libero_100")
    with pytest.raises(ValueError, match="pick_up_the_alphabet_soup_and_place_it_in_the_basket"):
        get_task("libero_object", "pick up the soup")
    with pytest.raises(ValueError, match="valid 0..9"):
        make("libero_object", 10)
    with pytest.raises(ValueError, match="valid: state, rgb"):
        make("libero_object", 0, obs="depth")


def test_object_states_size_is_fixed_per_suite():
    assert {s: object_states_size(s) for s in SUITES} == {
        "libero_spatial": 16,
        "libero_object": 16,
        "libero_goal": 16,
        "libero_10": 32,
    }


def test_state_obs_keys_shapes_dtypes(env):
    obs = env.reset(0)
    assert set(obs) == {*PROPRIO, "object_states"}
    for key, shape in PROPRIO.items():
        assert obs[key].shape == shape and obs[key].dtype == np.float32
    assert obs["object_states"].shape == (16,) and obs["object_states"].dtype == np.float32
    obs, done, info = env.step(np.zeros(7))
    assert not done and info == {"success": False, "t": 1, "failure_reason": ""}
    assert set(obs) == {*PROPRIO, "object_states"}
    # ee_states = eef position + axis-angle of the (x, y, z, w) eef quaternion, as in LIBERO's HDF5
    import robosuite.utils.transform_utils as T

    np.testing.assert_allclose(obs["ee_states"][:3], env.eef_pos(), atol=1e-6)
    np.testing.assert_allclose(obs["ee_states"][3:], T.quat2axisangle(env.eef_quat()), atol=1e-5)
    np.testing.assert_allclose(obs["gripper_states"], env.gripper_qpos(), atol=1e-6)
    # object_states: the goal entities' poses, in goal-predicate order
    assert env.goal_predicates == [("in", "alphabet_soup_1", "basket_1_contain_region")]
    assert env.task_objects == ["alphabet_soup_1", "basket_1_contain_region"]
    pos, quat = env.object_pose("alphabet_soup_1")
    np.testing.assert_allclose(obs["object_states"][:7], np.r_[pos, quat], atol=1e-6)
    assert "basket_1" in env.object_names and len(env.object_names) == 7
    with pytest.raises(ValueError, match="valid: .*alphabet_soup_1"):
        env.object_pose("soup")


@pytest.mark.slow
def test_reset_to_init_state_is_reproducible(env):
    env.reset(3)
    first = env.get_state()
    rng = np.random.default_rng(0)
    for _ in range(15):  # includes closing the gripper: its command must not leak into the next reset
        env.step(np.r_[rng.uniform(-1, 1, 6), 1.0])
    env.reset(3)
    np.testing.assert_array_equal(env.get_state(), first)
    assert env.last_reset_info == {
        "init_source": "official",
        "init_state_index": 3,
        "placement_seed": None,
        "start_digest": state_digest(init_states("libero_object", 0)[3]),
        "eaug_offsets": {},
        "eaug_tries": 0,
        "seed": None,
    }
    env.reset(5)
    assert not np.allclose(env.get_state(), first)
    official = init_states("libero_object", 3)[3]
    env.reset_to(official)
    np.testing.assert_array_equal(env.get_state(), official)


def test_reset_to_round_trips_and_replays_exactly(env):
    env.reset(1)
    start = env.get_state()
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (8, 7))
    after = [env.step(a)[0]["joint_states"] for a in actions]
    obs = env.step(np.zeros(7))[0]
    middle = env.get_state()
    again = env.reset_to(middle)  # mid-episode: the state round-trips
    np.testing.assert_array_equal(env.get_state(), middle)
    np.testing.assert_array_equal(again["object_states"], obs["object_states"])
    env.reset_to(start)
    env.set_state(middle)
    for key, value in env.observe().items():
        np.testing.assert_array_equal(value, obs[key], err_msg=key)
    env.reset_to(start)  # from an episode start, the same actions replay bit for bit
    np.testing.assert_array_equal([env.step(a)[0]["joint_states"] for a in actions], after)
    with pytest.raises(ValueError, match=r"state must have shape \(110,\)"):
        env.reset_to(start[:-1])


@pytest.mark.slow
def test_eaug_deterministic_bounded_z_kept(env):
    ea = EAug(magnitude=0.03)
    env.reset(2)
    for _ in range(ea.settle_steps):  # E_aug settles this long before the usual settle steps
        env.step(np.zeros(7))
    rest = {n: env.object_pose(n)[0] for n in env.object_names}
    env.reset(2, eaug=ea, seed=7)
    info = env.last_reset_info
    state = env.get_state()
    offsets = info["eaug_offsets"]
    assert info["seed"] == 7 and info["init_state_index"] == 2 and info["eaug_tries"] >= 1
    assert sorted(offsets) == sorted(env.object_names)
    for name, (dx, dy) in offsets.items():
        assert abs(dx) <= 0.03 and abs(dy) <= 0.03
        moved = env.object_pose(name)[0] - rest[name]
        np.testing.assert_allclose(moved[:2], [dx, dy], atol=0.02)  # moved by its offset
        assert abs(moved[2]) < 0.01  # z kept: comes to rest at its unperturbed height
    env.reset(2, eaug=ea, seed=7)
    assert env.last_reset_info["eaug_offsets"] == offsets
    np.testing.assert_allclose(env.get_state(), state, rtol=0, atol=1e-9)
    env.reset(2, eaug=ea, seed=8)
    assert env.last_reset_info["eaug_offsets"] != offsets
    # no seed: one is drawn from the env's RNG and recorded, so the episode can be replayed
    env.reset(2, eaug=ea)
    drawn = env.last_reset_info["seed"]
    assert isinstance(drawn, int)
    offsets_drawn = env.last_reset_info["eaug_offsets"]
    env.reset(2, eaug=ea, seed=drawn)
    assert env.last_reset_info["eaug_offsets"] == offsets_drawn


def test_eaug_gives_up_with_a_clear_error(env):
    with pytest.raises(
        EAugError,
        match=r"libero_object/pick_up_the_alphabet_soup.* init_state 4 "
        r"seed 3 in 2 tries",
    ):
        env.reset(4, eaug=EAug(max_tries=2, max_drift=0.0), seed=3)  # every settle "drifts"
    with pytest.raises(ValueError, match="magnitude"):
        EAug(magnitude=-0.01)
    assert env.reset(4)["object_states"].shape == (16,)  # the env is still usable


def test_success_false_at_reset_true_with_object_in_basket(env):
    env.reset(0)
    assert not env.success()
    state = env.get_state()
    a = _qadr(env, "alphabet_soup_1")
    basket = env.object_pose("basket_1_contain_region")[0]
    state[1 + a : 1 + a + 3] = basket + [0.0, 0.0, 0.03]  # state = [time, qpos, qvel]
    env.reset_to(state)
    for _ in range(10):
        obs, done, info = env.step(np.zeros(7))
        if done:
            break
    assert done and info["success"] and info["failure_reason"] == "" and env.success()


def test_horizon_ends_the_episode(env):
    spec = env.spec
    env.spec = dataclasses.replace(spec, horizon=3)
    try:
        env.reset(0)
        dones = [env.step(np.zeros(7))[1:] for _ in range(3)]
        assert [d for d, _ in dones] == [False, False, True]
        assert dones[-1][1] == {"success": False, "t": 3, "failure_reason": "horizon"}
        with pytest.raises(RuntimeError, match="episode already ended"):
            env.step(np.zeros(7))
    finally:
        env.spec = spec


def test_gripper_holds_only_at_exactly_zero(env):
    """Why the policy snaps its gripper command (seil_core.policy.snap_gripper): robosuite's Panda
    gripper integrates the action's sign, so a small positive value closes the hand like +1."""

    def width_after(g: float, steps: int = 8) -> float:
        env.reset(0)
        for _ in range(steps):
            env.step(np.array([0, 0, 0, 0, 0, 0, g]))
        return float(np.sum(np.abs(env.gripper_qpos())))

    open_width = width_after(0.0)
    assert open_width > 0.035  # held fully open
    assert width_after(0.02) < open_width - 0.02  # a "small" 0.02 closes it
    assert width_after(0.02) == pytest.approx(width_after(1.0), abs=1e-3)  # as fast as +1


def test_bad_actions_are_refused(env):
    env.reset(0)
    with pytest.raises(ValueError, match=r"shape \(7,\).*got shape \(6,\)"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match=r"shape \(7,\).*got shape \(2, 7\)"):
        env.step(np.zeros((2, 7)))
    with pytest.raises(ValueError, match="must be finite.*nan"):
        env.step([0, 0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="must be finite.*inf"):
        env.step([0, 0, 0, 0, 0, 0, np.inf])
    with pytest.raises(ValueError, match="numeric array"):
        env.step("open")
    with pytest.raises(ValueError, match="init_state must be an index 0..49"):
        env.reset(50)
    assert env.step(np.zeros(7))[2]["t"] == 1  # refused actions did not step


def test_instability_fails_the_episode_without_raising(env):
    env.reset(0)
    env._data.qvel[:] = 1e10
    obs, done, info = env.step(np.zeros(7))
    assert done and not info["success"] and info["failure_reason"].startswith("unstable: MuJoCo warning")
    assert all(np.isfinite(v).all() for v in obs.values())
    with pytest.raises(RuntimeError, match="unstable"):
        env.step(np.zeros(7))
    env.reset(0)  # the env lives on
    obs, done, info = env.step(np.zeros(7))
    assert not done and info["failure_reason"] == ""


@pytest.mark.slow
def test_first_frame_right_way_up_in_state_mode(env):
    env.reset(0)
    frame = env.first_frame(64)
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    gray = frame.astype(float).mean(axis=2)
    # agentview: robot and dark backdrop at the top, the lit floor at the bottom
    assert gray[-16:].mean() > gray[:16].mean() + 20


@pytest.mark.slow
def test_rgb_mode_without_antialiasing():
    e = make("libero_object", 0, obs="rgb", image_size=64, antialias=False)
    try:
        assert e._model.vis.quality.offsamples == 0
        obs = e.reset(0)
        obs, _, _ = e.step(np.zeros(7))
        assert set(obs) == {*PROPRIO, "agentview_rgb", "eye_in_hand_rgb"}
        for key in ("agentview_rgb", "eye_in_hand_rgb"):
            assert obs[key].shape == (64, 64, 3) and obs[key].dtype == np.uint8
            assert obs[key].std() > 10  # a real image, not a blank buffer
        np.testing.assert_array_equal(e.first_frame(64), obs["agentview_rgb"])
        gray = obs["agentview_rgb"].astype(float).mean(axis=2)
        assert gray[-16:].mean() > gray[:16].mean() + 20
    finally:
        e.close()


@pytest.mark.slow
def test_object_states_padded_to_suite_size():
    e = make("libero_10", 0)  # 3 goal entities in a suite whose largest task names 4
    try:
        states = e.reset(0)["object_states"]
        assert len(e.task_objects) == 3 and states.shape == (32,)
        assert states[:24].any() and not states[24:].any()
    finally:
        e.close()


@pytest.mark.slow
def test_articulation_goal_joint_in_object_states_and_success():
    e = make("libero_goal", 7)  # turn on the stove
    try:
        obs = e.reset(0)
        assert e.task_objects == ["flat_stove_1"] and not e.success()
        m = e._model
        joint = m.joint(e.raw.get_object("flat_stove_1").joints[0])
        state = e.get_state()
        state[1 + m.jnt_qposadr[joint.id]] = joint.range[1]
        obs = e.reset_to(state)
        assert e.success() and obs["object_states"][7] == pytest.approx(joint.range[1])
    finally:
        e.close()


@pytest.mark.slow
def test_envs_sharing_a_compiled_scene_step_as_separate_envs():
    """make(like=env): the second env serves the first's MjModel (no compile, ~5 MB) and its states
    are its own: stepped side by side with different actions, each pair matches an env of its own
    bit for bit. An env built with other arguments is refused as `like`."""
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (2, 15, 7))
    a = make("libero_object", 1, textures=False)
    b = make("libero_object", 1, textures=False, like=a)
    assert b.shares_model and b._model is a._model and not a.shares_model
    a.reset(0)
    b.reset(3, eaug=EAug(magnitude=0.02), seed=5)
    for t in range(15):
        a.step(actions[0, t])
        b.step(actions[1, t])
    side_by_side = [a.get_state(), b.get_state()]
    b.close()
    a.close()
    for i, start in enumerate([dict(init_state=0), dict(init_state=3, eaug=EAug(magnitude=0.02), seed=5)]):
        alone = make("libero_object", 1, textures=False)
        assert not alone.shares_model
        alone.reset(**start)
        for t in range(15):
            alone.step(actions[i, t])
        np.testing.assert_array_equal(alone.get_state(), side_by_side[i])
        if i == 0:
            with pytest.raises(ValueError, match="same arguments"):
                make("libero_object", 1, like=alone)  # textures=True: another scene
        alone.close()
