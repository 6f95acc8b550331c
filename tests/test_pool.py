"""The pool grows by the selected episodes, never takes one twice, and keeps their provenance."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from seil_core.pool import merge
from seil_core.store import Episode, EpisodeMeta, StoreError, TrajectoryStore, write_subset


def _store(path, n: int, *, source: str, round: int, success: bool = True, key: str = "action") -> TrajectoryStore:
    store = TrajectoryStore.create(path)
    for i in range(n):
        meta = EpisodeMeta(
            task_index=i % 2,
            task_name=f"task-{i % 2}",
            instruction="",
            source=source,
            round=round,
            init_state_index=i,
            eaug_offsets={"bowl": [0.01 * i, -0.02]},
            seed=100 + i,
            success=success,
        )
        data = {key: np.full((3 + i, 7), i + 10 * round, np.float32)}
        store.append(Episode(data=data, meta=meta, first_frame=np.full((8, 8, 3), i, np.uint8)))
    if source != "expert":
        store.set_confidence(range(n), [0.1 * (i + 1) for i in range(n)])
    store.finalize()
    return TrajectoryStore.open(path)


@pytest.fixture
def stores(tmp_path):
    experts = _store(tmp_path / "experts.zarr", 3, source="expert", round=0)
    recorded = _store(tmp_path / "recorded.zarr", 6, source="ema", round=1)
    return experts, recorded


def test_merge_grows_and_keeps_provenance(stores, tmp_path):
    experts, recorded = stores
    selected = write_subset(recorded, [4, 0, 2], tmp_path / "selected.zarr")  # what `seil select` writes
    pool1 = merge(experts.path, selected.path, tmp_path / "pool1.zarr")
    metas = pool1.metas()
    assert len(pool1) == 6
    assert [m.source for m in metas] == ["expert"] * 3 + ["ema"] * 3
    for m, i in zip(metas[3:], [4, 0, 2]):
        want = recorded.meta(i)
        assert m.provenance == {"store": recorded.path, "fingerprint": recorded.fingerprint, "episode": i}
        assert (m.round, m.confidence, m.init_state_index, m.eaug_offsets, m.seed) == (
            1,
            want.confidence,
            i,
            want.eaug_offsets,
            want.seed,
        )
        np.testing.assert_array_equal(
            pool1.episode(3 + [4, 0, 2].index(i)).data["action"], recorded.episode(i).data["action"]
        )
    assert all(m.provenance["fingerprint"] == experts.fingerprint for m in metas[:3])


def test_an_episode_never_enters_twice(stores, tmp_path):
    experts, recorded = stores
    pool1 = merge(experts.path, write_subset(recorded, [0, 2], tmp_path / "s1.zarr").path, tmp_path / "pool1.zarr")
    again = merge(pool1.path, write_subset(recorded, [2, 0], tmp_path / "s1b.zarr").path, tmp_path / "again.zarr")
    assert len(again) == 5
    # overlapping selection (2 is in, 3 is new), and an add that repeats an episode within itself
    pool2 = merge(pool1.path, write_subset(recorded, [2, 3, 3], tmp_path / "s2.zarr").path, tmp_path / "pool2.zarr")
    assert len(pool2) == 6
    assert [m.provenance["episode"] for m in pool2.metas()[3:]] == [0, 2, 3]
    # the expert demos are already in: their identity survives the copies
    assert len(merge(pool2.path, experts.path, tmp_path / "pool3.zarr")) == 6
    # an add without provenance is identified by its own fingerprint; once in, it stays identified
    fresh = _store(tmp_path / "fresh.zarr", 2, source="base", round=2)
    pool4 = merge(pool2.path, fresh.path, tmp_path / "pool4.zarr")
    assert len(pool4) == 8
    assert len(merge(pool4.path, fresh.path, tmp_path / "pool5.zarr")) == 8


def test_errors(stores, tmp_path):
    experts, recorded = stores
    failed = _store(tmp_path / "failed.zarr", 2, source="base", round=1, success=False)
    with pytest.raises(StoreError, match="not a success"):
        merge(experts.path, failed.path, tmp_path / "p.zarr")
    other_keys = _store(tmp_path / "other.zarr", 2, source="base", round=1, key="action")
    with_extra = TrajectoryStore.create(tmp_path / "extra.zarr")
    ep = other_keys.episode(0)
    ep.data["joint_states"] = np.zeros((len(ep), 7), np.float32)
    with_extra.append(ep)
    with_extra.finalize()
    with pytest.raises(StoreError, match="cannot concatenate"):
        merge(experts.path, with_extra.path, tmp_path / "p.zarr")
    with pytest.raises(StoreError, match="is also an input"):
        merge(experts.path, recorded.path, experts.path)
    with pytest.raises(StoreError, match="no such store"):
        merge(experts.path, tmp_path / "missing.zarr", tmp_path / "p.zarr")
    assert not (tmp_path / "p.zarr").exists()


def test_cli(stores, tmp_path):
    from flows.cli import app

    experts, recorded = stores
    runner = CliRunner()
    r = runner.invoke(
        app, ["pool", "merge", "--pool", experts.path, "--add", recorded.path, "--out", str(tmp_path / "pool.zarr")]
    )
    assert r.exit_code == 0, r.output
    assert "3 + 6 new (0 already in the pool) = 9 episodes" in r.output
    r = runner.invoke(
        app,
        [
            "pool",
            "merge",
            "--pool",
            str(tmp_path / "pool.zarr"),
            "--add",
            recorded.path,
            "--out",
            str(tmp_path / "pool2.zarr"),
        ],
    )
    assert "9 + 0 new (6 already in the pool) = 9 episodes" in r.output
    r = runner.invoke(
        app,
        [
            "pool",
            "merge",
            "--pool",
            experts.path,
            "--add",
            str(tmp_path / "nope.zarr"),
            "--out",
            str(tmp_path / "pool3.zarr"),
        ],
    )
    assert r.exit_code == 2 and r.output.startswith("error:") and r.output.strip().count("\n") == 0
