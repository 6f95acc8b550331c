"""The artifact root: run layout and path joining, locally and through an fsspec URL (memory://, the
offline stand-in for s3://: both go through zarr's FsspecStore)."""

from __future__ import annotations

import uuid

import fsspec
import numpy as np
import pytest
from conftest import assert_same_episode, make_episode

from seil_core.artifacts import ArtifactRoot
from seil_core.store import StoreError, concat, write_subset


@pytest.fixture
def memory_root():
    url = f"memory://seil-test-{uuid.uuid4().hex[:8]}"
    yield ArtifactRoot(url)
    fs = fsspec.filesystem("memory")
    if fs.exists(url):
        fs.rm(url, recursive=True)


def test_layout_and_joining():
    local = ArtifactRoot()
    assert local.url == "artifacts" and local.is_local
    assert local.round_dir("demo", 3) == "artifacts/runs/demo/round-003"
    assert local.path("runs", "demo/round-000", "pool.zarr") == "artifacts/runs/demo/round-000/pool.zarr"
    assert local.path(local.round_dir("demo", 1), "pool.zarr") == "artifacts/runs/demo/round-001/pool.zarr"
    s3 = ArtifactRoot("s3://bucket/seil/")  # no s3fs needed until the filesystem is used
    assert not s3.is_local and s3.url == "s3://bucket/seil"
    assert s3.run_dir("demo") == "s3://bucket/seil/runs/demo"
    assert s3.round_dir("demo", 12) == "s3://bucket/seil/runs/demo/round-012"
    assert ArtifactRoot("file:///tmp/x").round_dir("a", 0) == "/tmp/x/runs/a/round-000"
    for bad in ("", "../up", "a/b", ".hidden"):
        with pytest.raises(StoreError, match="run name"):
            local.run_dir(bad)
    with pytest.raises(StoreError, match="round must be"):
        local.round_dir("demo", -1)
    with pytest.raises(StoreError, match="bad path component"):
        local.path("runs", "..", "x")


def test_local_root_runs_and_stores(tmp_path):
    root = ArtifactRoot(tmp_path / "artifacts")
    s = root.create_store(root.round_dir("demo", 0), "rollouts-base.zarr")
    s.append(make_episode(0))
    s.finalize()
    root.makedirs("runs", "demo", "round-001")
    assert root.runs() == ["demo"] and root.rounds("demo") == [0, 1] and root.rounds("other") == []
    assert root.exists("runs/demo/round-000/rollouts-base.zarr")
    assert root.store("runs/demo/round-000/rollouts-base.zarr").verify()
    assert (tmp_path / "artifacts/runs/demo/round-000/rollouts-base.zarr/zarr.json").is_file()


def test_memory_url_root_goes_through_fsspec(memory_root, tmp_path):
    root = memory_root
    path = root.path(root.round_dir("demo", 0), "rollouts-ema.zarr")
    s = root.create_store(path)
    assert type(s._group.store).__name__ == "FsspecStore"
    s.append_many([make_episode(i) for i in range(3)])
    fp = s.finalize()
    r = root.store(path)
    assert len(r) == 3 and r.fingerprint == fp and r.verify()
    for i, ep in enumerate(r.iter_episodes()):
        assert_same_episode(ep, make_episode(i))
    with pytest.warns(UserWarning, match="trimmed"):  # a torn tail is trimmed through fsspec too
        a = root.create_store("runs/demo/round-000/torn.zarr")
        a.append(make_episode(0))
        a._meta["task_index"].resize((2,))
        root.store("runs/demo/round-000/torn.zarr", mode="a")
    sub = write_subset(r, [2, 0], root.path("runs/demo/round-000/selected.zarr"), round=1)
    pool = concat([sub, r], root.path("runs/demo/round-001/pool.zarr"))
    assert len(pool) == 5 and pool.verify() and pool.meta(0).provenance["store"] == path
    np.testing.assert_array_equal(pool.episode(4).data["action"], make_episode(2).data["action"])
    local = write_subset(pool, [0], tmp_path / "local.zarr")  # between roots as well
    assert local.meta(0).round == 1
    summary = pool.summary()
    assert summary["episodes"] == 5 and summary["bytes_on_disk"] > 0
    assert root.runs() == ["demo"] and root.rounds("demo") == [0, 1]
    with pytest.raises(StoreError, match="no such store"):
        root.store("runs/demo/missing.zarr")
