"""A worker's memory (bench/memory.py): an env built without image textures simulates exactly the
same, refuses to render, and is refused for camera observations; handing back what a build
leaves behind is safe to call in any process."""

import numpy as np
import pytest

from envs.libero_env import make
from envs.workers import WorkerPool, release_build_memory


def test_textures_off_is_for_state_mode_only():
    with pytest.raises(ValueError, match="textures=False is for state-mode envs"):
        make("libero_object", 0, obs="rgb", textures=False)


@pytest.mark.slow
def test_an_env_without_textures_simulates_the_same_and_does_not_render():
    actions = np.random.default_rng(0).uniform(-1, 1, (25, 7))
    runs = []
    for textures in (True, False):
        env = make("libero_object", 0, textures=textures)
        obs = [env.reset(1)]
        obs += [env.step(a)[0] for a in actions]
        runs.append((obs, env.get_state()))
        if not textures:
            with pytest.raises(RuntimeError, match="built without textures"):
                env.first_frame(64)
        env.close()
    (obs_a, state_a), (obs_b, state_b) = runs
    assert np.array_equal(state_a, state_b)
    for a, b in zip(obs_a, obs_b):
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_release_build_memory_and_one_env_per_worker_by_default():
    import inspect

    release_build_memory()  # no env built: nothing to free, no error
    assert inspect.signature(WorkerPool.__init__).parameters["max_envs_per_worker"].default == 1
