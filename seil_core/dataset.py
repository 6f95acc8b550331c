"""The training data: a pool's successful episodes in memory, sampled as (observation window, chunks).

Loaded once (numpy; images stay uint8 until the batch is assembled, low-dim keys are normalised on
load). A sample is BAKU's: a task uniformly, one of its episodes uniformly, a window start s
uniformly among the T - history + 1 full windows of that episode. Frame j of the window (step
s + j) is paired with the chunk of actions s + j .. s + j + chunk - 1; steps past the episode's end
repeat its last action and are MASKED out of the loss (ACT's `is_pad`; BAKU pads with zeros and
trains on them, which teaches a stop that the demos never show). All randomness comes from one
torch.Generator, so a resumed run draws the same batches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from seil_core.normalize import Normalizer
from seil_core.policy import PolicyError, resize_images
from seil_core.policy_config import PolicyConfig
from seil_core.store import TrajectoryStore


@dataclass
class PoolTasks:
    indices: list[int]  # suite task index of each row of the policy's task table
    names: list[str]
    instructions: list[str]


class PoolData:
    """A pool's successful episodes, ready to sample (see the module docstring)."""

    def __init__(self, store: TrajectoryStore, config: PolicyConfig, normalizer: Normalizer | None = None):
        """`normalizer`: statistics to apply instead of fitting the pool's (a fine-tuned policy keeps
        those its weights were trained under)."""
        where = store.path
        self.config = config
        if len(store) == 0:
            raise PolicyError(f"{where}: the pool is empty (no episodes); nothing to train on")
        metas = store.metas()
        ends = store.episode_ends
        starts = np.concatenate([[0], ends[:-1]])
        lengths = ends - starts
        keep = [i for i, m in enumerate(metas) if m.success and lengths[i] >= config.history]
        if not keep:
            n_ok = sum(m.success for m in metas)
            why = (
                f"none of its {len(metas)} episodes succeeded"
                if n_ok == 0
                else f"its {n_ok} successful episodes are all shorter than history={config.history}"
            )
            raise PolicyError(f"{where}: no episode to train on ({why}); the policy imitates successes only")
        self.skipped = len(metas) - len(keep)
        self.obs_shapes = self._check_keys(store, config)
        self.tasks = self._tasks([metas[i] for i in keep], where)
        suites = {metas[i].extra.get("suite") for i in keep}
        self.suite = suites.pop() if len(suites) == 1 else None

        # concatenate the kept episodes; new starts index the in-memory arrays
        rows = np.concatenate([np.arange(starts[i], ends[i]) for i in keep])
        self.lengths = lengths[keep].astype(np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
        task_row = {t: r for r, t in enumerate(self.tasks.indices)}
        self.episode_task = np.array([task_row[metas[i].task_index] for i in keep], dtype=np.int64)
        raw = {}
        for key in (*config.obs_keys, "action"):
            x = store.read_key(key)[rows]
            if key in config.image_keys and config.obs_mode == "rgb":
                raw[key] = resize_images(x, config.image_size)
            else:
                raw[key] = x.astype(np.float32).reshape(len(rows), -1)
        lowdim = {k: v for k, v in raw.items() if v.dtype != np.uint8}
        self.normalizer = normalizer or Normalizer.fit(lowdim, action_norm=config.action_norm, obs_norm=config.obs_norm)
        self.arrays = {k: (self.normalizer.normalize(k, v) if v.dtype != np.uint8 else v) for k, v in raw.items()}
        self.lowdim_dims = {k: int(v.shape[1]) for k, v in lowdim.items() if k != "action"}
        self.n_steps = len(rows)
        # per task row: its episodes (CSR), to draw task -> episode -> window
        order = np.argsort(self.episode_task, kind="stable")
        self._task_episodes = torch.from_numpy(order)
        counts = np.bincount(self.episode_task, minlength=len(self.tasks.indices))
        self._task_count = torch.from_numpy(counts)
        self._task_first = torch.from_numpy(np.concatenate([[0], np.cumsum(counts)[:-1]]))
        self._windows = torch.from_numpy(self.lengths - config.history + 1)

    @staticmethod
    def _check_keys(store: TrajectoryStore, config: PolicyConfig) -> dict[str, tuple[int, ...]]:
        """Per-step shapes of the observation keys the config reads, checked against the pool."""
        keys = store.keys
        needed = [*config.obs_keys, "action"]
        missing = [k for k in needed if k not in keys]
        if missing:
            raise PolicyError(
                f"{store.path}: the pool has no {', '.join(map(repr, missing))} (its keys: "
                f"{', '.join(sorted(keys))}); a {config.obs_mode}-mode policy reads "
                f"{', '.join(config.obs_keys)} - record the pool in {config.obs_mode} mode "
                f"or train with the matching obs_mode"
            )
        shapes = {}
        for k in needed:
            shape, dtype = keys[k]
            if k in config.image_keys and config.obs_mode == "rgb":
                if len(shape) != 3 or shape[2] != 3 or dtype != np.uint8:
                    raise PolicyError(
                        f"{store.path}: image key {k!r} has per-step shape {shape} {dtype}; expected (H, W, 3) uint8"
                    )
            elif len(shape) != 1 or dtype.kind != "f":
                raise PolicyError(
                    f"{store.path}: key {k!r} has per-step shape {shape} {dtype}; expected a 1-D float vector"
                )
            shapes[k] = tuple(shape)
        action = shapes.pop("action")
        if action != (config.action_dim,):
            raise PolicyError(f"{store.path}: actions have shape {action}; the policy predicts ({config.action_dim},)")
        return shapes

    @staticmethod
    def _tasks(metas, where: str) -> PoolTasks:
        by_index: dict[int, tuple[str, str]] = {}
        for m in metas:
            seen = by_index.setdefault(m.task_index, (m.task_name, m.instruction))
            if seen != (m.task_name, m.instruction):
                raise PolicyError(
                    f"{where}: task index {m.task_index} is both {seen} and "
                    f"{(m.task_name, m.instruction)} (task name, instruction)"
                )
        names = [n for n, _ in by_index.values()]
        if len(set(names)) != len(names):
            raise PolicyError(f"{where}: one task name under several task indices: {sorted(by_index.items())}")
        indices = sorted(by_index)
        return PoolTasks(indices, [by_index[i][0] for i in indices], [by_index[i][1] for i in indices])

    @property
    def n_episodes(self) -> int:
        return len(self.lengths)

    def sample(self, batch_size: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """One batch: obs key -> (B, history, ...), 'action' (B, history, chunk, 7), 'mask' (B, history,
        chunk) bool, 'task' (B,) task rows."""
        u = torch.rand(3, batch_size, generator=generator, dtype=torch.float64)
        n_tasks = len(self._task_count)
        task = (u[0] * n_tasks).long().clamp_(max=n_tasks - 1)
        count = self._task_count[task]
        episode = self._task_episodes[self._task_first[task] + (u[1] * count).long().clamp_(max=count - 1)]
        n_win = self._windows[episode]
        start = (u[2] * n_win).long().clamp_(max=n_win - 1).numpy()
        return self._windows_at(episode.numpy(), start)

    def every_window(self, batch_size: int = 512, limit: int | None = None):
        """Batches (as `sample` makes them) of every window of every episode, in episode order: a
        deterministic pass over the pool (M_aug's action distance, `seil_core.ema`). `limit`: at
        most this many windows, evenly spaced over the pool."""
        windows = self.lengths - self.config.history + 1
        episode = np.repeat(np.arange(self.n_episodes), windows)
        start = np.concatenate([np.arange(w) for w in windows])
        if limit is not None and len(episode) > limit:
            keep = np.unique(np.linspace(0, len(episode) - 1, limit).round().astype(np.int64))
            episode, start = episode[keep], start[keep]
        for lo in range(0, len(episode), batch_size):
            yield self._windows_at(episode[lo : lo + batch_size], start[lo : lo + batch_size])

    def _windows_at(self, episode: np.ndarray, start: np.ndarray) -> dict[str, torch.Tensor]:
        cfg = self.config
        base, length = self.starts[episode], self.lengths[episode]
        frames = start[:, None] + np.arange(cfg.history)  # (B, h) steps within the episode
        obs_idx = base[:, None] + frames
        steps = frames[:, :, None] + np.arange(cfg.chunk)  # (B, h, chunk)
        mask = steps < length[:, None, None]
        act_idx = base[:, None, None] + np.minimum(steps, length[:, None, None] - 1)
        batch = {k: torch.from_numpy(self.arrays[k][obs_idx]) for k in cfg.obs_keys}
        batch["action"] = torch.from_numpy(self.arrays["action"][act_idx])
        batch["mask"] = torch.from_numpy(mask)
        batch["task"] = torch.from_numpy(self.episode_task[episode])
        return batch
