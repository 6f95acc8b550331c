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


def gl_libraries(env, job):
    """Worker episode: a few steps, then which GL libraries and modules this process holds."""
    env.reset(0)
    for _ in range(3):
        env.step(np.zeros(7))
    import sys

    with open("/proc/self/maps") as f:
        maps = f.read()
    libs = sorted({name for name in ("libEGL", "libLLVM", "libGLX", "swrast_dri") if name in maps})
    return libs, "mujoco.egl" in sys.modules, "OpenGL" in sys.modules, env.get_state()


@pytest.mark.slow
def test_a_pool_that_never_renders_loads_no_gl_and_simulates_the_same():
    """NO_GL (what seil_core.evaluate gives a pool whose episodes never render): the worker maps no
    EGL / Mesa library and imports no GL module, and simulates bit for bit as a worker with EGL."""
    from envs.workers import NO_GL, Job

    out = {}
    for gl in ("egl", NO_GL):
        with WorkerPool(1, gl_libraries, mujoco_gl=gl, timeout_s=300) as pool:
            (r,) = pool.run([Job("libero_object", 0, textures=False)])
        assert r.ok, r.error
        out[gl] = r.value
    assert out[NO_GL][:3] == ([], False, False)
    assert "libEGL" in out["egl"][0] and out["egl"][1]  # what the switch removes
    np.testing.assert_array_equal(out[NO_GL][3], out["egl"][3])
