"""The policy: BAKU (Haldar et al. 2024), a multi-task transformer over observation and prompt tokens.

Per observation frame the trunk sees one token per camera (a shared ResNet-18-stem encoder with
GroupNorm and FiLM from the instruction), one proprio token (joint + gripper MLP) and, in `state`
mode, one state token (ee pose + object states MLP), followed by a learned action token. The
sequence starts with the instruction's prompt token. A causal GPT reads it; the output at each
action token goes through a deterministic MLP head with tanh to a chunk of `chunk` normalised
actions. At inference (`PolicyRunner`) the chunks predicted at successive steps are combined by
ACT-style temporal aggregation. The gripper dimension of the action sent to the env is snapped to
-1 (open), 0 (hold) or +1 (close), the three commands robosuite's Panda gripper distinguishes: it
integrates only the action's sign, so a regressed 0.02 where the demos held still (a pre-shaped
grasp, as the scripted experts use for bowls) closes the hand (libero_spatial round-0 policy,
seed 0: 0% without the snap, 10% with it, the same checkpoint and states).

Checkpoints are written by `seil_core.train`; `load_policy` turns one into a `PolicyRunner` (the
base weights, or the EMA copy with `ema=True`).
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from seil_core.errors import PolicyError
from seil_core.normalize import Normalizer
from seil_core.policy_config import PolicyConfig

CHECKPOINT_FORMAT = "seil-policy"
CHECKPOINT_VERSION = 1
EXECUTIONS = ("aggregate", "chunk", "first")


# ---------------------------------------------------------------------------------------------- modules
def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (none after the last), BAKU's MLP."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def _group_norm(channels: int) -> nn.GroupNorm:
    # BAKU's batch_norm_to_group_norm lookup: 8 channels a group up to 64 channels (64 -> 8 groups),
    # 16 a group above (128 -> 8, 256 -> 16, 512 -> 32)
    return nn.GroupNorm(max(1, channels // 8 if channels <= 64 else channels // 16), channels)


class _BasicBlock(nn.Module):
    """ResNet-18's basic block with GroupNorm."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.norm1 = _group_norm(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.norm2 = _group_norm(c_out)
        self.down = None
        if stride != 1 or c_in != c_out:
            self.down = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), _group_norm(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        return F.relu(h + (x if self.down is None else self.down(x)))


class SpatialSoftmax(nn.Module):
    """Keypoints: a 1x1 conv to `num_kp` maps, softmax over each map, expected (x, y) in [-1, 1]."""

    def __init__(self, channels: int, height: int, width: int, num_kp: int):
        super().__init__()
        self.conv = nn.Conv2d(channels, num_kp, 1)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("pos", torch.stack([xs.reshape(-1), ys.reshape(-1)], 1))  # (H*W, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        attention = F.softmax(self.conv(x).flatten(2), dim=-1)  # (N, K, H*W)
        return (attention @ self.pos).flatten(1)  # (N, 2K): x, y per keypoint


class ImageEncoder(nn.Module):
    """ResNet-18 stem + layer1 + layer2 (GroupNorm), FiLM after each of the four residual blocks,
    spatial-softmax projection to `out_dim` (BAKU's ResnetEncoder, from scratch)."""

    def __init__(self, image_size: int, channels: int, out_dim: int, film_dim: int | None):
        super().__init__()
        c1, c2 = channels, 2 * channels
        self.stem = nn.Sequential(
            nn.Conv2d(3, c1, 7, 2, 3, bias=False), _group_norm(c1), nn.ReLU(), nn.MaxPool2d(3, 2, 1)
        )
        self.blocks = nn.ModuleList(
            [_BasicBlock(c1, c1, 1), _BasicBlock(c1, c1, 1), _BasicBlock(c1, c2, 2), _BasicBlock(c2, c2, 1)]
        )
        self.films = None
        if film_dim is not None:
            self.films = nn.ModuleList([nn.Linear(film_dim, 2 * c) for c in (c1, c1, c2, c2)])
        side = image_size // 8
        self.keypoints = SpatialSoftmax(c2, side, side, out_dim // 2)
        self.project = nn.Linear(out_dim, out_dim)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, images: torch.Tensor, film: torch.Tensor | None) -> torch.Tensor:
        """images (N, H, W, 3) uint8, film (N, film_dim) -> (N, out_dim)."""
        h = self.stem(images.permute(0, 3, 1, 2).float() / 255.0)
        for i, block in enumerate(self.blocks):
            h = block(h)
            if self.films is not None and film is not None:
                beta, gamma = self.films[i](film)[:, :, None, None].chunk(2, dim=1)
                h = (1 + gamma) * h + beta
        return self.project(self.keypoints(h))


class _Block(nn.Module):
    """Pre-LayerNorm transformer block with causal self-attention (nanoGPT, as in BAKU)."""

    def __init__(self, dim: int, heads: int, dropout: float):
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.ln_1 = nn.LayerNorm(dim)
        self.c_attn = nn.Linear(dim, 3 * dim)
        self.attn_proj = nn.Linear(dim, dim)
        self.ln_2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(
            nn.Linear(dim, 4 * dim), nn.GELU(approximate="tanh"), nn.Linear(4 * dim, dim), nn.Dropout(dropout)
        )
        self.resid_drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, T, C = x.shape
        q, k, v = self.c_attn(self.ln_1(x)).view(B, T, 3, self.heads, C // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, is_causal=True, dropout_p=self.dropout if self.training else 0.0)
        x = x + self.resid_drop(self.attn_proj(y.transpose(1, 2).reshape(B, T, C)))
        return x + self.mlp(self.ln_2(x))


class GPT(nn.Module):
    """Causal transformer: input projection, learned positions, blocks, final LayerNorm and projection."""

    def __init__(self, in_dim: int, dim: int, layers: int, heads: int, dropout: float, block_size: int):
        super().__init__()
        self.wte = nn.Linear(in_dim, dim)
        self.wpe = nn.Embedding(block_size, dim)
        self.drop = nn.Dropout(dropout)
        self.blocks = nn.ModuleList([_Block(dim, heads, dropout) for _ in range(layers)])
        self.ln_f = nn.LayerNorm(dim)
        self.head = nn.Linear(dim, dim, bias=False)
        nn.init.normal_(self.wpe.weight, std=0.02)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        T = x.shape[1]
        if T > self.wpe.num_embeddings:
            raise PolicyError(f"sequence of {T} tokens exceeds the trunk's block size {self.wpe.num_embeddings}")
        h = self.drop(self.wte(x) + self.wpe.weight[:T])
        for block in self.blocks:
            h = block(h)
        return self.head(self.ln_f(h))


class BakuPolicy(nn.Module):
    """BAKU: observation encoders + prompt token + causal GPT + action-chunk head.

    `lowdim_dims`: per-step size of each low-dim key the config reads. `task_embeddings`: the
    (n_tasks, lang_dim) sentence embeddings of the tasks' instructions (a frozen buffer), or None
    for a learned embedding per task."""

    def __init__(
        self,
        config: PolicyConfig,
        n_tasks: int,
        lowdim_dims: dict[str, int],
        task_embeddings: torch.Tensor | None = None,
    ):
        super().__init__()
        cfg = self.config = config
        if n_tasks < 1:
            raise PolicyError(f"a policy needs at least one task, got {n_tasks}")
        self.n_tasks = n_tasks
        if task_embeddings is None:
            self.task_embedding = nn.Parameter(torch.randn(n_tasks, cfg.lang_dim) / math.sqrt(cfg.lang_dim))
        else:
            if tuple(task_embeddings.shape) != (n_tasks, cfg.lang_dim):
                raise PolicyError(
                    f"task embeddings have shape {tuple(task_embeddings.shape)}; expected ({n_tasks}, {cfg.lang_dim})"
                )
            self.register_buffer("task_embedding", task_embeddings.detach().float().clone())
        self.lang = _mlp([cfg.lang_dim, cfg.lang_hidden, cfg.repr_dim])
        missing = [
            k for k in (*cfg.proprio_keys, *(cfg.state_keys if cfg.obs_mode == "state" else ())) if k not in lowdim_dims
        ]
        if missing:
            raise PolicyError(f"no size given for low-dim key(s) {missing}")
        self.image_encoder = None
        if cfg.obs_mode == "rgb":
            self.image_encoder = ImageEncoder(
                cfg.image_size, cfg.image_channels, cfg.repr_dim, cfg.repr_dim if cfg.film else None
            )
        self.proprio = (
            _mlp([sum(lowdim_dims[k] for k in cfg.proprio_keys), cfg.repr_dim, cfg.repr_dim])
            if cfg.proprio_keys
            else None
        )
        self.state = None
        if cfg.obs_mode == "state" and cfg.state_keys:
            self.state = _mlp([sum(lowdim_dims[k] for k in cfg.state_keys), cfg.repr_dim, cfg.repr_dim])
        self.action_token = nn.Parameter(torch.randn(cfg.repr_dim))
        self.trunk = GPT(
            cfg.repr_dim,
            cfg.n_embd,
            cfg.n_layer,
            cfg.n_head,
            cfg.dropout,
            block_size=1 + cfg.history * (cfg.tokens_per_step + 1),
        )
        head = _mlp([cfg.n_embd] + [cfg.n_embd] * cfg.head_layers + [cfg.chunk * cfg.action_dim])
        self.head = nn.Sequential(*head, nn.Tanh())
        self._init_linear(cfg.n_layer)

    def _init_linear(self, n_layer: int) -> None:
        # BAKU: orthogonal Linear weights and zero biases everywhere but the image encoder (utils.weight_init)
        for name, m in self.named_modules():
            if isinstance(m, nn.Linear) and not name.startswith("image_encoder"):
                nn.init.orthogonal_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def forward(self, obs: dict[str, torch.Tensor], task: torch.Tensor) -> torch.Tensor:
        """obs: key -> (B, history, ...) (images uint8 (B, h, H, W, 3), low-dim normalised float);
        task: (B,) task rows. Returns (B, history, chunk, action_dim) normalised actions, one chunk
        per frame (frame j sees frames <= j only)."""
        cfg = self.config
        lang = self.lang(self.task_embedding[task])  # (B, repr)
        B, h = task.shape[0], obs[cfg.obs_keys[0]].shape[1]
        tokens = []
        if cfg.obs_mode == "rgb":
            film = lang.repeat_interleave(h, dim=0) if cfg.film else None
            for key in cfg.image_keys:
                images = obs[key].flatten(0, 1)
                tokens.append(self.image_encoder(images, film).view(B, h, -1))
        if self.proprio is not None:
            tokens.append(self.proprio(torch.cat([obs[k] for k in cfg.proprio_keys], dim=-1)))
        if self.state is not None:
            tokens.append(self.state(torch.cat([obs[k] for k in cfg.state_keys], dim=-1)))
        tokens.append(self.action_token.expand(B, h, -1))
        per_step = torch.stack(tokens, dim=2)  # (B, h, tokens_per_step + 1, repr)
        sequence = torch.cat([lang[:, None], per_step.flatten(1, 2)], dim=1)
        features = self.trunk(sequence)[:, 1:].view(B, h, len(tokens), -1)[:, :, -1]  # at the action tokens
        return self.head(features).view(B, h, cfg.chunk, cfg.action_dim)


def resize_images(images: np.ndarray, size: int) -> np.ndarray:
    """(N, H, W, 3) uint8 -> (N, size, size, 3) uint8, area interpolation; unchanged if already that size."""
    if images.shape[1:3] == (size, size):
        return images
    out = np.empty((len(images), size, size, 3), np.uint8)
    for i in range(0, len(images), 512):
        x = torch.from_numpy(np.ascontiguousarray(images[i : i + 512])).permute(0, 3, 1, 2).float()
        y = F.interpolate(x, size=(size, size), mode="area")
        out[i : i + 512] = y.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
    return out


# ---------------------------------------------------------------------------------------------- inference
class TemporalAggregator:
    """ACT's temporal ensembling: the action for step t averages every chunk predicted at steps
    t' in (t - chunk, t] at its offset t - t', with weights exp(-k * i), i = 0 for the OLDEST
    prediction (ACT and BAKU weight the oldest most), normalised to sum 1."""

    def __init__(self, chunk: int, k: float):
        self.chunk, self.k = chunk, k
        # the weights of 1..chunk live predictions and their sums, computed once
        self._w = [np.exp(-k * np.arange(n))[:, None] for n in range(chunk + 1)]
        self._wsum = [w.sum() for w in self._w]
        self.reset()

    def reset(self) -> None:
        self.t = 0
        self._buf: np.ndarray | None = None  # (chunk, chunk, action_dim): the chunk predicted at t' in slot t' % chunk

    def _rows(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        # (slot, offset) of every live prediction for step t, oldest first: t' = max(0, t - chunk + 1) .. t
        key = t if t < self.chunk else self.chunk + t % self.chunk
        cached = _AGG_INDEX.get((self.chunk, key))
        if cached is None:
            t0 = np.arange(max(0, t - self.chunk + 1), t + 1)
            cached = _AGG_INDEX[(self.chunk, key)] = (t0 % self.chunk, t - t0)
        return cached

    def record(self, chunk: np.ndarray) -> None:
        """Keep the chunk predicted now (chunk, action_dim); `combine` then gives this step's action."""
        if self._buf is None:
            self._buf = np.empty((self.chunk, *np.shape(chunk)), np.float64)
        self._buf[self.t % self.chunk] = chunk
        self.t += 1

    def step(self, chunk: np.ndarray) -> np.ndarray:
        """Record the chunk predicted now (chunk, action_dim) and return this step's action."""
        self.record(chunk)
        return self.combine([self])[0]

    def combine(self, aggregators: Sequence[TemporalAggregator]) -> np.ndarray:
        """This step's action of each aggregator (every one recorded its chunk at the same step as
        this one, with the same chunk and k), (len, action_dim): one weighted sum over all of them,
        each row bit for bit what it alone would give."""
        t = self.t - 1
        slots, offsets = self._rows(t)
        rows = np.stack([a._buf for a in aggregators])[:, slots, offsets]  # (len, n, action_dim), oldest first
        n = rows.shape[1]
        return (self._w[n] * rows).sum(1) / self._wsum[n]


_AGG_INDEX: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


class EpisodeState:
    """One episode's memory in a PolicyRunner: its task row, observation history, temporal
    aggregation and (execution 'chunk') queued actions."""

    def __init__(self, task: int, history: int, chunk: int, temporal_k: float):
        self.task = task
        self.history: deque[dict[str, np.ndarray]] = deque(maxlen=history)
        self.aggregator = TemporalAggregator(chunk, temporal_k)
        self.queue: deque[np.ndarray] = deque()


class PolicyRunner:
    """One policy acting in an env: `reset(task)` at the start of each episode, then `act(obs)`
    per step. `execution`: 'aggregate' (temporal aggregation, the default), 'chunk' (predict a
    chunk, execute it open-loop, predict again) or 'first' (first action of a fresh chunk every
    step; the CPU prototype measured 0% with it).

    Several episodes at once (a worker stepping envs side by side): `start(task)` gives each its
    `EpisodeState`; per step, `observe(state, obs)` for each, then `actions(states)`, which runs
    one forward pass over every episode that needs a prediction. Alone, an episode's actions are
    bit for bit those of `act`; in a batch they differ at float precision (the matrix products of
    a batch of 1-3 rows round differently from those of 4 or more)."""

    def __init__(
        self,
        model: BakuPolicy,
        config: PolicyConfig,
        normalizer: Normalizer,
        *,
        task_indices: list[int],
        task_names: list[str],
        instructions: list[str],
        suite: str | None,
        obs_shapes: dict[str, tuple[int, ...]],
        execution: str = "aggregate",
        device: str = "cpu",
        source: str = "",
    ):
        self.model = model.to(device).eval()
        self.config, self.normalizer = config, normalizer
        self.obs_mode = config.obs_mode
        self.suite = suite
        self.task_indices, self.task_names, self.instructions = list(task_indices), list(task_names), list(instructions)
        self.obs_shapes = dict(obs_shapes)
        self.device = torch.device(device)
        self.source = source
        self.execution = execution
        self._episode: EpisodeState | None = None  # the episode of reset()/act()
        self._traced: dict[tuple, torch.jit.ScriptModule] = {}  # input shapes -> the traced model

    @property
    def execution(self) -> str:
        return self._execution

    @execution.setter
    def execution(self, value: str) -> None:
        if value not in EXECUTIONS:
            raise ValueError(f"execution must be one of {', '.join(EXECUTIONS)}; got {value!r}")
        self._execution = value

    def __repr__(self) -> str:
        return (
            f"PolicyRunner({self.source!r}, obs_mode={self.obs_mode!r}, suite={self.suite!r}, "
            f"tasks={len(self.task_names)}, execution={self.execution!r})"
        )

    def task_row(self, task: int | str) -> int:
        """The row of `task` (suite task index or task name) in this policy's task table."""
        if isinstance(task, (int, np.integer)) and not isinstance(task, bool):
            if int(task) in self.task_indices:
                return self.task_indices.index(int(task))
        elif isinstance(task, str) and task in self.task_names:
            return self.task_names.index(task)
        known = ", ".join(f"{i}: {n}" for i, n in zip(self.task_indices, self.task_names))
        raise PolicyError(f"task {task!r} is not one this policy was trained on ({self.source}); known tasks: {known}")

    def start(self, task: int | str) -> EpisodeState:
        """A new episode of `task` (suite index or name), with empty history and aggregation."""
        cfg = self.config
        return EpisodeState(self.task_row(task), cfg.history, cfg.chunk, cfg.temporal_k)

    def reset(self, task: int | str) -> None:
        """Start an episode of `task` (suite index or name): clears the history and aggregation buffers."""
        self._episode = self.start(task)

    @property
    def _task(self) -> int | None:
        return None if self._episode is None else self._episode.task

    @property
    def _history(self) -> deque:
        return self._episode.history

    def _frame(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        frame = {}
        for key in self.config.obs_keys:
            if key not in obs:
                raise PolicyError(
                    f"observation has no key {key!r} (got {sorted(obs)}); this {self.obs_mode}-mode "
                    f"policy reads {list(self.config.obs_keys)}"
                )
            x = np.asarray(obs[key])
            want = self.obs_shapes[key]
            if key in self.config.image_keys and self.obs_mode == "rgb":
                if x.ndim != 3 or x.shape[2] != 3 or x.dtype != np.uint8:
                    raise PolicyError(f"observation {key!r} must be (H, W, 3) uint8, got {x.shape} {x.dtype}")
                x = resize_images(x[None], self.config.image_size)[0]
            else:
                if x.shape != want:
                    raise PolicyError(f"observation {key!r} has shape {x.shape}; the policy was trained on {want}")
                if not np.isfinite(x).all():
                    raise PolicyError(f"observation {key!r} has non-finite values")
                x = self.normalizer.normalize(key, x)
            frame[key] = x
        return frame

    def observe(self, state: EpisodeState, obs: dict[str, np.ndarray]) -> None:
        """Add this step's observation to the episode's history (checked: PolicyError if bad)."""
        state.history.append(self._frame(obs))

    def _current(self) -> EpisodeState:
        if self._episode is None:
            raise PolicyError("call reset(task) before act()")
        return self._episode

    @torch.no_grad()
    def predict_chunks(self, states: Sequence[EpisodeState]) -> np.ndarray:
        """The chunk each episode's history predicts now, (len(states), chunk, 7) un-normalised,
        by one forward pass (episodes whose histories differ in length: one pass per length)."""
        out = np.empty((len(states), self.config.chunk, self.config.action_dim), np.float32)
        by_length: dict[int, list[int]] = {}
        for i, st in enumerate(states):
            by_length.setdefault(len(st.history), []).append(i)
        for rows in by_length.values():
            # (len(rows), history, ...) per key, in one call (np.array of the frames' arrays)
            batch = {
                k: torch.from_numpy(np.array([[f[k] for f in states[i].history] for i in rows])).to(self.device)
                for k in self.config.obs_keys
            }
            task = torch.tensor([states[i].task for i in rows], device=self.device)
            chunks = self._forward(batch, task)[:, -1].cpu().numpy()
            out[rows] = self.normalizer.unnormalize("action", chunks)
        return out

    def predict_chunk(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Add `obs` to the history and return the chunk predicted from it, (chunk, 7) un-normalised."""
        state = self._current()
        self.observe(state, obs)
        return self.predict_chunks([state])[0]

    def _forward(self, batch: dict[str, torch.Tensor], task: torch.Tensor) -> torch.Tensor:
        """The model's forward pass, traced (`torch.jit.trace`) once per input shape and dtype. The
        trace runs the same operations in the same order, so its outputs are bit-identical to the
        module's (tests/test_policy.py); it skips the per-module Python dispatch that dominates a
        small model's step on a CPU (the `cpu` preset's act: about 2x faster, bench/rollout.py)."""
        if not isinstance(self.model, BakuPolicy):  # any other module: its forward may not be pure
            return self.model(batch, task)
        key = tuple((k, tuple(v.shape), v.dtype) for k, v in batch.items())
        traced = self._traced.get(key)
        if traced is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", torch.jit.TracerWarning)  # shapes are fixed per trace
                # torch 2.13 marks jit tracing deprecated (for torch.compile, which needs a C++
                # compiler at run time, and torch.export); it works on the pinned version
                warnings.simplefilter("ignore", DeprecationWarning)
                traced = torch.jit.trace(self.model, (batch, task), strict=False, check_trace=False)
            self._traced[key] = traced
        return traced(batch, task)

    def actions(self, states: Sequence[EpisodeState]) -> list[np.ndarray]:
        """This step's (7,) action of each episode (float64, un-normalised), by the runner's
        execution mode, its gripper command snapped to -1, 0 or +1 (`snap_gripper`); each
        episode's observation of this step `observe`d first. One forward pass over the episodes
        that need a prediction (execution 'chunk': those whose queue is empty)."""
        if not states:
            return []
        need = [st for st in states if self.execution != "chunk" or not st.queue]
        predicted = self.predict_chunks(need) if need else None
        if self.execution == "aggregate":  # every episode predicted: combined by step, in one sum per step
            actions = np.empty((len(states), self.config.action_dim), np.float64)
            by_t: dict[int, list[int]] = {}
            for i, (st, chunk) in enumerate(zip(states, predicted)):
                st.aggregator.record(chunk)
                by_t.setdefault(st.aggregator.t, []).append(i)
            for rows in by_t.values():
                aggs = [states[i].aggregator for i in rows]
                actions[rows] = aggs[0].combine(aggs)
        else:
            chunks = dict(zip(map(id, need), predicted)) if need else {}
            picked = []
            for st in states:
                if self.execution == "first":
                    picked.append(chunks[id(st)][0].astype(np.float64))
                else:
                    if not st.queue:
                        st.queue.extend(chunks[id(st)].astype(np.float64))
                    picked.append(st.queue.popleft())
            actions = np.stack(picked)
        actions[:, -1] = np.round(np.clip(actions[:, -1], -1.0, 1.0))  # snap_gripper, every row at once
        return list(actions)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The (7,) action for this step (float64, un-normalised), by the runner's execution mode,
        its gripper command snapped to -1, 0 or +1 (`snap_gripper`)."""
        state = self._current()
        self.observe(state, obs)  # in 'chunk' mode the history sees every frame, queued or not
        return self.actions([state])[0]


def snap_gripper(action: np.ndarray) -> np.ndarray:
    """A copy of `action` whose last (gripper) entry is the nearest of -1, 0, +1: open, hold, close.
    robosuite's Panda gripper moves its finger target a fixed step per env step in the direction
    of the action's sign, so any non-zero value is a full-speed open or close; only exactly 0 holds."""
    out = np.array(action, dtype=np.float64, copy=True)
    out[-1] = float(np.round(np.clip(out[-1], -1.0, 1.0)))
    return out


# ---------------------------------------------------------------------------------------------- checkpoints
def read_checkpoint(path: str | Path) -> dict:
    """The contents of a policy checkpoint written by `seil_core.train`, format-checked."""
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds for a file that is not a checkpoint
        raise PolicyError(
            f"{path}: not a readable torch checkpoint ({type(e).__name__}: {str(e).splitlines()[0]})"
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        fmt = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise PolicyError(f"{path}: not a SEIL policy checkpoint (format {fmt!r}, expected {CHECKPOINT_FORMAT!r})")
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise PolicyError(f"{path}: checkpoint version {ckpt.get('version')!r}; this code reads {CHECKPOINT_VERSION}")
    return ckpt


def checkpoint_config(ckpt: dict, path: str | Path) -> PolicyConfig:
    try:
        return PolicyConfig(**ckpt["config"])
    except Exception as e:
        raise PolicyError(f"{path}: its config does not fit this code's PolicyConfig: {e}") from None


def build_model(ckpt: dict, path: str | Path, *, ema: bool = False) -> BakuPolicy:
    """The network of a checkpoint, its base (or EMA) weights loaded strictly."""
    config = checkpoint_config(ckpt, path)
    tasks = ckpt["tasks"]
    embeddings = tasks["embeddings"] if config.lang_encoder == "minilm" else None
    model = BakuPolicy(config, len(tasks["names"]), ckpt["lowdim_dims"], embeddings)
    state = ckpt["ema"]["model"] if ema else ckpt["model"]
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        first = str(e).splitlines()[1].strip() if "\n" in str(e) else str(e)
        raise PolicyError(f"{path}: weights do not fit the architecture its config describes ({first})") from None
    return model


def load_policy(
    ckpt_path: str | Path,
    *,
    ema: bool = False,
    device: str = "cpu",
    execution: Literal["aggregate", "chunk", "first"] = "aggregate",
    obs_mode: str | None = None,
) -> PolicyRunner:
    """A PolicyRunner from a training checkpoint: base weights, or the EMA copy (M_aug) with `ema`.
    `obs_mode`, when given, must be the checkpoint's (a clear error otherwise)."""
    ckpt = read_checkpoint(ckpt_path)
    config = checkpoint_config(ckpt, ckpt_path)
    if obs_mode is not None and obs_mode != config.obs_mode:
        raise PolicyError(f"{ckpt_path}: a {config.obs_mode}-mode policy, but {obs_mode} observations were asked for")
    model = build_model(ckpt, ckpt_path, ema=ema)
    tasks = ckpt["tasks"]
    return PolicyRunner(
        model,
        config,
        Normalizer.from_state_dict(ckpt["normalizer"]),
        task_indices=list(tasks["indices"]),
        task_names=list(tasks["names"]),
        instructions=list(tasks["instructions"]),
        suite=ckpt.get("suite"),
        obs_shapes={k: tuple(v) for k, v in ckpt["obs_shapes"].items()},
        execution=execution,
        device=device,
        source=f"{ckpt_path}{' (EMA)' if ema else ''}",
    )
