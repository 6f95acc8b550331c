"""Recorded rollouts against the real simulator: the scripted expert as the actor (success rates
are the simulator's), an all-zero actor that fails, E_aug, base and EMA at once, bad input."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest
import zarr
from typer.testing import CliRunner

from envs.eaug import EAug
from seil_core import actors
from seil_core.actors import PolicyError, ZeroActor
from seil_core.rollout import RolloutRequest, policy_pool, record_rollouts, record_rollouts_many
from seil_core.store import TrajectoryStore

SUITE = "libero_object"
STATE_KEYS = {"action", "joint_states", "gripper_states", "ee_states", "object_states"}


@pytest.fixture(scope="module")
def pool():
    with policy_pool(2) as p:  # the default batch: a worker steps its episodes side by side
        yield p


class RaisingActor:
    """Acts `n` zero steps, then raises (a policy bug); n = 0 raises at the first step."""

    def __init__(self, env, n: int = 2):
        self.n, self.t = n, 0

    def reset(self, task):
        self.t = 0

    def act(self, obs):
        self.t += 1
        if self.t > self.n:
            raise RuntimeError("policy bug")
        return np.zeros(7)


def raising_at_start(env):
    return RaisingActor(env, n=0)


@pytest.fixture(scope="module")
def expert_store(pool, tmp_path_factory):
    """Two scripted-expert rollouts of task 0 (also a pool to train a tiny policy on)."""
    return record_rollouts(
        "expert",
        SUITE,
        tasks=[0],
        episodes=2,
        out=tmp_path_factory.mktemp("ro") / "r.zarr",
        first_frame_size=64,
        pool=pool,
    )


@pytest.mark.slow
def test_expert_rollouts_recorded_as_successes_and_replay(expert_store):
    store = expert_store
    assert isinstance(store, TrajectoryStore) and store.verify() and len(store) == 2
    metas = store.metas()
    # rollouts start from fresh placements, never from an official (evaluation) state
    assert [m.init_state_index for m in metas] == [-1, -1]
    assert all(m.extra["init_source"] == "sampled" and m.extra["placement_seed"] is not None for m in metas)
    assert metas[0].extra["start_digest"] != metas[1].extra["start_digest"]
    assert all(m.success and m.failure_reason == "" and m.source == "expert" and m.seed is None for m in metas)
    assert set(store.keys) == STATE_KEYS and store.first_frame_shape == (64, 64, 3)
    attrs = zarr.open_group(store.path, mode="r").attrs["rollout"]
    assert attrs["lost"] == [] and attrs["source"] == "expert" and attrs["horizon"] == 600
    # The recorded actions are the ones that were executed: replayed from the same initial state,
    # they succeed at the same step.
    from envs.libero_env import make

    ep = store.episode(0)
    env = make(SUITE, 0)
    try:
        obs = env.reset(placement=ep.meta.extra["placement_seed"])
        assert env.last_reset_info["start_digest"] == ep.meta.extra["start_digest"]
        np.testing.assert_allclose(obs["joint_states"], ep.data["joint_states"][0])
        for t, a in enumerate(ep.data["action"], 1):  # noqa: B007 (t: the steps taken, checked below)
            _, done, info = env.step(a.astype(np.float64))
        assert done and info["success"] and t == ep.meta.length
    finally:
        env.close()


@pytest.mark.slow
def test_failing_actor_recorded_with_reason_horizon(pool, tmp_path):
    store = record_rollouts(
        ZeroActor,
        SUITE,
        tasks=[0],
        episodes=2,
        horizon=4,
        round=3,
        out=tmp_path / "z.zarr",
        first_frame_size=32,
        pool=pool,
    )
    assert len(store) == 2
    for m in store.metas():
        assert not m.success and m.failure_reason == "horizon" and m.length == 4
        assert m.source == "base" and m.round == 3
    np.testing.assert_array_equal(store.read_key("action"), 0)


def test_rollouts_to_an_fsspec_url(pool):
    url = "memory://rollout-test/r.zarr"
    store = record_rollouts(ZeroActor, SUITE, tasks=[0], episodes=1, horizon=2, out=url, first_frame_size=32, pool=pool)
    assert store.path == url and len(store) == 1 and store.verify()
    with pytest.raises(FileExistsError, match="already exists"):
        record_rollouts(ZeroActor, SUITE, tasks=[0], episodes=1, horizon=2, out=url, pool=pool)


def test_policy_errors_end_the_episode_or_are_lost(pool, tmp_path):
    store = record_rollouts(
        RaisingActor, SUITE, tasks=[0], episodes=1, horizon=5, out=tmp_path / "a.zarr", first_frame_size=32, pool=pool
    )
    m = store.meta(0)
    assert m.length == 2 and not m.success and m.failure_reason == "policy error: RuntimeError: policy bug"
    with pytest.raises(RuntimeError, match="every rollout episode was lost.*policy bug"):
        record_rollouts(
            raising_at_start,
            SUITE,
            tasks=[0],
            episodes=1,
            horizon=5,
            out=tmp_path / "b.zarr",
            first_frame_size=32,
            pool=pool,
        )
    assert not (tmp_path / "b.zarr").exists()
    assert not list(tmp_path.glob(".b.zarr*"))  # the temporary store beside it is gone too


@pytest.mark.slow
def test_eaug_offsets_recorded_bounded_and_deterministic(pool, tmp_path):
    def run(name, **kw):
        args = dict(tasks=[0], episodes=2, horizon=2, eaug=EAug(magnitude=0.02), first_frame_size=32, pool=pool, seed=7)
        return record_rollouts(ZeroActor, SUITE, out=tmp_path / name, **{**args, **kw})

    a, b, c = run("a.zarr"), run("b.zarr"), run("c.zarr", seed=8)
    ma, mb, mc = a.metas(), b.metas(), c.metas()
    for x, y in zip(ma, mb):
        assert x.eaug_offsets == y.eaug_offsets and x.seed == y.seed and x.seed is not None
    np.testing.assert_array_equal(a.read_key("object_states"), b.read_key("object_states"))
    np.testing.assert_array_equal(a.first_frames(), b.first_frames())
    assert [m.seed for m in ma] != [m.seed for m in mc]
    assert ma[0].eaug_offsets != mc[0].eaug_offsets
    assert ma[0].seed != ma[1].seed
    assert [m.extra["placement_seed"] for m in ma] == [m.extra["placement_seed"] for m in mb]
    assert ma[0].extra["placement_seed"] != ma[1].extra["placement_seed"]
    offsets = np.array([v for m in ma for v in m.eaug_offsets.values()])
    assert offsets.shape[1] == 2 and np.abs(offsets).max() <= 0.02 and np.abs(offsets).max() > 0
    # each episode records its scenes (the Fig. 4 categories count by them)
    assert {m.extra["scenes"] for m in ma} == {"eaug"}
    assert {m.extra["scenes"] for m in run("d.zarr", eaug=None).metas()} == {"default"}


def test_base_and_ema_roll_out_at_once_into_their_stores(pool, tmp_path):
    seen = []
    stores = record_rollouts_many(
        [RolloutRequest(ZeroActor, tmp_path / "base.zarr"), RolloutRequest(ZeroActor, tmp_path / "ema.zarr", ema=True)],
        SUITE,
        tasks=[0],
        episodes=2,
        horizon=3,
        eaug=EAug(magnitude=0.01),
        first_frame_size=32,
        pool=pool,
        progress=lambda done, total, o: seen.append(o.source),
    )
    # one pool ran both models' episodes (submitted interleaved; the order they finish in depends on
    # which worker is ready first, e.g. one still compiling the fast sim's kernel, so it is not checked)
    assert sorted(seen) == ["base", "base", "ema", "ema"]
    base, ema = stores
    assert [m.source for m in base.metas()] == ["base"] * 2
    assert [m.source for m in ema.metas()] == ["ema"] * 2
    for s in stores:  # written in job order, whichever worker finished first
        assert [(m.task_index, m.extra["episode"]) for m in s.metas()] == [(0, 0), (0, 1)]
        assert s.verify()
    # base and EMA explore different perturbations of the same start scenes
    assert {m.seed for m in base.metas()}.isdisjoint(m.seed for m in ema.metas())
    assert [m.extra["start_digest"] for m in base.metas()] == [m.extra["start_digest"] for m in ema.metas()]


@pytest.mark.slow
def test_trained_checkpoint_rolls_out_base_and_ema(pool, expert_store, tmp_path):
    from seil_core.evaluate import evaluate
    from seil_core.train import train

    tiny = dict(
        n_layer=1,
        n_head=2,
        n_embd=32,
        repr_dim=32,
        lang_hidden=32,
        lang_dim=16,
        batch_size=8,
        lang_encoder="learned",
        checkpoint_every=10,
        log_every=5,
    )
    ckpt = str(train(expert_store.path, tmp_path / "policy", steps=3, overrides=tiny, progress=False))
    base, ema = record_rollouts_many(
        [RolloutRequest(ckpt, tmp_path / "base.zarr"), RolloutRequest(ckpt, tmp_path / "ema.zarr", ema=True)],
        SUITE,
        episodes=1,
        horizon=4,
        eaug=EAug(magnitude=0.01),
        round=1,
        first_frame_size=64,
        pool=pool,
    )
    for store, source in ((base, "base"), (ema, "ema")):
        (m,) = store.metas()
        assert (m.source, m.round, m.task_index, m.length) == (source, 1, 0, 4)  # tasks: the policy's own
        assert m.failure_reason in ("horizon", "") and m.eaug_offsets
        assert store.keys == expert_store.keys  # rollouts can join the pool they came from
    assert np.abs(base.read_key("action")).max() > 0
    r = evaluate(ckpt, SUITE, episodes=1, horizon=2, pool=pool)
    assert r["tasks"][0]["episodes"] == 1 and r["source"] == "base"
    with pytest.raises(PolicyError, match=f"trained on {SUITE}, not on libero_goal"):
        evaluate(ckpt, "libero_goal", episodes=1)
    with pytest.raises(PolicyError, match="not trained on 3: "):
        record_rollouts(ckpt, SUITE, tasks=[3], out=tmp_path / "x.zarr")


@pytest.mark.slow
def test_rollouts_are_identical_whatever_the_worker_count(pool, expert_store, tmp_path):
    """A checkpoint's rollouts (E_aug offsets, every action and state) are bit-identical from two
    workers sharing the episodes in completion order and from one fresh worker: results do not
    depend on scheduling, the worker count or what a worker ran before."""
    from seil_core.train import train

    tiny = dict(
        n_layer=1,
        n_head=2,
        n_embd=32,
        repr_dim=32,
        lang_hidden=32,
        lang_dim=16,
        batch_size=8,
        lang_encoder="learned",
        checkpoint_every=10,
        log_every=5,
    )
    ckpt = str(train(expert_store.path, tmp_path / "policy", steps=3, overrides=tiny, progress=False))
    kw = dict(episodes=3, horizon=12, eaug=EAug(magnitude=0.02), seed=7, first_frame_size=64)
    two = record_rollouts(ckpt, SUITE, out=tmp_path / "two.zarr", pool=pool, **kw)
    one = record_rollouts(ckpt, SUITE, out=tmp_path / "one.zarr", workers=1, **kw)
    assert [m.eaug_offsets for m in two.metas()] == [m.eaug_offsets for m in one.metas()]
    assert len({str(m.eaug_offsets) for m in one.metas()}) == 3  # each episode its own offsets
    for key in one.keys:
        a, b = two.read_key(key), one.read_key(key)
        assert a.shape == b.shape and np.array_equal(a, b), key
    assert np.abs(one.read_key("action")).max() > 0


@pytest.mark.slow
def test_episodes_stepped_side_by_side_are_the_episodes_one_at_a_time(expert_store, tmp_path):
    """env_batch 3 (a worker steps 3 episodes at once, one forward pass over them) against 1: the
    same starts, offsets, lengths and outcomes, actions and states equal to float precision (a
    batched pass rounds differently), and each store records its env_batch."""
    from seil_core.train import train

    tiny = dict(
        n_layer=1, n_head=2, n_embd=32, repr_dim=32, lang_hidden=32, lang_dim=16, batch_size=8,
        lang_encoder="learned", checkpoint_every=10, log_every=5,
    )  # fmt: skip
    ckpt = str(train(expert_store.path, tmp_path / "policy", steps=3, overrides=tiny, progress=False))
    kw = dict(episodes=4, horizon=10, eaug=EAug(magnitude=0.02), seed=3, first_frame_size=64, workers=1)
    alone = record_rollouts(ckpt, SUITE, out=tmp_path / "alone.zarr", env_batch=1, **kw)
    batched = record_rollouts(ckpt, SUITE, out=tmp_path / "batched.zarr", env_batch=3, **kw)
    recorded = [zarr.open_group(st.path, mode="r").attrs["rollout"]["env_batch"] for st in (alone, batched)]
    assert recorded == [1, 3]
    for a, b in zip(alone.metas(), batched.metas()):
        assert (a.length, a.success, a.eaug_offsets, a.extra["start_digest"]) == (
            b.length, b.success, b.eaug_offsets, b.extra["start_digest"]
        )  # fmt: skip
    for key in alone.keys:
        np.testing.assert_allclose(batched.read_key(key), alone.read_key(key), rtol=0, atol=1e-4, err_msg=key)
    np.testing.assert_array_equal(batched.first_frames(), alone.first_frames())  # rendered before any step
    with pytest.raises(ValueError, match="env_batch .* must be an int in 1..64"):
        record_rollouts(ckpt, SUITE, out=tmp_path / "x.zarr", env_batch=0, **kw)


# ---------------------------------------------------------------------------- bad input


def test_bad_checkpoints_and_arguments_are_refused_before_anything_runs(tmp_path):
    out = tmp_path / "r.zarr"
    with pytest.raises(PolicyError, match=r"nope\.pt: no such checkpoint"):
        record_rollouts(str(tmp_path / "nope.pt"), SUITE, out=out)
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(PolicyError, match=r"junk\.pt: not a readable torch checkpoint"):
        record_rollouts(str(junk), SUITE, out=out)
    import torch

    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(PolicyError, match=r"other\.pt: not a SEIL policy checkpoint"):
        record_rollouts(str(other), SUITE, out=out)
    with pytest.raises(PolicyError, match="--ema needs a policy checkpoint"):
        record_rollouts("expert", SUITE, ema=True, out=out)
    with pytest.raises(ValueError, match="unknown LIBERO suite 'libero_nope'"):
        record_rollouts("expert", "libero_nope", out=out)
    with pytest.raises(ValueError, match="task index 12 out of range"):
        record_rollouts("expert", SUITE, tasks=[12], out=out)
    with pytest.raises(ValueError, match="episodes per task must be an int >= 1"):
        record_rollouts("expert", SUITE, episodes=0, out=out)
    with pytest.raises(ValueError, match=r"horizon must be 1..600"):
        record_rollouts("expert", SUITE, horizon=601, out=out)
    assert not out.exists()


def test_existing_store_is_not_overwritten(tmp_path):
    out = tmp_path / "r.zarr"
    out.mkdir()
    (out / "keep").write_text("mine")
    with pytest.raises(FileExistsError, match="already exists.*--overwrite"):
        record_rollouts("expert", SUITE, out=out)
    assert (out / "keep").read_text() == "mine"
    result = CliRunner().invoke(_app(), ["rollout", "--policy", "expert", "--suite", SUITE, "--out", str(out)])
    assert result.exit_code == 2 and "already exists" in result.output
    assert (out / "keep").read_text() == "mine"


def _fake_runner(monkeypatch, tmp_path, **fields):
    ckpt = tmp_path / "policy.pt"
    ckpt.write_bytes(b"\0")
    runner = types.SimpleNamespace(obs_mode="state", suite=SUITE, task_names=[], instructions=[])
    for k, v in fields.items():
        setattr(runner, k, v)
    monkeypatch.setattr(actors, "load_runner", lambda path, ema, mtime: runner)
    return str(ckpt)


def test_policy_checked_against_suite_tasks_and_obs_mode(monkeypatch, tmp_path):
    from envs.suites import list_tasks

    names = [t.name for t in list_tasks(SUITE)]
    ckpt = _fake_runner(monkeypatch, tmp_path, task_names=names[:2])
    res = actors.resolve_policy(ckpt, SUITE)
    assert [t.index for t in res.tasks] == [0, 1] and res.obs_mode == "state" and res.spec.source == "base"
    assert actors.resolve_policy(ckpt, SUITE, ema=True).spec.source == "ema"
    with pytest.raises(PolicyError, match=f"trained on {SUITE}, not on libero_goal"):
        actors.resolve_policy(ckpt, "libero_goal")
    with pytest.raises(PolicyError, match=f"not trained on 5: {names[5]}; it knows these {SUITE} tasks: 0: "):
        actors.resolve_policy(ckpt, SUITE, tasks=[0, 5])
    with pytest.raises(PolicyError, match="reads 'state' observations; the env was asked for 'rgb'"):
        actors.resolve_policy(ckpt, SUITE, obs="rgb")
    # a policy that names no suite is checked by its task names
    ckpt = _fake_runner(monkeypatch, tmp_path, suite=None, task_names=names[:2])
    with pytest.raises(PolicyError, match="knows none of the tasks of libero_goal"):
        actors.resolve_policy(ckpt, "libero_goal")
    ckpt = _fake_runner(monkeypatch, tmp_path, obs_mode="depth", task_names=names)
    with pytest.raises(PolicyError, match="observation mode 'depth' is none the env has"):
        actors.resolve_policy(ckpt, SUITE)
    result = CliRunner().invoke(
        _app(), ["rollout", "--policy", ckpt, "--suite", "libero_goal", "--out", str(tmp_path / "x.zarr")]
    )
    assert result.exit_code == 2 and "not on libero_goal" in result.output
    assert len(result.output.strip().splitlines()) == 1


@pytest.mark.slow
def test_cli_rollout_writes_a_store(tmp_path):
    out = tmp_path / "cli.zarr"
    result = CliRunner().invoke(
        _app(),
        [
            "rollout",
            "--policy",
            "expert",
            "--suite",
            SUITE,
            "--tasks",
            "0",
            "--episodes",
            "1",
            "--horizon",
            "3",
            "--eaug-magnitude",
            "0.01",
            "--round",
            "2",
            "--workers",
            "1",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    store = TrajectoryStore.open(out)
    m = store.meta(0)
    assert (m.task_index, m.round, m.failure_reason, m.length) == (0, 2, "horizon", 3) and m.eaug_offsets
    attrs = json.loads(json.dumps(zarr.open_group(str(out), mode="r").attrs["rollout"]))
    assert attrs["eaug"]["magnitude"] == 0.01 and attrs["round"] == 2


def _app():
    from flows.cli import app

    return app
