"""A finished store that is not what its checksum manifest says is never read: every command that
consumes a store fails with one line naming the store, the array and the episodes, exits non-zero,
and writes nothing; an interrupted append is trimmed, not reported as damage."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from _pools import synthetic_episode
from typer.testing import CliRunner

from seil_core.store import (
    StoreDamage,
    StoreError,
    TrajectoryStore,
    concat,
    open_checked,
    open_finished,
    write_subset,
)

# 12 episodes of 40 steps with 32 px images: data/agentview_rgb holds 341 steps a chunk, so chunk 1
# holds steps 341-481 (episodes 8-11); the low-dim keys and meta/ columns are one chunk each.
EPISODES, T, IMG = 12, 40, 32
DAMAGED = {  # key type -> (file under the store, what the message names)
    "low-dim": ("data/action/c/0/0", "data/action chunk 0 (steps 0-479, episodes 0-11)"),
    "image": ("data/agentview_rgb/c/1/0/0/0", "data/agentview_rgb chunk 1 (steps 341-479, episodes 8-11)"),
    "meta": ("meta/task_index/c/0", "meta/task_index chunk 0 (episodes 0-11)"),
    "first-frame": ("meta/first_frame/c/0/0/0/0", "meta/first_frame chunk 0 (episodes 0-11)"),
}
KINDS = {"missing": "is missing", "truncated": "is truncated", "altered": "is altered"}


def _make(path: Path, n: int = EPISODES) -> str:
    store = TrajectoryStore.create(path)
    eps = []
    for i in range(n):
        ep = synthetic_episode(i, i % 2, obs="state", T=T)  # what a state-mode policy trains on
        ep.data["agentview_rgb"] = synthetic_episode(i, i % 2, obs="pixels", T=T, img=IMG).data["agentview_rgb"]
        ep.first_frame = ep.data["agentview_rgb"][-1]  # (frame 0 is all zeros: a chunk of fill is never written)
        eps.append(ep)
    store.append_many(eps)
    store.set_confidence(range(n), np.linspace(0.1, 0.9, n))
    store.finalize()
    return str(path)


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> str:
    return _make(tmp_path_factory.mktemp("clean") / "s.zarr")


@pytest.fixture(scope="module")
def other(tmp_path_factory) -> str:
    """Another pool (its episodes are not the clean store's)."""
    return _make(tmp_path_factory.mktemp("other") / "o.zarr", n=4)


@pytest.fixture(scope="module")
def selector(tmp_path_factory, clean) -> str:
    from seil_core.selector import SelectorConfig, train_selector

    out = tmp_path_factory.mktemp("sel") / "selector"
    torch.set_num_threads(1)
    train_selector(
        clean,
        out,
        SelectorConfig(variant="sequence", epochs=1, action_hidden=8, lstm_hidden=8, head_hidden=8, batch_size=4),
    )
    return str(out)


def damage(store: str, rel: str, kind: str) -> None:
    f = Path(store) / rel
    assert f.is_file(), f"{rel} is not a file of the test store: {sorted(Path(store).rglob('c'))}"
    if kind == "missing":
        f.unlink()
    elif kind == "truncated":
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    else:  # one bit flipped in the middle: same size, other bytes
        b = bytearray(f.read_bytes())
        b[len(b) // 2] ^= 0x10
        f.write_bytes(bytes(b))


@pytest.fixture
def damaged(request, tmp_path, clean):
    """(path of a copy of the clean store with one file damaged, expected message parts)."""
    key_type, kind = request.param
    path = tmp_path / "damaged.zarr"
    shutil.copytree(clean, path)
    rel, where = DAMAGED[key_type]
    damage(str(path), rel, kind)
    return str(path), where, KINDS[kind]


CASES = [(t, k) for t in DAMAGED for k in KINDS]
IDS = [f"{t}-{k}" for t, k in CASES]


def commands(store: str, out: str, other: str, selector: str) -> dict[str, list[str]]:
    return {
        "inspect": ["inspect", store, "--verify"],
        "train": ["train", "--pool", store, "--out", out, "--steps", "2"],
        "selector-train": [
            "selector",
            "train",
            "--demos",
            store,
            "--out",
            out,
            "--variant",
            "image",
            "--epochs",
            "1",
            "--image-size",
            "32",
        ],
        "selector-score": ["selector", "score", "--selector", selector, "--rollouts", store, "--out", out],
        "select": ["select", "--scored", store, "--out", out, "--k", "15"],
        "pool-merge-pool": ["pool", "merge", "--pool", store, "--add", other, "--out", out],
        "pool-merge-add": ["pool", "merge", "--pool", other, "--add", store, "--out", out],
    }


# What each command reads: an altered chunk is found when it is read (its size and presence are
# checked on open, for every command). `train` (a state-mode policy) reads actions, the state keys
# and meta/, not images; `selector train --variant image` reads actions, first frames and meta/.
NOT_READ = {("train", "first-frame"), ("train", "image"), ("selector-train", "image")}


@pytest.mark.parametrize("command", list(commands("", "", "", "")))
@pytest.mark.parametrize("damaged", CASES, ids=IDS, indirect=True)
def test_every_consumer_refuses_a_damaged_store(damaged, command, tmp_path, other, selector):
    from flows.cli import app

    store, where, what = damaged
    key_type = next(t for t in DAMAGED if DAMAGED[t][1] == where)
    if what == "is altered" and (command, key_type) in NOT_READ:
        pytest.skip(f"{command} does not read {key_type} data (a missing or truncated chunk is still refused)")
    out = tmp_path / "out"
    res = CliRunner().invoke(app, commands(store, str(out), other, selector)[command])
    assert res.exit_code == 1, res.output  # a damaged store is a failure, not bad input
    assert "Traceback" not in res.output and "error: " in res.output, res.output
    text = " ".join(res.output.split())
    assert store in text and where in text and what in text, res.output
    assert not out.exists(), f"{command} wrote {out} from a damaged store"


@pytest.mark.parametrize("damaged", CASES, ids=IDS, indirect=True)
def test_reading_a_damaged_store_raises_naming_the_array_and_episodes(damaged, tmp_path):
    store, where, what = damaged
    with pytest.raises(StoreDamage) as err:  # open checks presence and sizes; reads check the bytes
        s = open_finished(store)
        s.metas()
        list(s.iter_episodes())
        s.first_frames()
    assert store in str(err.value) and where in str(err.value) and what in str(err.value)
    with pytest.raises(StoreDamage):
        s = TrajectoryStore.open(store)
        write_subset(s, range(len(s)), tmp_path / "copy.zarr")
    assert not (tmp_path / "copy.zarr").exists() and not list(tmp_path.glob(".copy.zarr*"))


@pytest.mark.parametrize("damaged", [("low-dim", "altered"), ("meta", "missing")], indirect=True)
def test_the_flows_stages_refuse_a_damaged_store(damaged, tmp_path, clean):
    from flows.caching import Artifact, fingerprint_of
    from flows.stages import merge_body
    from seil_core.config import RunConfig

    store, where, _ = damaged
    assert fingerprint_of("store", store) is None  # a cached stage output that is damaged is not served
    pool = Artifact(kind="store", path=store, fingerprint="sha256:x")
    add = Artifact(kind="store", path=clean, fingerprint="sha256:y")
    with pytest.raises(StoreError, match=where.replace("(", r"\(").replace(")", r"\)")):
        merge_body(RunConfig(), str(tmp_path / "pool.zarr"), pool=pool, selected=add)
    assert not (tmp_path / "pool.zarr").exists()


def test_verify_lists_every_damaged_file(tmp_path, clean):
    path = tmp_path / "s.zarr"
    shutil.copytree(clean, path)
    s = TrajectoryStore.open(path)
    assert s.verify() and s.damage() == []
    damage(str(path), DAMAGED["low-dim"][0], "altered")
    damage(str(path), DAMAGED["image"][0], "altered")
    problems = TrajectoryStore.open(path).damage()
    assert len(problems) == 2 and DAMAGED["low-dim"][1] in problems[0] and DAMAGED["image"][1] in problems[1]
    (path / "meta/round/c").mkdir(parents=True, exist_ok=True)  # meta/round is all 0 (fill): no chunk
    (path / "meta/round/c/0").write_bytes(b"\0" * 16)
    with pytest.raises(StoreDamage, match=r"meta/round chunk 0 \(episodes 0-11\) is not in the manifest"):
        TrajectoryStore.open(path)


def test_manifest_and_root_attributes_are_covered(tmp_path, clean):
    path = tmp_path / "s.zarr"
    shutil.copytree(clean, path)
    m = path / "manifest/zarr.json"
    meta = json.loads(m.read_text())
    meta["attributes"]["files"]["data/action/c/0/0"][1] = "0" * 32
    m.write_text(json.dumps(meta))
    with pytest.raises(StoreDamage, match="root attributes or checksum manifest changed"):
        TrajectoryStore.open(path)
    shutil.rmtree(path)
    shutil.copytree(clean, path)
    root = json.loads((path / "zarr.json").read_text())
    root["attributes"]["keys"]["action"]["shape"] = [6]
    (path / "zarr.json").write_text(json.dumps(root))
    with pytest.raises(StoreDamage, match="root attributes or checksum manifest changed"):
        TrajectoryStore.open(path)
    shutil.rmtree(path / "manifest")
    with pytest.raises(StoreDamage, match="checksum manifest .* is missing"):
        TrajectoryStore.open(path)


def test_a_damaged_store_is_not_rescored(tmp_path, clean):
    path = tmp_path / "s.zarr"
    shutil.copytree(clean, path)
    damage(str(path), DAMAGED["meta"][0], "altered")
    with pytest.raises(StoreDamage):
        TrajectoryStore.open(path, "a").set_confidence([0], [0.5])  # re-finishing would bless the damage


def test_an_interrupted_append_is_trimmed_not_damage(tmp_path):
    path = tmp_path / "s.zarr"
    s = TrajectoryStore.create(path)
    s.append_many([synthetic_episode(i, 0, obs="pixels", T=T, img=IMG) for i in range(3)])
    # the torn tail of an append killed before its commit: data rows and metadata of a 4th episode
    for arr in s._data.values():
        arr.resize((arr.shape[0] + 7, *arr.shape[1:]))
        arr[-7:] = 1
    for arr in s._meta.values():
        arr.resize((4,))
    with pytest.warns(UserWarning, match="trimmed the torn tail"):
        a = TrajectoryStore.open(path, "a")
    assert len(a) == 3
    a.finalize()
    r = open_finished(path)
    assert r.verify() and r.damage() == [] and len(list(r.iter_episodes())) == 3


def test_unfinished_and_version_1_stores(tmp_path, clean):
    s = TrajectoryStore.create(tmp_path / "u.zarr")
    s.append(synthetic_episode(0, 0, T=5))
    assert len(TrajectoryStore.open(s.path)) == 1  # readable (e.g. by inspect), but not verifiable
    with pytest.raises(StoreError, match="not finished .* cannot be verified"):
        open_finished(s.path)
    with pytest.raises(StoreError, match="not finished"):
        TrajectoryStore.open(s.path).damage()
    path = tmp_path / "v1.zarr"
    shutil.copytree(clean, path)
    root = json.loads((path / "zarr.json").read_text())
    root["attributes"]["format_version"] = 1
    (path / "zarr.json").write_text(json.dumps(root))
    with pytest.raises(StoreError, match="format_version 1, made before stores carried a checksum manifest"):
        TrajectoryStore.open(path)


def test_clean_store_round_trips_through_every_reader(tmp_path, clean):
    s = open_checked(clean, TrajectoryStore.open(clean).fingerprint)
    assert len(s) == EPISODES and s.first_frames().shape == (EPISODES, IMG, IMG, 3)
    sub = write_subset(s, [3, 1], tmp_path / "sub.zarr")
    both = concat([sub, s], tmp_path / "both.zarr")
    assert both.verify() and len(both) == EPISODES + 2
    np.testing.assert_array_equal(both.episode(0).data["agentview_rgb"], s.episode(3).data["agentview_rgb"])
    assert np.array_equal(both.read_key("action")[:T], s.episode(3).data["action"])
