"""Training: checkpoints, exact resume, both observation modes, bad input, the `seil train` command."""

from __future__ import annotations

import hashlib
import shutil

import numpy as np
import pytest
import torch
from _pools import make_pool
from typer.testing import CliRunner

from seil_core.policy import PolicyError, load_policy, read_checkpoint
from seil_core.policy_config import PolicyConfig
from seil_core.store import TrajectoryStore
from seil_core.train import lr_at, train

TINY = dict(
    n_layer=1,
    n_head=2,
    n_embd=32,
    repr_dim=32,
    lang_hidden=32,
    lang_dim=16,
    image_channels=8,
    image_size=32,
    batch_size=8,
    lang_encoder="learned",
    checkpoint_every=10,
    log_every=5,
)
CONSTANT = {**TINY, "lr_schedule": "constant"}  # the cpu preset's schedule is cosine


@pytest.fixture(scope="module")
def state_pool(tmp_path_factory):
    return make_pool(tmp_path_factory.mktemp("pools") / "state.zarr")


def _digest(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _assert_same_tensors(a, b, where=""):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same_tensors(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_tensors(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_resume_is_exact(state_pool, tmp_path, schedule):
    """40 steps straight == 20 steps, then a resumed run to 40 (model, EMA, optimizer, RNG)."""
    cfg = {**TINY, "lr_schedule": schedule}
    straight = train(state_pool, tmp_path / "a", steps=40, overrides=cfg, progress=False)
    assert straight.name == "checkpoint-40.pt"
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "checkpoint-10.pt",
        "checkpoint-20.pt",
        "checkpoint-30.pt",
        "checkpoint-40.pt",
        "checkpoint-latest.pt",
    ]
    if schedule == "constant":  # a 20-step run, extended to 40 later
        half = train(state_pool, tmp_path / "b", steps=20, overrides=cfg, progress=False)
    else:  # the schedule is fixed by `steps`: a 40-step run that stopped after its step-20 checkpoint
        shutil.copytree(tmp_path / "a", tmp_path / "b")
        for n in (30, 40):
            (tmp_path / "b" / f"checkpoint-{n}.pt").unlink()
        half = tmp_path / "b" / "checkpoint-20.pt"
        shutil.copy(half, tmp_path / "b" / "checkpoint-latest.pt")
    assert half.name == "checkpoint-20.pt"
    resumed = train(state_pool, tmp_path / "b", steps=40, overrides=cfg, progress=False)
    a, b = read_checkpoint(straight), read_checkpoint(resumed)
    assert a["step"] == b["step"] == 40
    for key in ("model", "ema", "optimizer", "losses", "normalizer", "tasks"):
        _assert_same_tensors(a[key], b[key], key)
    # The RNGs training draws from. Python's global `random` is saved too, but training never draws
    # from it and other code of this test process may (seen once in CI: the straight run's state had
    # advanced, the resumed run's was freshly seeded, with model, EMA and optimizer equal).
    for key in ("torch", "sampler", "numpy"):
        _assert_same_tensors(a["rng"][key], b["rng"][key], f"rng.{key}")
    # EMA moved away from the base weights, and a finished run returns at once
    assert not torch.equal(a["ema"]["model"]["head.0.weight"], a["model"]["head.0.weight"])
    assert train(state_pool, tmp_path / "b", steps=40, overrides=cfg, progress=False) == resumed
    # starting over (same pool, same config) reproduces the straight run too
    again = train(state_pool, tmp_path / "b", steps=40, overrides=cfg, progress=False, resume=False)
    _assert_same_tensors(read_checkpoint(again)["model"], a["model"], "model")


def test_lr_schedule(state_pool, tmp_path):
    """cosine: lr at step 0, half of it midway, ~0 at the end, and that is what the optimizer used;
    a cosine run cannot be extended (its lr at every step depends on `steps`), a constant one can."""
    cosine = PolicyConfig.preset("cpu", steps=100)
    assert cosine.lr_schedule == "cosine" and PolicyConfig.preset("paper").lr_schedule == "constant"
    lrs = [lr_at(cosine, s) for s in range(100)]
    assert lrs[0] == cosine.lr and lrs[50] == pytest.approx(cosine.lr / 2) and 0 < lrs[-1] < 1e-3 * cosine.lr
    assert all(a > b for a, b in zip(lrs, lrs[1:]))
    constant = PolicyConfig.preset("cpu", steps=100, lr_schedule="constant")
    assert {lr_at(constant, s) for s in (0, 50, 99)} == {constant.lr}
    ckpt = read_checkpoint(train(state_pool, tmp_path / "cos", steps=20, overrides=TINY, progress=False))
    assert ckpt["optimizer"]["param_groups"][0]["lr"] == pytest.approx(lr_at(PolicyConfig(**ckpt["config"]), 19))
    with pytest.raises(PolicyError, match=r"steps: checkpoint 20, this run 30\) \(a cosine lr schedule is fixed"):
        train(state_pool, tmp_path / "cos", steps=30, overrides=TINY, progress=False)
    train(state_pool, tmp_path / "const", steps=20, overrides=CONSTANT, progress=False)
    assert (
        read_checkpoint(train(state_pool, tmp_path / "const", steps=30, overrides=CONSTANT, progress=False))["step"]
        == 30
    )


def test_checkpoint_contents_and_policy(state_pool, tmp_path):
    ckpt_path = train(state_pool, tmp_path / "run", steps=60, overrides={**TINY, "lr": 3e-3}, progress=False)
    ckpt = read_checkpoint(ckpt_path)
    store = TrajectoryStore.open(state_pool)
    assert ckpt["pool"] == {"fingerprint": store.fingerprint, "episodes": len(store), "steps": store.n_steps}
    assert ckpt["config"]["lang_encoder"] == "learned" and ckpt["seed"] == 0
    assert ckpt["tasks"]["names"] == ["task_0", "task_1"] and ckpt["tasks"]["indices"] == [0, 1]
    assert ckpt["tasks"]["embeddings"].shape == (2, 16)
    assert ckpt["obs_shapes"]["object_states"] == [16] and ckpt["suite"] == "libero_object"
    assert ckpt["losses"][-1][1] < ckpt["losses"][0][1]  # it learns
    for ema in (False, True):
        runner = load_policy(ckpt_path, ema=ema)
        assert (runner.obs_mode, runner.suite, runner.task_names) == ("state", "libero_object", ["task_0", "task_1"])
        assert runner.instructions[0].startswith("pick up the soup")
        ep = store.episode(0)
        runner.reset("task_0")
        actions = np.stack([runner.act({k: v[t] for k, v in ep.data.items()}) for t in range(5)])
        assert actions.shape == (5, 7) and np.isfinite(actions).all() and np.abs(actions).max() <= 1 + 1e-6
    with pytest.raises(PolicyError, match="a state-mode policy, but rgb observations"):
        load_policy(ckpt_path, obs_mode="rgb")


def test_rgb_training(tmp_path):
    pool = make_pool(tmp_path / "rgb.zarr", obs="rgb", img=64, T=12)  # 64 px pool, 32 px policy: resized
    ckpt_path = train(
        pool, tmp_path / "run", steps=4, overrides={**TINY, "obs_mode": "rgb", "history": 2}, progress=False
    )
    runner = load_policy(ckpt_path, ema=True)
    assert runner.obs_mode == "rgb" and runner.config.history == 2
    ep = TrajectoryStore.open(pool).episode(0)
    runner.reset(1)
    for t in range(3):
        assert runner.act({k: v[t] for k, v in ep.data.items()}).shape == (7,)


def test_bad_pools(tmp_path, state_pool):
    empty = TrajectoryStore.create(tmp_path / "empty.zarr")
    empty.finalize()
    with pytest.raises(PolicyError, match="the pool is empty"):
        train(empty.path, tmp_path / "o1", steps=2, overrides=TINY, progress=False)
    failed = make_pool(tmp_path / "failed.zarr", success=False)
    with pytest.raises(PolicyError, match="none of its 4 episodes succeeded"):
        train(failed, tmp_path / "o2", steps=2, overrides=TINY, progress=False)
    with pytest.raises(PolicyError, match="the pool has no 'agentview_rgb', 'eye_in_hand_rgb'.*rgb-mode policy"):
        train(state_pool, tmp_path / "o3", steps=2, overrides={**TINY, "obs_mode": "rgb"}, progress=False)
    with pytest.raises(PolicyError, match="no such store"):
        train(tmp_path / "missing.zarr", tmp_path / "o4", steps=2, overrides=TINY, progress=False)
    with pytest.raises(PolicyError, match="n_embd \\(31\\) must be divisible"):
        train(state_pool, tmp_path / "o5", steps=2, overrides={**TINY, "n_embd": 31}, progress=False)
    assert not any((tmp_path / f"o{i}").exists() for i in range(1, 6))


def test_out_dir_of_another_run_is_not_overwritten(tmp_path, state_pool):
    out = tmp_path / "run"
    train(state_pool, out, steps=10, overrides=CONSTANT, progress=False)
    before = {p.name: _digest(p) for p in out.iterdir()}
    other_pool = make_pool(tmp_path / "other.zarr", tasks=3)
    for resume in (True, False):
        with pytest.raises(
            PolicyError, match="holds a checkpoint of another config \\(n_layer: checkpoint 1, this run 2"
        ):
            train(state_pool, out, steps=20, overrides={**CONSTANT, "n_layer": 2}, progress=False, resume=resume)
        with pytest.raises(PolicyError, match="holds a checkpoint of another config \\(obs_mode"):
            train(state_pool, out, steps=20, overrides={**CONSTANT, "obs_mode": "rgb"}, progress=False, resume=resume)
        with pytest.raises(
            PolicyError, match="holds a checkpoint of another pool \\(episodes: checkpoint 4, this run 6"
        ):
            train(other_pool, out, steps=20, overrides=CONSTANT, progress=False, resume=resume)
    with pytest.raises(PolicyError, match="already trained 10 steps, more than the 5"):
        train(state_pool, out, steps=5, overrides=CONSTANT, progress=False)
    with pytest.raises(PolicyError, match="trained with seed 0, this run asks for 1"):
        train(state_pool, out, steps=20, overrides=CONSTANT, progress=False, seed=1)
    assert {p.name: _digest(p) for p in out.iterdir()} == before
    (out / "checkpoint-latest.pt").write_text("garbage")
    with pytest.raises(PolicyError, match="checkpoint-latest.pt: not a readable torch checkpoint"):
        train(state_pool, out, steps=20, overrides=CONSTANT, progress=False)


def test_load_rejects_weights_of_another_architecture(tmp_path, state_pool):
    ckpt_path = train(state_pool, tmp_path / "run", steps=2, overrides=TINY, progress=False)
    ckpt = torch.load(ckpt_path, weights_only=True)
    ckpt["config"]["n_layer"] = 2
    bad = tmp_path / "bad.pt"
    torch.save(ckpt, bad)
    with pytest.raises(PolicyError, match="weights do not fit the architecture its config describes"):
        load_policy(bad)


def test_cli(tmp_path, state_pool, monkeypatch):
    import seil_core.train as train_module
    from flows.cli import app

    calls, real_train = {}, train_module.train

    def fake_train(pool, out, **kw):  # the CLI's arguments, with a tiny model
        calls.update(pool=pool, out=out, **kw)
        return real_train(pool, out, **{**kw, "overrides": TINY, "progress": False})

    monkeypatch.setattr(train_module, "train", fake_train)
    runner = CliRunner()
    res = runner.invoke(
        app,
        ["train", "--pool", state_pool, "--out", str(tmp_path / "run"), "--steps", "3", "--seed", "2", "--no-resume"],
    )
    assert res.exit_code == 0, res.output
    assert "checkpoint-3.pt" in res.output
    assert calls["preset"] == "cpu" and calls["steps"] == 3 and calls["seed"] == 2 and calls["resume"] is False
    assert calls["init_from"] is None
    first = str(tmp_path / "run" / "checkpoint-3.pt")
    res = runner.invoke(
        app, ["train", "--pool", state_pool, "--out", str(tmp_path / "ft"), "--steps", "3", "--init-from", first]
    )
    assert res.exit_code == 0, res.output
    assert calls["init_from"] == first and read_checkpoint(tmp_path / "ft" / "checkpoint-latest.pt")["init_from"]
    res = runner.invoke(app, ["train", "--pool", str(tmp_path / "nope.zarr"), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2
    assert res.output.strip().count("\n") == 0 and res.output.startswith("error: ") and "no such store" in res.output
    res = runner.invoke(app, ["train", "--pool", state_pool, "--out", str(tmp_path / "x"), "--preset", "gpu"])
    assert res.exit_code == 2 and "unknown preset 'gpu'" in res.output


def test_language_encoder_resolution(tmp_path, state_pool, monkeypatch):
    """'auto' uses the sentence encoder where installed and stores its embeddings in the checkpoint
    (the policy then needs no encoder); without it, a learned embedding per task, said in the config."""
    import seil_core.train as train_module

    seen = []

    def fake_embed(instructions):
        seen.append(list(instructions))
        return np.stack([np.full(16, len(s), np.float32) for s in instructions])

    monkeypatch.setattr(train_module, "minilm_available", lambda: True)
    monkeypatch.setattr(train_module, "embed_instructions", fake_embed)
    auto = {**CONSTANT, "lang_encoder": "auto"}  # resumed to more steps below
    ckpt = read_checkpoint(train(state_pool, tmp_path / "minilm", steps=2, overrides=auto, progress=False))
    assert ckpt["config"]["lang_encoder"] == "minilm" and len(seen) == 1
    assert torch.equal(ckpt["tasks"]["embeddings"][:, 0], torch.tensor([len(s) for s in seen[0]], dtype=torch.float32))
    assert torch.equal(ckpt["model"]["task_embedding"], ckpt["tasks"]["embeddings"])
    # resuming takes the embeddings from the checkpoint, even with the encoder gone
    monkeypatch.setattr(train_module, "minilm_available", lambda: False)
    train(state_pool, tmp_path / "minilm", steps=4, overrides=auto, progress=False)
    assert len(seen) == 1
    with pytest.warns(UserWarning, match="learns one embedding per task"):
        ckpt = read_checkpoint(train(state_pool, tmp_path / "learned", steps=2, overrides=auto, progress=False))
    assert ckpt["config"]["lang_encoder"] == "learned"


def test_finetune_starts_from_the_previous_weights_and_keeps_its_normalisation(state_pool, tmp_path):
    """`init_from`: step 0 of the fine-tuned run is the previous checkpoint's base and EMA weights
    (a 0-lr run ends exactly there); the normalisation is the previous one even on another pool."""
    first = train(state_pool, tmp_path / "r0", steps=20, overrides=TINY, progress=False)
    grown = make_pool(tmp_path / "grown.zarr", episodes=3, T=40)
    frozen = {**CONSTANT, "lr": 1e-12, "weight_decay": 0.0, "ema_decay": 0.5, "ema_warmup": "none"}
    tuned = train(grown, tmp_path / "r1", steps=10, overrides=frozen, progress=False, init_from=first)
    a, b = read_checkpoint(first), read_checkpoint(tuned)
    for key, t in a["model"].items():
        torch.testing.assert_close(b["model"][key], t, rtol=0, atol=1e-6)
    for key, t in a["ema"]["model"].items():
        # the EMA moves toward the (unchanged) base weights from the previous EMA, never from scratch
        torch.testing.assert_close(b["ema"]["model"][key], a["model"][key] + 0.5**10 * (t - a["model"][key]))
    _assert_same_tensors(b["normalizer"], a["normalizer"])
    assert b["init_from"]["step"] == 20 and b["init_from"]["pool"] == a["pool"]
    # from scratch on the grown pool: other weights, the grown pool's own statistics
    scratch = read_checkpoint(train(grown, tmp_path / "s1", steps=10, overrides=frozen, progress=False))
    assert not torch.equal(scratch["model"]["head.0.weight"], a["model"]["head.0.weight"])
    assert not torch.equal(scratch["normalizer"]["shift"]["action"], a["normalizer"]["shift"]["action"])
    assert scratch["init_from"] is None


def test_finetune_refuses_another_architecture_and_a_changed_start_on_resume(state_pool, tmp_path):
    first = train(state_pool, tmp_path / "r0", steps=10, overrides=TINY, progress=False)
    with pytest.raises(PolicyError, match="another architecture than this run's .*n_embd"):
        train(state_pool, tmp_path / "r1", steps=10, overrides={**TINY, "n_embd": 64}, progress=False, init_from=first)
    train(state_pool, tmp_path / "r1", steps=10, overrides=TINY, progress=False, init_from=first)
    other = train(state_pool, tmp_path / "other", steps=20, overrides=TINY, progress=False)
    with pytest.raises(PolicyError, match="started from"):
        train(state_pool, tmp_path / "r1", steps=10, overrides=TINY, progress=False, init_from=other)


def test_action_distance_of_base_and_ema(state_pool, tmp_path):
    """0 for an EMA that is the base model; > 0 for one that lags; the pass covers every window."""
    from seil_core.ema import checkpoint_action_distance

    copy = {**TINY, "ema_decay": 0.0, "ema_warmup": "none"}  # tau 0: the EMA is the last iterate
    same = train(state_pool, tmp_path / "same", steps=10, overrides=copy, progress=False)
    assert checkpoint_action_distance(same, state_pool) == pytest.approx(0.0, abs=1e-6)
    lag = {**TINY, "ema_decay": 0.99, "ema_warmup": "none"}
    lagging = train(state_pool, tmp_path / "lag", steps=10, overrides=lag, progress=False)
    assert checkpoint_action_distance(lagging, state_pool) > 1e-3
    from seil_core.dataset import PoolData
    from seil_core.store import open_finished

    data = PoolData(open_finished(state_pool), PolicyConfig.preset("cpu", **TINY))
    assert sum(len(b["task"]) for b in data.every_window(batch_size=7)) == int(sum(data.lengths))
    assert sum(len(b["task"]) for b in data.every_window(limit=10)) == 10  # evenly spaced, for big pools


def test_train_stage_scales_steps_with_the_pool_and_fine_tunes(state_pool, tmp_path):
    """The train-policy stage body: policy.steps_per_episode x pool episodes, capped; with a
    previous round's policy it fine-tunes from it; it reports the steps and M_aug's distance."""
    from types import SimpleNamespace

    from flows.stages import train_body
    from seil_core.config import RunConfig

    pool = SimpleNamespace(path=state_pool)  # 2 tasks x 2 episodes
    scaled = {"train_steps": 2, "steps_per_episode": 2, "max_train_steps": 6, "ema_decay": 0.9}
    cfg = RunConfig.model_validate({"workers": 1, "policy": scaled})
    first = train_body(cfg, str(tmp_path / "r0"), pool, round=0)
    assert (first["steps"], first["pool_episodes"], first["finetuned"]) == (6, 4, False)  # min(6, 2 x 4)
    assert read_checkpoint(first["checkpoint"])["step"] == 6 and first["ema_action_distance"] > 0
    cfg = RunConfig.model_validate({"workers": 1, "policy": {**scaled, "max_train_steps": 20}})
    assert train_body(cfg, str(tmp_path / "r0b"), pool, round=0)["steps"] == 8  # 2 x 4 under the cap
    tuned = train_body(cfg, str(tmp_path / "r1"), pool, round=1, previous=SimpleNamespace(info=first))
    assert tuned["finetuned"] and read_checkpoint(tuned["checkpoint"])["init_from"]["checkpoint"] == first["checkpoint"]
