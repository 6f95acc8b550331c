"""Our exports opened by the real readers: LeRobot's LeRobotDataset, robomimic's SequenceDataset,
and zarr 2 the way diffusion_policy's ReplayBuffer opens a store. They run in the reader venv
(.venv-readers, made by scripts/setup-readers.sh, which scripts/test.sh runs): their pins conflict
with ours. Each reader is a script in tests/readers/ run as a subprocess; it writes what the
library returned to an .npz that the test compares with the store."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _pools import committed_size_pool, rgb_pool

from seil_core.export import export_store
from seil_core.store import TrajectoryStore

ROOT = Path(__file__).resolve().parents[1]
READERS = ROOT / "tests" / "readers"
VENV = Path(os.environ.get("SEIL_READERS_VENV", ROOT / ".venv-readers"))
PYTHON = VENV / "bin" / "python"

# scripts/test.sh makes the venv while the tests run: SEIL_READERS_SETUP names that set-up's log, and
# "<log>.rc" appears with its exit status when it ends. Waited for in the `readers` fixture, not here
# (waiting at import would hold up the collection of every other test).
SETUP_LOG = os.environ.get("SEIL_READERS_SETUP")
SETUP_WAIT_S = 1200
if not SETUP_LOG and not PYTHON.exists():
    reason = f"no reader venv at {VENV}: run `bash scripts/setup-readers.sh` (scripts/test.sh does)"
    if os.environ.get("CI"):
        raise RuntimeError(reason)  # CI's set-up makes it: its absence there is a failure, not a skip
    pytest.skip(reason, allow_module_level=True)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def readers() -> None:
    """The reader venv, once scripts/test.sh's set-up of it has ended (up to SETUP_WAIT_S); a failed
    set-up fails these tests with its log's end."""
    if not SETUP_LOG:
        return
    rc_file = Path(f"{SETUP_LOG}.rc")
    deadline = time.monotonic() + SETUP_WAIT_S
    while not rc_file.exists():
        if time.monotonic() > deadline:
            pytest.fail(f"the reader venv's set-up ({SETUP_LOG}) did not end within {SETUP_WAIT_S} s")
        time.sleep(2)
    rc = rc_file.read_text().strip()
    if rc != "0" or not PYTHON.exists():
        log = Path(SETUP_LOG).read_text(errors="replace")[-3000:] if Path(SETUP_LOG).exists() else ""
        pytest.fail(f"scripts/setup-readers.sh exited {rc} (log {SETUP_LOG}):\n{log}")


def read(script: str, src, *args, tmp_path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Run tests/readers/<script>.py on `src` in the reader venv: (its arrays, its JSON)."""
    out = tmp_path / f"{script}-{len(list(tmp_path.glob('*.npz')))}.npz"
    env = {
        **os.environ,
        "HF_HOME": str(tmp_path / "hf"),  # LeRobot's datasets cache, kept out of the user's home
        "HF_HUB_OFFLINE": "1",
        "OMP_NUM_THREADS": "1",
        "PYTHONPATH": str(READERS),
    }
    res = subprocess.run(
        [str(PYTHON), str(READERS / f"{script}.py"), str(src), str(out), *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    with np.load(out) as z:
        arrays = dict(z)
    return arrays, json.loads(Path(f"{out}.json").read_text())


@pytest.fixture(scope="module")
def pool(tmp_path_factory) -> str:
    return committed_size_pool(tmp_path_factory.mktemp("pool") / "pool.zarr")


@pytest.fixture(scope="module")
def rgb(tmp_path_factory) -> str:
    return rgb_pool(tmp_path_factory.mktemp("rgb") / "rgb.zarr")


def state_of(ep) -> np.ndarray:
    return np.concatenate([ep.data["ee_states"], ep.data["gripper_states"]], axis=1)


def test_lerobot_dataset_opens_the_pool(pool, tmp_path):
    export_store(pool, "lerobot", tmp_path / "lr")
    store = TrajectoryStore.open(pool, "r")
    last = len(store) - 1
    got, info = read("read_lerobot", tmp_path / "lr", 0, last, tmp_path=tmp_path)
    assert info["dataset_version"] == "v3.0" and info["codebase_version"] == "v3.0" and info["fps"] == 20
    assert info["num_episodes"] == 14 and info["num_frames"] == store.n_steps
    assert info["episode_lengths"] == [m.length for m in store.metas()]
    assert info["tasks"] == list(
        dict.fromkeys(m.instruction for m in sorted(store.metas(), key=lambda m: m.task_index))
    )
    assert {"observation.state", "action", "observation.environment_state"} <= set(info["stats_keys"])
    for e in (0, last):
        ep = store.episode(e)
        assert np.array_equal(got[f"{e}/observation.state"], state_of(ep))
        assert np.array_equal(got[f"{e}/action"], ep.data["action"])
        assert np.array_equal(got[f"{e}/observation.states.joint_state"], ep.data["joint_states"])
        assert np.array_equal(got[f"{e}/observation.environment_state"], ep.data["object_states"])
        assert np.array_equal(got[f"{e}/frame_index"], np.arange(len(ep)))
        assert np.allclose(got[f"{e}/timestamp"], np.arange(len(ep)) / 20)
        assert set(got[f"{e}/task"]) == {ep.meta.instruction}


def test_lerobot_dataset_decodes_the_videos(rgb, tmp_path):
    export_store(rgb, "lerobot", tmp_path / "lr")
    store = TrajectoryStore.open(rgb, "r")
    got, info = read("read_lerobot", tmp_path / "lr", 0, 1, 2, tmp_path=tmp_path)
    assert info["camera_keys"] == ["observation.images.image", "observation.images.image2"]
    for e in range(3):
        ep = store.episode(e)
        for name, key in (("image", "agentview_rgb"), ("image2", "eye_in_hand_rgb")):
            frames = got[f"{e}/observation.images.{name}"]  # (T, 3, H, W) float in [0, 1]
            decoded = np.round(frames.transpose(0, 2, 3, 1) * 255).astype(np.int16)
            err = np.abs(decoded - ep.data[key]).mean(axis=(1, 2, 3))
            assert err.max() <= 3, (e, name, err.max())
            wrong_step = np.abs(decoded[:-1] - ep.data[key][1:]).mean(axis=(1, 2, 3))
            assert (err[:-1] < wrong_step).all()  # each frame is its own step's
        assert np.array_equal(got[f"{e}/observation.state"], state_of(ep))


@pytest.mark.parametrize("which", ["pool", "rgb"])
def test_robomimic_sequence_dataset_opens_the_pool(which, pool, rgb, tmp_path):
    path = pool if which == "pool" else rgb
    export_store(path, "robomimic", tmp_path / "p.hdf5")
    store = TrajectoryStore.open(path, "r")
    low_dim = sorted(k for k, (s, d) in store.keys.items() if k != "action" and d != np.uint8)
    cams = sorted(k for k, (s, d) in store.keys.items() if d == np.uint8)
    got, info = read(
        "read_robomimic", tmp_path / "p.hdf5", "-", ",".join(low_dim), ",".join(cams) or "-", tmp_path=tmp_path
    )
    assert info["demos"] == [f"demo_{i}" for i in range(len(store))] and info["n_samples"] == store.n_steps
    for i, ep in enumerate(store.iter_episodes()):
        d = f"demo_{i}"
        assert np.array_equal(got[f"{d}/actions"], ep.data["action"])
        for k in low_dim:
            assert np.array_equal(got[f"{d}/obs/{k}"], ep.data[k])
            assert np.array_equal(got[f"{d}/next_obs/{k}"][:-1], ep.data[k][1:])
        for k in cams:  # (T, H, W, 3) as stored: robomimic turns them to (3, H, W) floats in the model's input
            assert np.array_equal(got[f"{d}/obs/{k}"], ep.data[k])
        assert got[f"{d}/rewards"][-1] == float(ep.meta.success) and got[f"{d}/dones"][-1] == 1
    if which == "pool":
        experts, _ = read("read_robomimic", tmp_path / "p.hdf5", "expert", "joint_states", "-", tmp_path=tmp_path)
        assert sorted({k.split("/")[0] for k in experts}) == sorted(f"demo_{i}" for i in store.select(source="expert"))


def test_diffusion_policy_replay_buffer_opens_the_pool(pool, tmp_path):
    export_store(pool, "replay", tmp_path / "rb.zarr")
    store = TrajectoryStore.open(pool, "r")
    got, info = read("read_replay", tmp_path / "rb.zarr", tmp_path=tmp_path)
    assert info["zarr"].startswith("2.") and info["episode_ends"] == store.episode_ends.tolist()
    assert info["keys"] == sorted(store.keys)
    for i, ep in enumerate(store.iter_episodes()):
        for k, x in ep.data.items():
            assert np.array_equal(got[f"{i}/{k}"], x), (i, k)


def test_reader_venv_is_apart():
    """The readers' pins differ from ours: that is why they have a venv of their own."""
    out = subprocess.run(
        [str(PYTHON), "-c", "import numpy, zarr, lerobot; print(numpy.__version__, zarr.__version__)"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert out[1].startswith("2.") and not sys.modules["zarr"].__version__.startswith("2.")
