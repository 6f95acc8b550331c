"""envs.model_cache: compiled scenes served from disk simulate bit for bit as compiled ones; a
damaged, stale or foreign file is never used; the folder keeps to its size limit; `off` caches
nothing."""

from __future__ import annotations

import os
import struct
import time

import mujoco
import numpy as np
import pytest

from envs import model_cache

XML = """<mujoco><asset><mesh name="m" file="{mesh}"/></asset><worldbody>
<body pos="0 0 1"><freejoint/><geom type="mesh" mesh="m" mass="{mass}"/></body>
<geom type="plane" size="1 1 .1"/></worldbody></mujoco>"""


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "models"
    monkeypatch.setenv("SEIL_MODEL_CACHE", str(folder))
    monkeypatch.delenv("SEIL_MODEL_CACHE_GB", raising=False)
    return folder


@pytest.fixture
def xml(tmp_path):
    mesh = tmp_path / "box.stl"
    _write_box(mesh)
    return lambda mass=1.0: XML.format(mesh=mesh, mass=mass)


def _write_box(path, scale=0.1):
    """A binary STL cube (12 triangles)."""
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float32) * scale
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1)]
    faces += [(2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    out = bytearray(80) + struct.pack("<I", len(faces))
    for f in faces:
        out += struct.pack("<12fH", 0, 0, 0, *v[list(f)].ravel(), 0)
    path.write_bytes(bytes(out))


def _roll(model, steps=200):
    data = mujoco.MjData(model)
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return np.concatenate([data.qpos, data.qvel])


def test_a_cached_model_is_the_compiled_one(cache, xml):
    first = model_cache.compile_model(xml())
    [path] = cache.glob("*.mjb")
    second = model_cache.compile_model(xml())  # from the file
    assert second.nmesh == 1 and second.nbody == first.nbody
    np.testing.assert_array_equal(_roll(second), _roll(mujoco.MjModel.from_xml_string(xml())))
    assert list(cache.glob("*.mjb")) == [path]
    model_cache.compile_model(xml(mass=2.0))  # another text, another file
    assert len(list(cache.glob("*.mjb"))) == 2


def test_a_damaged_or_truncated_file_is_never_used(cache, xml, monkeypatch):
    model_cache.compile_model(xml())
    [path] = cache.glob("*.mjb")
    good = path.read_bytes()
    loads = []
    real = mujoco.MjModel.from_binary_path
    monkeypatch.setattr(mujoco.MjModel, "from_binary_path", lambda *a: loads.append(1) or real(*a))
    for damaged in (good[: len(good) // 2], good[:-1] + bytes([good[-1] ^ 1]), b"not a model"):
        path.write_bytes(damaged)
        model = model_cache.compile_model(xml())  # compiled again, the file replaced
        np.testing.assert_array_equal(_roll(model), _roll(mujoco.MjModel.from_xml_string(xml())))
        assert path.read_bytes() == good
    assert loads == []  # no damaged bytes ever reached MuJoCo's loader
    model_cache.compile_model(xml())
    assert loads == [1]  # the intact file did


def test_the_key_follows_the_files_the_xml_names_and_mujocos_version(xml, tmp_path, monkeypatch):
    key = model_cache.model_key(xml())
    assert model_cache.model_key(xml()) == key
    mesh = tmp_path / "box.stl"
    _write_box(mesh, scale=0.2)  # the same name, new contents
    os.utime(mesh, ns=(time.time_ns(), time.time_ns() + 10**9))
    assert model_cache.model_key(xml()) != key
    key = model_cache.model_key(xml())
    monkeypatch.setattr(mujoco, "__version__", "0.0.0")
    assert model_cache.model_key(xml()) != key


def test_the_folder_keeps_to_its_size_limit_least_recently_used_first(cache, xml, monkeypatch):
    for mass in (1.0, 2.0, 3.0):
        model_cache.compile_model(xml(mass))
    files = {p: p.stat().st_size for p in cache.glob("*.mjb")}
    assert len(files) == 3
    oldest = min(files, key=lambda p: p.stat().st_mtime_ns)
    for i, p in enumerate(sorted(files, key=lambda p: p.stat().st_mtime_ns)):
        os.utime(p, (1000 + i, 1000 + i))  # distinct ages, `oldest` first
    monkeypatch.setenv("SEIL_MODEL_CACHE_GB", str(2.5 * max(files.values()) / 2**30))
    model_cache.compile_model(xml(4.0))
    left = set(cache.glob("*.mjb"))
    assert len(left) == 2 and oldest not in left


def test_off_compiles_every_time_and_writes_nothing(tmp_path, xml, monkeypatch):
    monkeypatch.setenv("SEIL_MODEL_CACHE", "off")
    assert model_cache.cache_dir() is None
    model_cache.compile_model(xml())
    assert not list(tmp_path.rglob("*.mjb"))


@pytest.mark.slow
def test_a_libero_env_built_from_the_cache_steps_as_a_compiled_one(cache, monkeypatch):
    from envs.libero_env import make

    actions = np.random.default_rng(0).uniform(-1, 1, (20, 7))

    def states():
        env = make("libero_object", 0, textures=False)
        env.reset(0)
        out = [env.get_state()]
        for a in actions:
            env.step(a)
            out.append(env.get_state())
        env.close()
        return np.array(out)

    monkeypatch.setenv("SEIL_MODEL_CACHE", "off")
    compiled = states()
    monkeypatch.setenv("SEIL_MODEL_CACHE", str(cache))
    states()  # compiles and saves
    assert len(list(cache.glob("*.mjb"))) == 1
    cached = states()  # loads
    np.testing.assert_array_equal(cached, compiled)
