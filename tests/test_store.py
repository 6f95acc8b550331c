"""The trajectory store: layout, round trips, subsets and concatenation, fingerprints, torn tails,
bad input, the ReplayBuffer import and the CLI."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import zarr
from conftest import assert_same_episode, make_episode
from typer.testing import CliRunner

from seil_core.store import (
    FORMAT_VERSION,
    Episode,
    StoreError,
    TrajectoryStore,
    atomic_output,
    concat,
    import_replay_buffer,
    open_checked,
    write_subset,
)


def filled(path, n=6, **kw) -> TrajectoryStore:
    s = TrajectoryStore.create(path)
    for i in range(n):
        assert s.append(make_episode(i, **kw)) == i
    return s


def test_round_trip_layout_and_filters(tmp_path):
    s = filled(tmp_path / "a.zarr")
    lengths = [len(make_episode(i)) for i in range(6)]
    assert len(s) == 6 and s.n_steps == sum(lengths)
    assert s.keys == {
        "action": ((7,), np.dtype("float32")),
        "joint_states": ((7,), np.dtype("float32")),
        "agentview_rgb": ((16, 16, 3), np.dtype("uint8")),
    }
    r = TrajectoryStore.open(tmp_path / "a.zarr")
    for i, ep in enumerate(r.iter_episodes()):
        assert_same_episode(ep, make_episode(i))
    assert_same_episode(r.episode(-1), make_episode(5))
    assert [m.length for m in r.metas()] == lengths
    np.testing.assert_array_equal(r.episode_ends, np.cumsum(lengths))
    assert r.meta(4).seed == 4 and r.meta(0).confidence is None and r.meta(0).eaug_offsets == {"bowl": [0.0, -0.02]}
    assert r.select(task=1) == [1, 4] and r.select(task="task-2") == [2, 5]
    assert r.select(source="ema", success=True) == [2, 5] and r.select(round=1, success=False) == []
    assert [i for i, _ in zip([3, 1], r.iter_episodes([3, 1]))] == [3, 1]
    np.testing.assert_array_equal(
        r.read_key("action"), np.concatenate([make_episode(i).data["action"] for i in range(6)])
    )

    g = zarr.open_group(str(tmp_path / "a.zarr"), mode="r")
    assert g.attrs["format"] == "seil-trajectories" and g.attrs["format_version"] == FORMAT_VERSION
    img, act = g["data/agentview_rgb"], g["data/action"]
    assert img.chunks == (1365, 16, 16, 3) and act.chunks[1:] == (7,) and act.chunks[0] >= 100
    blosc = [c for c in img.compressors if type(c).__name__ == "BloscCodec"][0]
    assert (blosc.cname.value, blosc.clevel, blosc.shuffle.value) == ("zstd", 3, "noshuffle")
    assert [c for c in act.compressors if type(c).__name__ == "BloscCodec"][0].shuffle.value == "shuffle"
    assert g["meta/episode_ends"].dtype == np.int64 and g["meta/first_frame"].shape == (6, 16, 16, 3)


def test_append_many_is_all_or_nothing(tmp_path):
    s = filled(tmp_path / "a.zarr", n=2)
    bad = make_episode(3)
    bad.data["action"][2, 1] = np.nan
    with pytest.raises(StoreError, match=r"episode 3 .*'action'.*step 2"):
        s.append_many([make_episode(2), bad])
    assert len(s) == 2
    assert s.append_many([make_episode(2), make_episode(3)]) == [2, 3]
    assert_same_episode(TrajectoryStore.open(s.path).episode(3), make_episode(3))


def test_finalize_fingerprint_verify(tmp_path):
    s = filled(tmp_path / "a.zarr", n=3)
    assert s.fingerprint is None and not s.verify()
    fp = s.finalize()
    assert fp.startswith("sha256:") and s.finalize() == fp
    r = open_checked(s.path, fp)
    assert r.verify() and r.fingerprint == fp
    with pytest.raises(StoreError, match="finalized"):
        s.append(make_episode(3))
    chunk = next((tmp_path / "a.zarr/data/action/c").rglob("*"))
    while chunk.is_dir():
        chunk = next(chunk.iterdir())
    chunk.write_bytes(chunk.read_bytes()[:-1] + b"\0")
    assert not TrajectoryStore.open(s.path).verify()
    with pytest.raises(StoreError, match="damaged store: data/action chunk 0 .* is altered"):
        open_checked(s.path, fp)
    with pytest.raises(StoreError, match="expected sha256:0"):
        open_checked(s.path, "sha256:0")


def test_set_confidence_refingerprints(tmp_path):
    s = filled(tmp_path / "a.zarr", n=4)
    s.set_confidence([1, 3], [0.25, 0.5])
    assert [m.confidence for m in TrajectoryStore.open(s.path).metas()] == [None, 0.25, None, 0.5]
    fp = s.finalize()
    s.set_confidence([0], [0.75])
    assert s.fingerprint not in (None, fp) and TrajectoryStore.open(s.path).verify()
    with pytest.raises(StoreError, match="finite"):
        s.set_confidence([0], [float("nan")])
    with pytest.raises(StoreError, match="read-only"):
        TrajectoryStore.open(s.path).set_confidence([0], [0.1])


def test_subset_and_concat_keep_provenance(tmp_path):
    src = filled(tmp_path / "a.zarr", n=5)
    fp = src.finalize()
    sub = write_subset(src, [4, 1], tmp_path / "sub.zarr", round=3, confidence=[0.9, 0.1])
    assert len(sub) == 2 and sub.verify()
    want = make_episode(4)
    want.meta = want.meta.model_copy(update={"round": 3})
    assert_same_episode(sub.episode(0), want)
    assert [m.confidence for m in sub.metas()] == [0.9, 0.1]
    assert sub.meta(1).provenance == {"store": src.path, "fingerprint": fp, "episode": 1}
    # a copy of a copy still points at where the episode was first recorded
    both = concat([sub, src], tmp_path / "pool.zarr")
    assert len(both) == 7 and both.verify()
    assert both.meta(1).provenance["episode"] == 1 and both.meta(2).provenance == {
        "store": src.path,
        "fingerprint": fp,
        "episode": 0,
    }
    for j, i in enumerate([4, 1, 0, 1, 2, 3, 4]):
        np.testing.assert_array_equal(both.episode(j).data["agentview_rgb"], make_episode(i).data["agentview_rgb"])
    assert not list(tmp_path.glob(".*tmp-*"))


def test_write_once_outputs_refuse_bad_requests_and_leave_nothing(tmp_path):
    src = filled(tmp_path / "a.zarr", n=3)
    src.finalize()
    old = write_subset(src, [0], tmp_path / "out.zarr").fingerprint
    with pytest.raises(StoreError, match="is also an input"):
        write_subset(src, [0], tmp_path / "a.zarr")
    with pytest.raises(StoreError, match="unknown metadata field"):
        write_subset(src, [0], tmp_path / "out.zarr", colour="red")
    with pytest.raises(StoreError, match=r"out.zarr: episode 1 .*invalid metadata"):
        write_subset(src, [0, 1], tmp_path / "out.zarr", source=["base", "teacher"])
    assert TrajectoryStore.open(tmp_path / "out.zarr").fingerprint == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zarr", "out.zarr"]
    other = TrajectoryStore.create(tmp_path / "b.zarr")
    other.append(Episode(data={"action": np.zeros((3, 2), np.float32)}, meta=make_episode(0).meta))
    with pytest.raises(StoreError, match=r"cannot concatenate .*b.zarr.*action \(2,\) float32"):
        concat([src, other], tmp_path / "c.zarr")
    assert not (tmp_path / "c.zarr").exists()
    with pytest.raises(RuntimeError), atomic_output(tmp_path / "x.zarr") as tmp:
        Path(tmp).mkdir()
        raise RuntimeError("stage failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zarr", "b.zarr", "out.zarr"]


def _bad(s: TrajectoryStore, ep: Episode, match: str) -> None:
    n, steps = len(s), s.n_steps
    with pytest.raises(StoreError, match=match):
        s.append(ep)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing half-written: reopening trims nothing
        again = TrajectoryStore.open(s.path, "a")
    assert (len(s), s.n_steps, len(again), again.n_steps) == (n, steps, n, steps)


def test_bad_episodes_are_refused_naming_key_and_episode(tmp_path):
    s = filled(tmp_path / "a.zarr", n=2)
    base = make_episode(2)
    e = make_episode(2)
    e.data["gripper"] = np.zeros((len(e), 2), np.float32)
    _bad(s, e, r"a.zarr: episode 2 .*keys differ.*unexpected \['gripper'\]")
    e = make_episode(2)
    del e.data["joint_states"]
    _bad(s, e, r"missing \['joint_states'\]")
    e = make_episode(2)
    e.data["joint_states"] = e.data["joint_states"][:, :6]
    _bad(s, e, r"'joint_states' has per-step shape \(6,\).*store holds shape \(7,\)")
    e = make_episode(2)
    e.data["action"] = e.data["action"].astype(np.float64)
    _bad(s, e, r"'action' .*dtype float64.*dtype float32")
    _bad(s, make_episode(2, T=0, frame=False), r"episode 2 .*empty episode \(T=0\)")
    e = make_episode(2)
    e.data["action"] = e.data["action"][:-1]
    _bad(s, e, "different lengths")
    e = make_episode(2)
    e.data["action"][3, 0] = np.inf
    _bad(s, e, r"'action' has non-finite values .* at step 3")
    e = make_episode(2)
    e.data["joint_states"][0, 0] = np.nan
    _bad(s, e, r"'joint_states' has non-finite values .* at step 0")
    _bad(
        s,
        Episode(data=base.data, meta=base.meta, first_frame=np.zeros((8, 8, 3), np.uint8)),
        r"first_frame has shape \(8, 8, 3\).*expected \(16, 16, 3\) uint8",
    )
    _bad(s, Episode(data=base.data, meta=base.meta, first_frame=np.zeros((16, 16, 3), np.float32)), "first_frame")
    _bad(s, make_episode(2, frame=False), "first frame for every episode")
    _bad(s, Episode(data=base.data, meta={**base.meta.model_dump(), "source": "teacher"}), "invalid metadata")
    s.finalize()
    _bad(s, base, "is finalized")
    with pytest.raises(StoreError, match="read-only"):
        TrajectoryStore.open(s.path).append(base)
    no_frames = filled(tmp_path / "b.zarr", n=1, frame=False)
    _bad(no_frames, make_episode(1), "has no first frames")


def test_first_frames_fixed_at_create(tmp_path):
    s = TrajectoryStore.create(tmp_path / "a.zarr", first_frame_shape=(16, 16))
    assert s.first_frame_shape == (16, 16, 3)
    _bad(s, make_episode(0, frame=False), "first frame for every episode")
    s.append(make_episode(0))


def test_paths_that_are_no_store(tmp_path):
    with pytest.raises(StoreError, match=r"missing.zarr: no such store"):
        TrajectoryStore.open(tmp_path / "missing.zarr")
    (tmp_path / "empty").mkdir()
    with pytest.raises(StoreError, match=r"empty: not a Zarr store"):
        TrajectoryStore.open(tmp_path / "empty")
    zarr.open_group(str(tmp_path / "v2.zarr"), mode="w", zarr_format=2)
    with pytest.raises(StoreError, match=r"v2.zarr: is a Zarr v2 group"):
        TrajectoryStore.open(tmp_path / "v2.zarr")
    zarr.open_group(str(tmp_path / "other.zarr"), mode="w").attrs["format"] = "something-else"
    with pytest.raises(StoreError, match=r"other.zarr: not a seil-trajectories store .*'something-else'"):
        TrajectoryStore.open(tmp_path / "other.zarr")
    TrajectoryStore.create(tmp_path / "v9.zarr")
    zarr.open_group(str(tmp_path / "v9.zarr"), mode="r+").attrs["format_version"] = 9
    with pytest.raises(StoreError, match=r"v9.zarr: format_version 9"):
        TrajectoryStore.open(tmp_path / "v9.zarr")
    with pytest.raises(StoreError, match="already exists"):
        TrajectoryStore.create(tmp_path / "v9.zarr")
    assert len(TrajectoryStore.create(tmp_path / "v9.zarr", overwrite=True)) == 0


def _tear(path: Path, steps: int, episode_end: int | None) -> None:
    """What a kill mid-append leaves: data grown (garbage), metadata one row longer, maybe a trailing 0."""
    g = zarr.open_group(str(path), mode="r+")
    for k in g["data"].array_keys():
        a = g[f"data/{k}"]
        a.resize((a.shape[0] + steps, *a.shape[1:]))
        a[-steps:] = 1
    for k in g["meta"].array_keys():
        if k != "episode_ends":
            a = g[f"meta/{k}"]
            a.resize((a.shape[0] + 1, *a.shape[1:]))
    if episode_end is not None:
        e = g["meta/episode_ends"]
        e.resize((e.shape[0] + 1,))
        e[-1:] = np.array([episode_end])


@pytest.mark.parametrize("end", [None, 0, 10**9])
def test_torn_tail_is_trimmed_on_open(tmp_path, end):
    s = filled(tmp_path / "a.zarr", n=3)
    steps = s.n_steps
    _tear(tmp_path / "a.zarr", 17, end)
    r = TrajectoryStore.open(tmp_path / "a.zarr")  # read-only: shows the committed prefix, changes nothing
    assert (len(r), r.n_steps) == (3, steps)
    assert_same_episode(r.episode(2), make_episode(2))
    with pytest.warns(UserWarning, match=r"a.zarr: trimmed .* 1 uncommitted episode\(s\) and 17 step\(s\)"):
        a = TrajectoryStore.open(tmp_path / "a.zarr", "a")
    assert zarr.open_group(str(tmp_path / "a.zarr"), mode="r")["data/action"].shape[0] == steps
    a.append(make_episode(3))
    for i, ep in enumerate(TrajectoryStore.open(tmp_path / "a.zarr").iter_episodes()):
        assert_same_episode(ep, make_episode(i))


def test_interrupted_append_in_process_recovers(tmp_path, monkeypatch):
    from seil_core.store import trajectories as store_mod  # the module whose _append_rows the class calls

    s = filled(tmp_path / "a.zarr", n=2)
    real, calls = store_mod._append_rows, []

    def dies_before_commit(rows):
        calls.append(len(rows))
        if len(calls) == 2:
            real(rows)
            raise KeyboardInterrupt
        real(rows)

    monkeypatch.setattr(store_mod, "_append_rows", dies_before_commit)
    with pytest.raises(KeyboardInterrupt), pytest.warns(UserWarning, match="1 uncommitted episode"):
        s.append(make_episode(2))
    monkeypatch.setattr(store_mod, "_append_rows", real)
    assert len(s) == 2
    s.append(make_episode(2))
    assert [len(ep) for ep in TrajectoryStore.open(s.path).iter_episodes()] == [len(make_episode(i)) for i in range(3)]


def test_torn_first_append_does_not_fix_the_keys(tmp_path):
    s = TrajectoryStore.create(tmp_path / "a.zarr")
    s._start_schema({"action": np.zeros((1, 3), np.float32)}, np.zeros((4, 4, 3), np.uint8))  # then killed
    assert TrajectoryStore.open(s.path).keys == {}
    a = TrajectoryStore.open(s.path, "a")
    a.append(make_episode(0))
    assert TrajectoryStore.open(s.path).keys["action"] == ((7,), np.dtype("float32"))


def test_chunk_rewrites_are_atomic(tmp_path, monkeypatch):
    """An append that starts mid-chunk rewrites a chunk holding earlier episodes. zarr's LocalStore
    writes a temporary file and renames it; a write cut short before the rename leaves the old chunk."""
    s = filled(tmp_path / "a.zarr", n=2)
    chunk = tmp_path / "a.zarr/data/action/c/0/0"
    before = chunk.read_bytes()
    real_replace, state = os.replace, {"armed": True}

    def killed_before_rename(src, dst, *a, **k):
        if state["armed"] and str(dst) == str(chunk):
            state["armed"] = False
            assert Path(src).name.endswith(".partial") and Path(src).parent == chunk.parent
            raise OSError("killed before rename")
        return real_replace(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", killed_before_rename)
    with pytest.raises(OSError), pytest.warns(UserWarning, match="trimmed"):
        s.append(make_episode(2))
    assert not state["armed"] and chunk.read_bytes() == before
    for i, ep in enumerate(TrajectoryStore.open(s.path).iter_episodes()):
        assert_same_episode(ep, make_episode(i))
    assert not list((tmp_path / "a.zarr").rglob("*.partial"))


def _replay_buffer(path: Path, lengths: list[int], action_key: str = "action") -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    n = sum(lengths)
    arrays = {
        action_key: rng.normal(size=(n, 2)).astype(np.float32),
        "state": rng.normal(size=(n, 5)),
        "img": rng.integers(0, 256, (n, 12, 12, 3), dtype=np.uint8),
    }
    g = zarr.open_group(str(path), mode="w", zarr_format=2)
    for k, x in arrays.items():
        g.create_array(f"data/{k}", data=x, chunks=(7, *x.shape[1:]))
    g.create_array("meta/episode_ends", data=np.cumsum(lengths).astype(np.int64))
    return arrays


def test_import_replay_buffer_v2(tmp_path):
    lengths = [9, 4, 15]
    arrays = _replay_buffer(tmp_path / "rb.zarr", lengths)
    s = import_replay_buffer(
        tmp_path / "rb.zarr", tmp_path / "demos.zarr", task_index=2, task_name="push_t", instruction="push the T"
    )
    assert len(s) == 3 and s.verify() and s.first_frame_shape == (12, 12, 3)
    ends = np.cumsum([0, *lengths])
    for i, ep in enumerate(s.iter_episodes()):
        for k in arrays:
            np.testing.assert_array_equal(ep.data[k], arrays[k][ends[i] : ends[i + 1]])
        np.testing.assert_array_equal(ep.first_frame, arrays["img"][ends[i]])
        assert (ep.meta.task_index, ep.meta.task_name, ep.meta.source, ep.meta.length) == (
            2,
            "push_t",
            "expert",
            lengths[i],
        )
        assert ep.meta.provenance == {"store": str(tmp_path / "rb.zarr"), "episode": i}
    with pytest.raises(StoreError, match="both data/state and data/action"):
        import_replay_buffer(tmp_path / "rb.zarr", tmp_path / "r2.zarr", action_key="state")
    _replay_buffer(tmp_path / "rb2.zarr", [3, 2], action_key="act")
    renamed = import_replay_buffer(tmp_path / "rb2.zarr", tmp_path / "r2.zarr", action_key="act")
    assert sorted(renamed.keys) == ["action", "img", "state"] and renamed.n_steps == 5


def test_import_replay_buffer_errors(tmp_path):
    with pytest.raises(StoreError, match="nothing: no such store"):
        import_replay_buffer(tmp_path / "nothing", tmp_path / "out.zarr")
    zarr.open_group(str(tmp_path / "half.zarr"), mode="w", zarr_format=2).create_group("data")
    with pytest.raises(StoreError, match="half.zarr: not a ReplayBuffer store .*missing 'meta/episode_ends'"):
        import_replay_buffer(tmp_path / "half.zarr", tmp_path / "out.zarr")
    arrays = _replay_buffer(tmp_path / "rb.zarr", [5, 5])
    g = zarr.open_group(str(tmp_path / "rb.zarr"), mode="r+")
    g["data/action"][6, 1] = np.nan
    with pytest.raises(StoreError, match=r"rb.zarr: episode 1: key 'action' has non-finite .* step 1"):
        import_replay_buffer(tmp_path / "rb.zarr", tmp_path / "out.zarr")
    g["meta/episode_ends"][:] = [5, 99]
    with pytest.raises(StoreError, match="episode_ends is not increasing .* episode 1"):
        import_replay_buffer(tmp_path / "rb.zarr", tmp_path / "out.zarr")
    assert not (tmp_path / "out.zarr").exists() and arrays


def test_cli_inspect_and_import(tmp_path):
    from flows.cli import app

    runner = CliRunner()
    s = filled(tmp_path / "a.zarr", n=6)
    s.set_confidence([0], [0.5])
    res = runner.invoke(app, ["inspect", s.path])
    assert res.exit_code == 0, res.output
    for text in ("6 episodes", "task-2", "ema", "agentview_rgb", "(16, 16, 3)", "not finished", "per round"):
        assert text in res.output
    fp = s.finalize()
    res = runner.invoke(app, ["inspect", s.path, "--json"])
    summary = json.loads(res.output)
    assert summary["fingerprint"] == fp and summary["per_task"]["1"] == {
        "episodes": 2,
        "steps": sum(len(make_episode(i)) for i in (1, 4)),
        "successes": 1,
        "name": "task-1",
    }
    assert summary["per_source"]["expert"]["episodes"] == 2 and summary["bytes_on_disk"] > 0
    assert summary["keys"]["action"]["shape"] == [7] and summary["scored"] == 1

    res = runner.invoke(app, ["inspect", str(tmp_path / "nope.zarr")])
    assert res.exit_code == 2 and res.output.strip().splitlines() == [
        f"error: {tmp_path / 'nope.zarr'}: no such store (nothing at this path)"
    ]
    assert "Traceback" not in res.output

    _replay_buffer(tmp_path / "rb.zarr", [3, 4])
    res = runner.invoke(
        app,
        [
            "import-replay",
            str(tmp_path / "rb.zarr"),
            "--out",
            str(tmp_path / "d.zarr"),
            "--task-name",
            "push_t",
            "--instruction",
            "push the T",
        ],
    )
    assert res.exit_code == 0, res.output
    assert (
        "2 episodes, 7 steps" in res.output
        and TrajectoryStore.open(tmp_path / "d.zarr").meta(1).instruction == "push the T"
    )
    for bad in (["nothing"], ["rb.zarr", "--source", "teacher"]):
        res = runner.invoke(app, ["import-replay", str(tmp_path / bad[0]), *bad[1:], "--out", str(tmp_path / "e.zarr")])
        assert res.exit_code == 2 and res.output.startswith("error: ") and len(res.output.strip().splitlines()) == 1
    assert "source: Input should be 'expert', 'base' or 'ema'" in res.output and not (tmp_path / "e.zarr").exists()
