"""Scripted experts: pure geometry helpers, and a few real episodes (one libero_object and one
libero_spatial task, two initial states each) that must succeed by LIBERO's own check."""

import math

import numpy as np
import pytest

from envs import experts
from envs.experts import R_DOWN, rot_error, rotz, wrap_half_turn


def test_rot_error_is_world_axis_angle():
    r = rotz(0.3) @ R_DOWN
    np.testing.assert_allclose(rot_error(r, R_DOWN), [0, 0, 0.3], atol=1e-9)
    np.testing.assert_allclose(rot_error(R_DOWN, R_DOWN), 0, atol=1e-12)


def test_wrap_half_turn_picks_the_nearest_equivalent_yaw():
    assert wrap_half_turn(math.pi, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert wrap_half_turn(3 * math.pi / 4, 0.0) == pytest.approx(-math.pi / 4)
    assert wrap_half_turn(0.1, math.pi) == pytest.approx(math.pi + 0.1)


def test_grasp_clearance_sees_an_obstacle_beside_the_hand():
    point = np.array([0.0, 0.0, 0.05])
    # a vertex 5 cm to the side along the fingers' closing axis, above the fingertips: inside the
    # open fingers' footprint (0.066 half-width) -> no clearance; across the fingers it is free
    along = experts.closing_axis(0.0) * 0.05
    v = np.array([[*along, 0.06]])
    assert experts.grasp_clearance(point, 0.0, [v]) == 0.0
    assert experts.grasp_clearance(point, math.pi / 2, [v]) > 0.0


@pytest.mark.slow
@pytest.mark.parametrize("suite,task", [("libero_object", 0), ("libero_spatial", 2)])
def test_expert_succeeds(suite, task):
    from envs.libero_env import make

    env = make(suite, task)
    try:
        for init in (0, 1):
            obs, actions, success, info = experts.run_expert_episode(env, init)
            assert success, f"{suite}/{task} init {init}: {info}"
            assert len(obs) == len(actions) == info["steps"]
            assert actions.shape[1] == 7 and np.all(np.abs(actions) <= 1.0)
    finally:
        env.close()


@pytest.mark.slow
def test_expert_is_deterministic():
    from envs.libero_env import make

    env = make("libero_object", 1)
    try:
        _, a1, s1, _ = experts.run_expert_episode(env, 3)
        _, a2, s2, _ = experts.run_expert_episode(env, 3)
    finally:
        env.close()
    assert s1 and s2
    np.testing.assert_array_equal(a1, a2)
