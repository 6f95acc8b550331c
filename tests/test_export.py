"""seil_core.export in the main env: each format's layout, the round trips store -> export -> import
-> store, the notes on what a format cannot hold, and the commands. The real readers (LeRobot,
robomimic, zarr 2 as diffusion_policy) open the same exports in tests/test_export_readers.py."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr
from _pools import committed_size_pool, rgb_pool
from typer.testing import CliRunner

from flows.cli import app
from seil_core.export import export_store, import_lerobot
from seil_core.export.common import provenance_row
from seil_core.store import StoreError, TrajectoryStore, import_replay_buffer


@pytest.fixture(scope="module")
def pool(tmp_path_factory) -> str:
    return committed_size_pool(tmp_path_factory.mktemp("pool") / "pool.zarr")


@pytest.fixture(scope="module")
def rgb(tmp_path_factory) -> str:
    return rgb_pool(tmp_path_factory.mktemp("rgb") / "rgb.zarr")


def same_images(x: np.ndarray, y: np.ndarray) -> None:
    """H.264 (yuv420p) frames: each decoded frame within 3 levels of its own on average (chroma
    subsampling moves single pixels at sharp colour edges by far more), and closer to its own
    frame than to the next one (no frame read from the wrong step)."""
    err = np.abs(x.astype(np.int16) - y).mean(axis=(1, 2, 3))
    assert err.max() <= 3, err.max()
    shifted = np.abs(x[1:].astype(np.int16) - y[:-1]).mean(axis=(1, 2, 3))
    assert (err[:-1] < shifted).all()


def same_arrays(a: TrajectoryStore, b: TrajectoryStore, video: bool = False) -> None:
    assert np.array_equal(a.episode_ends, b.episode_ends)
    assert a.keys == b.keys
    for k in a.keys:
        x, y = a.read_key(k), b.read_key(k)
        if video and x.dtype == np.uint8:
            same_images(x, y)
        else:
            assert np.array_equal(x, y), k


def test_replay_round_trip(pool, tmp_path):
    res = export_store(pool, "replay", tmp_path / "rb.zarr")
    src = TrajectoryStore.open(pool, "r")
    root = zarr.open_group(tmp_path / "rb.zarr", mode="r")
    assert root.metadata.zarr_format == 2  # diffusion_policy's zarr 2 reads it
    assert sorted(root["data"].array_keys()) == sorted(src.keys)
    assert root.attrs["seil"]["episodes"][12]["seed"] == src.meta(12).seed
    assert np.array_equal(root["meta/first_frame"][:], src.first_frames())
    back = import_replay_buffer(tmp_path / "rb.zarr", tmp_path / "back.zarr")
    same_arrays(src, back)
    assert res.episodes == 14 and any("attrs['seil']" in n for n in res.notes)


@pytest.mark.parametrize("which", ["pool", "rgb"])
def test_lerobot_round_trip(which, pool, rgb, tmp_path):
    path = pool if which == "pool" else rgb
    export_store(path, "lerobot", tmp_path / "lr")
    src = TrajectoryStore.open(path, "r")
    res = import_lerobot(tmp_path / "lr", tmp_path / "back.zarr")
    back = TrajectoryStore.open(tmp_path / "back.zarr", "r")
    same_arrays(src, back, video=True)
    for a, b in zip(src.metas(), back.metas()):
        assert a == b
    assert res.episodes == len(src)
    if which == "rgb":
        assert back.first_frame_shape == src.keys["agentview_rgb"][0]


def test_lerobot_layout(pool, rgb, tmp_path):
    export_store(pool, "lerobot", tmp_path / "lr")
    info = json.loads((tmp_path / "lr/meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20 and info["total_frames"] == 2977
    f = info["features"]
    assert f["observation.state"]["shape"] == [8] and f["action"]["shape"] == [7]
    assert f["observation.environment_state"]["shape"] == [16]
    tasks = pq.read_table(tmp_path / "lr/meta/tasks.parquet").to_pydict()
    assert len(tasks["task_index"]) == 10 and tasks["__index_level_0__"][0].startswith("pick up the")
    eps = pq.read_table(tmp_path / "lr/meta/episodes/chunk-000/file-000.parquet").to_pydict()
    src = TrajectoryStore.open(pool, "r")
    for name, v in provenance_row(src.meta(12)).items():
        got = eps[f"seil/{name}"][12]
        assert got == v or (isinstance(v, float) and np.isnan(v) and np.isnan(got)), name
    assert eps["seil/model"][12] == "round-000/policy:ema" and eps["seil/model"][0] == "scripted-expert"
    stats = json.loads((tmp_path / "lr/meta/stats.json").read_text())
    state = np.concatenate([src.read_key("ee_states"), src.read_key("gripper_states")], 1)
    assert np.allclose(stats["observation.state"]["mean"], state.mean(0), atol=1e-5)
    assert np.allclose(stats["observation.state"]["std"], state.std(0), atol=1e-5)
    assert stats["observation.state"]["count"] == [2977]

    export_store(rgb, "lerobot", tmp_path / "lr-rgb")
    info = json.loads((tmp_path / "lr-rgb/meta/info.json").read_text())
    assert info["features"]["observation.images.image"]["dtype"] == "video"
    assert (tmp_path / "lr-rgb/videos/observation.images.image2/chunk-000/file-000.mp4").is_file()


def test_lerobot_import_of_a_foreign_dataset(pool, tmp_path):
    """A LeRobot LIBERO dataset without SEIL's columns: expert demos of the task its instruction names."""
    export_store(pool, "lerobot", tmp_path / "lr")
    path = tmp_path / "lr/meta/episodes/chunk-000/file-000.parquet"
    t = pq.read_table(path)
    pq.write_table(t.drop_columns([c for c in t.column_names if c.startswith("seil/")]), path)
    res = import_lerobot(tmp_path / "lr", tmp_path / "back.zarr")
    back, src = TrajectoryStore.open(tmp_path / "back.zarr", "r"), TrajectoryStore.open(pool, "r")
    same_arrays(src, back)
    for a, b in zip(src.metas(), back.metas()):
        assert (b.task_index, b.task_name, b.instruction, b.source) == (
            a.task_index,
            a.task_name,
            a.instruction,
            "expert",
        )
        assert b.extra["suite"] == "libero_object" and b.extra["origin"] == "lerobot"
    assert any("expert demo" in n for n in res.notes)


def test_lerobot_import_refuses_other_versions(pool, tmp_path):
    export_store(pool, "lerobot", tmp_path / "lr")
    info = json.loads((tmp_path / "lr/meta/info.json").read_text())
    (tmp_path / "lr/meta/info.json").write_text(json.dumps(info | {"codebase_version": "v2.1"}))
    with pytest.raises(StoreError, match="codebase_version is 'v2.1'"):
        import_lerobot(tmp_path / "lr", tmp_path / "back.zarr")
    with pytest.raises(StoreError, match="no meta/info.json"):
        import_lerobot(tmp_path, tmp_path / "back.zarr")


def test_robomimic_layout(pool, tmp_path):
    res = export_store(pool, "robomimic", tmp_path / "p.hdf5")
    src = TrajectoryStore.open(pool, "r")
    with h5py.File(tmp_path / "p.hdf5", "r") as f:
        data = f["data"]
        assert len(data) == 14 and data.attrs["total"] == 2977
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["type"] == 1 and len(env_args["tasks"]) == 10
        for i, ep in enumerate(src.iter_episodes()):
            g = data[f"demo_{i}"]
            assert g.attrs["num_samples"] == len(ep) and g.attrs["source"] == ep.meta.source
            assert np.array_equal(g["actions"][:], ep.data["action"])
            for k in ("joint_states", "object_states", "ee_states", "gripper_states"):
                assert np.array_equal(g[f"obs/{k}"][:], ep.data[k])
                assert np.array_equal(g[f"next_obs/{k}"][:-1], ep.data[k][1:])
            assert g["rewards"][-1] == 1 and g["dones"][:].sum() == 1 and g["dones"][-1] == 1
            assert "states" not in g
        masks = {k: sorted(v.decode() for v in f[f"mask/{k}"][:]) for k in f["mask"]}
    assert len(masks["expert"]) == 10 and masks["base"] == ["demo_10", "demo_13"]
    assert masks["ema"] == ["demo_11", "demo_12"] and masks["task_0"] == ["demo_0", "demo_10"]
    assert masks["round_0"] == masks["success"] and len(masks["success"]) == 14
    assert any("demo/states is absent" in n for n in res.notes)


def test_export_refuses_unfinished_and_unknown(tmp_path):
    s = TrajectoryStore.create(tmp_path / "open.zarr")
    with pytest.raises(StoreError, match="not finished"):
        export_store(tmp_path / "open.zarr", "replay", tmp_path / "x.zarr")
    s.finalize()
    with pytest.raises(StoreError, match="no episodes"):
        export_store(tmp_path / "open.zarr", "replay", tmp_path / "x.zarr")
    with pytest.raises(ValueError, match="unknown export format"):
        export_store(tmp_path / "open.zarr", "tfrecord", tmp_path / "x")


def test_commands(rgb, tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["export", rgb, "--format", "lerobot", "--out", str(tmp_path / "lr")])
    assert res.exit_code == 0, res.output
    assert "exported 3 episodes" in res.output and "H.264" in res.output
    res = runner.invoke(app, ["import-lerobot", str(tmp_path / "lr"), "--out", str(tmp_path / "back.zarr")])
    assert res.exit_code == 0, res.output
    assert len(TrajectoryStore.open(tmp_path / "back.zarr", "r")) == 3
    res = runner.invoke(app, ["export", rgb, "--format", "parquet", "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "unknown export format" in res.output
    for command in ("export", "import-lerobot"):
        assert runner.invoke(app, [command, "--help"]).exit_code == 0


@pytest.mark.slow
def test_robomimic_states_are_re_simulated_and_restore_each_recorded_observation(tmp_path, monkeypatch):
    """`--states`: a real scripted demo (fresh placement) re-simulated from its recorded start and
    actions; resetting the env to demo/states[t] gives back the store's observation t, and a
    replay from another start is refused instead of written."""
    from envs.libero_env import make
    from seil_core.demos import generate_demos
    from seil_core.export import resim

    demos = tmp_path / "demos.zarr"
    generate_demos("libero_object", 1, demos, tasks=[0], workers=1, seed=3)
    store = TrajectoryStore.open(demos)
    ep = next(store.iter_episodes())
    out = tmp_path / "demos.hdf5"
    res = export_store(demos, "robomimic", out, states=True)
    assert any("re-simulated" in n for n in res.notes), res.notes
    with h5py.File(out) as f:
        states = f["data/demo_0/states"][()]
        deviation = float(f["data/demo_0"].attrs["states_max_obs_deviation"])
    assert 0 <= deviation <= resim.ATOL
    assert states.shape[0] == len(ep) and states.ndim == 2
    env = make("libero_object", 0, obs="state", textures=False)
    try:
        for t in (0, len(ep) // 2, len(ep) - 1):
            obs = env.reset_to(states[t])
            for k in ("joint_states", "ee_states", "gripper_states", "object_states"):
                # within the replay's recorded deviation (+ float32 rounding of a recomputed axis-angle)
                tol = deviation + 1e-6
                np.testing.assert_allclose(obs[k], ep.data[k][t], rtol=0, atol=tol, err_msg=f"{k} at step {t}")
    finally:
        env.close()

    real = resim.reset_args

    def elsewhere(meta, recording):
        args = real(meta, recording)
        return {**args, "placement": args["placement"] + 1}

    monkeypatch.setattr(resim, "reset_args", elsewhere)
    with pytest.raises(StoreError, match="start state is not the recorded one"):
        export_store(demos, "robomimic", tmp_path / "wrong.hdf5", states=True)
    assert not (tmp_path / "wrong.hdf5").exists()
