"""The policy network, its config, the EMA, normalisation and the inference runner (no training)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from seil_core.ema import EMA
from seil_core.normalize import Normalizer
from seil_core.policy import (
    BakuPolicy,
    PolicyError,
    PolicyRunner,
    TemporalAggregator,
    load_policy,
    resize_images,
    snap_gripper,
)
from seil_core.policy_config import PolicyConfig

TINY = dict(
    n_layer=1,
    n_head=2,
    n_embd=32,
    repr_dim=32,
    lang_hidden=32,
    lang_dim=16,
    image_channels=8,
    image_size=32,
    lang_encoder="learned",
)
DIMS = {"joint_states": 7, "gripper_states": 2, "ee_states": 6, "object_states": 16}


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny models: one thread is faster, and much faster on a busy 2-core machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_presets():
    paper = PolicyConfig.preset("paper")
    assert (paper.obs_mode, paper.image_size, paper.image_keys) == ("rgb", 128, ("agentview_rgb", "eye_in_hand_rgb"))
    assert (paper.n_layer, paper.n_head, paper.n_embd, paper.dropout, paper.chunk) == (8, 4, 256, 0.1, 10)
    assert (paper.batch_size, paper.lr, paper.weight_decay, paper.ema_decay, paper.history) == (
        64,
        1e-4,
        1e-4,
        0.999,
        1,
    )
    assert (paper.repr_dim, paper.lang_dim, paper.lang_hidden, paper.temporal_k) == (512, 384, 512, 0.01)
    cpu = PolicyConfig.preset("cpu")
    assert cpu.obs_mode == "state" and cpu.obs_keys == ("joint_states", "gripper_states", "ee_states", "object_states")
    assert PolicyConfig.preset("cpu", obs_mode="rgb").obs_keys == (
        "agentview_rgb",
        "eye_in_hand_rgb",
        "joint_states",
        "gripper_states",
    )


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(dropout=1.5), "dropout must be in \\[0, 1\\), got 1.5"),
        (dict(n_embd=30, n_head=4), "n_embd \\(30\\) must be divisible by n_head \\(4\\)"),
        (dict(image_size=100), "multiple of 8.*got 100"),
        (dict(chunk=0), "chunk must be >= 1, got 0"),
        (dict(ema_decay=1.0), "ema_decay must be in \\[0, 1\\), got 1.0"),
        (dict(lr=0), "lr must be > 0, got 0"),
        (dict(obs_mode="depth"), "depth"),
        (dict(learning_rate=1e-3), "learning_rate"),
    ],
)
def test_config_errors_name_the_value(bad, match):
    with pytest.raises(ValueError, match=match):
        PolicyConfig.preset("cpu", **bad)


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset 'gpu'; valid presets: paper, cpu"):
        PolicyConfig.preset("gpu")


def _obs(cfg: PolicyConfig, B: int, h: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    obs = {}
    for k in cfg.obs_keys:
        if k in cfg.image_keys:
            obs[k] = torch.randint(0, 256, (B, h, cfg.image_size, cfg.image_size, 3), dtype=torch.uint8, generator=gen)
        else:
            obs[k] = torch.randn(B, h, DIMS[k], generator=gen)
    return obs


@pytest.mark.parametrize("obs_mode", ["state", "rgb"])
def test_forward_shapes_and_causality(obs_mode):
    cfg = PolicyConfig.preset("cpu", **TINY, obs_mode=obs_mode, history=3, dropout=0.0)
    torch.manual_seed(0)
    model = BakuPolicy(cfg, n_tasks=3, lowdim_dims=DIMS).eval()
    gen = torch.Generator().manual_seed(0)
    obs = _obs(cfg, 2, 3, gen)
    task = torch.tensor([0, 2])
    out = model(obs, task)
    assert out.shape == (2, 3, cfg.chunk, 7)
    assert out.abs().max() <= 1  # tanh head
    # frame j's chunk sees frames <= j only: changing the last frame leaves frames 0, 1 as they were
    changed = {k: v.clone() for k, v in obs.items()}
    for v in changed.values():
        v[:, -1] = v[:, -1].flip(0) if v.dtype == torch.uint8 else v[:, -1] + 1
    out2 = model(changed, task)
    torch.testing.assert_close(out2[:, :2], out[:, :2])
    assert not torch.allclose(out2[:, 2], out[:, 2])
    # the task conditions the output
    assert not torch.allclose(model(obs, torch.tensor([1, 1])), model(obs, torch.tensor([2, 2])))


def test_sentence_embeddings_are_a_frozen_buffer():
    cfg = PolicyConfig.preset("cpu", **{**TINY, "lang_encoder": "minilm"})
    emb = torch.randn(2, cfg.lang_dim)
    model = BakuPolicy(cfg, 2, DIMS, task_embeddings=emb)
    assert "task_embedding" in dict(model.named_buffers())
    assert "task_embedding" not in dict(model.named_parameters())
    with pytest.raises(PolicyError, match="task embeddings have shape"):
        BakuPolicy(cfg, 3, DIMS, task_embeddings=emb)


def test_aggregation_math():
    """ACT's weights on a hand-made sequence of chunks: exp(-k i), i = 0 for the oldest prediction."""
    k, chunk = 0.5, 3
    agg = TemporalAggregator(chunk, k)
    chunks = [np.full((chunk, 1), 10.0 * t) + np.arange(chunk)[:, None] for t in range(5)]  # chunk t, offset i: 10t + i
    got = [agg.step(c)[0] for c in chunks]
    w = np.exp(-k * np.arange(3))
    assert got[0] == pytest.approx(0.0)  # only chunk 0, offset 0
    assert got[1] == pytest.approx((w[0] * 1 + w[1] * 10) / w[:2].sum())  # chunk 0 offset 1 (oldest), chunk 1 offset 0
    assert got[2] == pytest.approx((w[0] * 2 + w[1] * 11 + w[2] * 20) / w.sum())
    assert got[4] == pytest.approx((w[0] * 22 + w[1] * 31 + w[2] * 40) / w.sum())  # chunk 1 has run out
    agg.reset()
    assert agg.step(chunks[3])[0] == pytest.approx(30.0)


class _Scripted(nn.Module):
    """A stand-in model whose n-th call returns chunk n: action value 100 n + offset."""

    def __init__(self, chunk: int):
        super().__init__()
        self.chunk, self.calls = chunk, 0

    def forward(self, obs, task):
        h = next(iter(obs.values())).shape[1]
        c = 100.0 * self.calls + torch.arange(self.chunk, dtype=torch.float32)
        self.calls += 1
        return c[None, None, :, None].expand(1, h, self.chunk, 7)


def _runner(execution: str, chunk: int = 4) -> PolicyRunner:
    cfg = PolicyConfig.preset("cpu", **TINY, chunk=chunk, temporal_k=0.01)
    return PolicyRunner(
        _Scripted(chunk),
        cfg,
        Normalizer({}, {}),
        task_indices=[3, 5],
        task_names=["a", "b"],
        instructions=["do a", "do b"],
        suite="libero_object",
        obs_shapes={k: (DIMS[k],) for k in cfg.obs_keys},
        execution=execution,
    )


def _step_obs():
    return {k: np.zeros(DIMS[k], np.float32) for k in DIMS}


def test_execution_modes():
    chunked = _runner("chunk")
    chunked.reset("b")
    got = [chunked.act(_step_obs())[0] for _ in range(6)]
    assert got == [0, 1, 2, 3, 100, 101] and chunked.model.calls == 2
    first = _runner("first")
    first.reset(5)
    assert [first.act(_step_obs())[0] for _ in range(3)] == [0, 100, 200]
    agg = _runner("aggregate")
    agg.reset(3)
    a0, a1 = agg.act(_step_obs()), agg.act(_step_obs())
    w = np.exp(-0.01 * np.arange(2))
    assert a0.shape == (7,) and a0[0] == 0
    assert a1[0] == pytest.approx((w[0] * 1 + w[1] * 100) / w.sum())
    with pytest.raises(ValueError, match="execution must be one of aggregate, chunk, first; got 'all'"):
        agg.execution = "all"


@pytest.mark.parametrize("obs_mode", ["state", "rgb"])
def test_runner_traced_forward_is_bit_identical_to_the_module(obs_mode):
    cfg = PolicyConfig.preset("cpu", **TINY, obs_mode=obs_mode, dropout=0.0)
    torch.manual_seed(0)
    model = BakuPolicy(cfg, n_tasks=2, lowdim_dims=DIMS).eval()
    norm = Normalizer({}, {})
    images = cfg.image_keys if obs_mode == "rgb" else ()
    lowdim = [k for k in cfg.obs_keys if k not in images]
    shapes = {k: (DIMS[k],) for k in lowdim} | {k: None for k in images}
    runner = PolicyRunner(
        model, cfg, norm, task_indices=[0, 1], task_names=["a", "b"], instructions=["do a", "do b"],
        suite="libero_object", obs_shapes=shapes,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    for task in (0, 1, 0):
        runner.reset(task)
        for _ in range(4):
            obs = {k: rng.normal(size=DIMS[k]).astype(np.float32) for k in lowdim}
            obs.update({k: rng.integers(0, 256, (cfg.image_size,) * 2 + (3,), dtype=np.uint8) for k in images})
            got = runner.predict_chunk(obs)
            batch = {k: torch.from_numpy(np.asarray(v)[None, None]) for k, v in runner._history[-1].items()}
            with torch.no_grad():
                want = norm.unnormalize("action", model(batch, torch.tensor([task]))[0, -1].numpy())
            np.testing.assert_array_equal(got, want)  # bit for bit, every step and task
    assert len(runner._traced) == 1  # one trace for one input shape


def test_gripper_command_snapped_to_open_hold_close():
    a = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0, 0.02])
    out = snap_gripper(a)
    assert out.tolist() == [0.3, -0.2, 0.1, 0.0, 0.0, 0.0, 0.0] and a[-1] == 0.02  # a copy
    assert [snap_gripper(np.r_[np.zeros(6), g])[-1] for g in (-3, -0.7, -0.4, 0.49, 0.6, 5)] == [-1, -1, 0, 0, 1, 1]
    agg = _runner("aggregate")  # the scripted chunks' gripper entries: 0, then ~50
    agg.reset(3)
    assert [agg.act(_step_obs())[-1] for _ in range(2)] == [0.0, 1.0]


def test_runner_errors():
    r = _runner("aggregate")
    with pytest.raises(PolicyError, match="call reset"):
        r.act(_step_obs())
    with pytest.raises(PolicyError, match="task 'c' is not one this policy was trained on.*3: a, 5: b"):
        r.reset("c")
    with pytest.raises(PolicyError, match="task 0 is not one"):
        r.reset(0)
    r.reset("a")
    obs = _step_obs()
    del obs["object_states"]
    with pytest.raises(PolicyError, match="no key 'object_states'"):
        r.act(obs)
    with pytest.raises(PolicyError, match="'joint_states' has shape \\(8,\\); the policy was trained on \\(7,\\)"):
        r.act({**_step_obs(), "joint_states": np.zeros(8, np.float32)})


def test_ema_formula_and_state():
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4))
    ema = EMA(model, tau=0.9, warmup=False)
    before = [p.detach().clone() for p in ema.model.parameters()]
    with torch.no_grad():
        for p in model.parameters():
            p.add_(1.0)
    model.train()(torch.randn(8, 3))  # moves the BatchNorm running stats (buffers)
    ema.update(model)
    for b, e, p in zip(before, ema.model.parameters(), model.parameters()):
        torch.testing.assert_close(e, 0.9 * b + 0.1 * p, rtol=0, atol=1e-6)
        assert not e.requires_grad
    for e, b in zip(ema.model.buffers(), model.buffers()):
        assert torch.equal(e, b)
    other = EMA(model, tau=0.5)
    other.load_state_dict(ema.state_dict())
    assert other.tau == 0.9
    assert all(torch.equal(a, b) for a, b in zip(other.model.state_dict().values(), ema.model.state_dict().values()))
    with pytest.raises(ValueError, match="tau must be in \\[0, 1\\), got 1.5"):
        EMA(model, 1.5)


def test_ema_warmup_reaches_tau_and_forgets_the_initial_weights():
    torch.manual_seed(0)
    model = nn.Linear(3, 2)
    ema = EMA(model, tau=0.999)
    init = [p.detach().clone() for p in ema.model.parameters()]
    with torch.no_grad():
        for p in model.parameters():
            p.add_(1.0)
    ema.update(model)
    assert ema.decay() == pytest.approx(2 / 11)
    for i, e, p in zip(init, ema.model.parameters(), model.parameters()):
        torch.testing.assert_close(e, 2 / 11 * i + 9 / 11 * p, rtol=0, atol=1e-6)
    for _ in range(1999):
        ema.update(model)
    # after 2000 updates the initial weights' share is below 1e-3 (0.999**2000 = 13.5% without warm-up)
    share = [
        ((p - e) / (p - i)).abs().max().item() for i, e, p in zip(init, ema.model.parameters(), model.parameters())
    ]
    assert max(share) < 1e-3
    assert ema.decay() < 0.999
    ema.updates = 9000
    ema.update(model)
    assert ema.decay() == 0.999
    restored = EMA(model, tau=0.5, warmup=False)
    restored.load_state_dict(ema.state_dict())
    assert (restored.tau, restored.warmup, restored.updates) == (0.999, "timm", 9001)


def test_normalizer():
    rng = np.random.default_rng(0)
    action = rng.uniform(-0.5, 0.8, (50, 7)).astype(np.float32)
    action[:, 3] = 0.2  # constant dim
    obs = rng.normal(3, 2, (50, 4)).astype(np.float32)
    obs[:, 1] = 5.0
    n = Normalizer.fit({"action": action, "x": obs}, action_norm="minmax", obs_norm="standard")
    a = n.normalize("action", action)
    assert a[:, [0, 1, 2, 4, 5, 6]].min() == pytest.approx(-1, abs=1e-5)
    assert a[:, [0, 1, 2, 4, 5, 6]].max() == pytest.approx(1, abs=1e-5)
    assert np.allclose(a[:, 3], 0)
    np.testing.assert_allclose(n.unnormalize("action", a), action, atol=1e-6)
    x = n.normalize("x", obs)
    assert np.allclose(x[:, 1], 0) and abs(x[:, 0].mean()) < 1e-5
    assert Normalizer.from_state_dict(n.state_dict()).normalize("x", obs) == pytest.approx(x)
    ident = Normalizer.fit({"action": action, "x": obs}, action_norm="none", obs_norm="none")
    assert np.array_equal(ident.normalize("action", action), action) and np.array_equal(ident.normalize("x", obs), obs)


def test_resize_images():
    img = np.zeros((2, 64, 64, 3), np.uint8)
    img[:, :32] = 200
    out = resize_images(img, 32)
    assert out.shape == (2, 32, 32, 3) and out.dtype == np.uint8
    assert out[:, :16].min() == 200 and out[:, 16:].max() == 0
    assert resize_images(out, 32) is out


def test_load_policy_bad_files(tmp_path):
    with pytest.raises(PolicyError, match="no such checkpoint file"):
        load_policy(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(PolicyError, match="not a readable torch checkpoint"):
        load_policy(junk)
    other = tmp_path / "other.pt"
    torch.save({"format": "seil-selector", "model": {}}, other)
    with pytest.raises(PolicyError, match="not a SEIL policy checkpoint \\(format 'seil-selector'"):
        load_policy(other)


@pytest.mark.slow
def test_minilm_embeddings():
    """The real all-MiniLM-L6-v2 (skipped where not installed): 384-d, unit norm, cached per text."""
    from seil_core import language

    if not language.minilm_available():
        pytest.skip("sentence encoder not installed")
    e = language.embed_instructions(
        [
            "pick up the milk and place it in the basket",
            "pick up the butter and place it in the basket",
            "pick up the milk and place it in the basket",
        ]
    )
    assert e.shape == (3, 384) and e.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1, atol=1e-4)
    assert np.array_equal(e[0], e[2]) and not np.allclose(e[0], e[1])
    assert language._embed_one.cache_info().currsize >= 2


def test_ema_debias_averages_the_iterates_without_the_initial_weights():
    """'debias': after n updates the EMA is sum_i tau^(n-i) theta_i / sum_i tau^(n-i) (Adam's bias
    correction), with no share of the weights it was copied from; 'none' keeps tau^n of them."""
    torch.manual_seed(0)
    model = nn.Linear(3, 2)
    init = [p.detach().clone() for p in model.parameters()]
    debiased, plain = EMA(model, tau=0.9, warmup="debias"), EMA(model, tau=0.9, warmup="none")
    iterates = []
    with torch.no_grad():
        for i in range(5):
            for p in model.parameters():
                p.add_(float(i + 1))
            iterates.append([p.detach().clone() for p in model.parameters()])
            debiased.update(model)
            plain.update(model)
    assert debiased.decay() == pytest.approx(0.9 * (1 - 0.9**4) / (1 - 0.9**5))
    w = torch.tensor([0.9 ** (4 - i) for i in range(5)])
    for j, e in enumerate(debiased.model.parameters()):
        expect = sum(w[i] * iterates[i][j] for i in range(5)) / w.sum()
        torch.testing.assert_close(e, expect)
    for j, e in enumerate(plain.model.parameters()):
        expect = 0.9**5 * init[j] + sum(0.1 * 0.9 ** (4 - i) * iterates[i][j] for i in range(5))
        torch.testing.assert_close(e, expect)
    with pytest.raises(ValueError, match="warm-up must be one of none, timm, debias, got 'x'"):
        EMA(model, warmup="x")


@pytest.mark.parametrize("execution", ["aggregate", "chunk", "first"])
def test_episodes_side_by_side_act_as_alone(execution):
    """PolicyRunner.actions over several episodes: one episode alone is act() bit for bit; in a
    batch each episode's actions are its own (its history, task and aggregation), to float
    precision, with one forward pass per step."""
    cfg = PolicyConfig.preset("cpu", **TINY, obs_mode="state", dropout=0.0)
    torch.manual_seed(0)
    model = BakuPolicy(cfg, n_tasks=2, lowdim_dims=DIMS).eval()
    shapes = {k: (DIMS[k],) for k in cfg.obs_keys}

    def runner():
        return PolicyRunner(
            model, cfg, Normalizer({}, {}), task_indices=[0, 1], task_names=["a", "b"],
            instructions=["do a", "do b"], suite="libero_object", obs_shapes=shapes, execution=execution,
        )  # fmt: skip

    rng = np.random.default_rng(1)
    tasks = [0, 1, 1, 0, 1]
    obs = [[{k: rng.normal(size=DIMS[k]).astype(np.float32) for k in cfg.obs_keys} for _ in tasks] for _ in range(12)]
    alone = []
    for i, task in enumerate(tasks):
        one = runner()
        one.reset(task)
        alone.append(np.stack([one.act(obs[t][i]) for t in range(12)]))
    single = runner()
    state = single.start(tasks[0])
    solo = []
    for t in range(12):
        single.observe(state, obs[t][0])
        solo.append(single.actions([state])[0])
    np.testing.assert_array_equal(np.stack(solo), alone[0])  # a batch of one is act(), bit for bit
    batched = runner()
    calls = []
    batched._forward = lambda b, task, f=batched._forward: calls.append(len(task)) or f(b, task)
    states = [batched.start(task) for task in tasks]
    together = [[] for _ in tasks]
    for t in range(12):
        for st, o in zip(states, obs[t]):
            batched.observe(st, o)
        for i, a in enumerate(batched.actions(states)):
            together[i].append(a)
    for i in range(len(tasks)):
        np.testing.assert_allclose(np.stack(together[i]), alone[i], rtol=0, atol=1e-5)
    assert not np.allclose(alone[0], alone[1])  # the episodes' actions are their own
    want = [5] * 12 if execution != "chunk" else [5 if t % cfg.chunk == 0 else None for t in range(12)]
    assert calls == [c for c in want if c is not None]  # one pass per step over every episode
