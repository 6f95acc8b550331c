"""EMA: the model-level augmentation M_aug of SEIL, an exponential moving average of the policy.

After every optimizer step,

    theta_ema <- tau * theta_ema + (1 - tau) * theta,        tau = 0.999 by default,

for every parameter (SEIL, "Self-evolved Imitation Learning in Simulated World", Sec. on model-level
augmentation: the EMA copy is a second, smoother policy that rolls out beside the base one and so
diversifies the recorded demonstrations). No gradient flows through it and no extra backward pass
is run; buffers (e.g. the spatial-softmax grids) are copied, not averaged.

Warm-up, three ways (`warmup`):

- 'none', the paper's formula from the first step: the EMA keeps tau^n of the random initial
  weights after n updates (0.999^2000 = 13.5% after a 2000-step CPU round; such an EMA scored 0%
  where its base model scored 34%, configs/demo.yaml, round 0). Harmless after BAKU's 600k steps.
- 'timm' (timm's and diffusion_policy's): update n uses min(tau, (1 + n) / (10 + n)), tau from
  update 8990 on; before that the EMA averages about the last n/9 steps. Under a cosine lr that
  decays to 0 that is the tail where the weights no longer move: after 3000 steps the EMA acted
  like the base model (bench/ema_settings.py).
- 'debias' (Adam's bias correction): the average of the iterates with weights tau^(n-i),
  normalised over the updates so far, i.e. update n uses tau (1 - tau^(n-1)) / (1 - tau^n). No
  share of the initial weights and the horizon 1/(1 - tau) from the start.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch
from torch import nn

WARMUPS = ("none", "timm", "debias")


def warmup_mode(value: str | bool) -> str:
    """The warm-up named by `value`; a bool is how checkpoints before 'debias' wrote it (True: 'timm')."""
    if isinstance(value, bool):
        return "timm" if value else "none"
    if value not in WARMUPS:
        raise ValueError(f"EMA warm-up must be one of {', '.join(WARMUPS)}, got {value!r}")
    return value


class EMA:
    """A frozen copy of `model` tracking its parameters as an exponential moving average."""

    def __init__(self, model: nn.Module, tau: float = 0.999, warmup: str | bool = "timm"):
        if not 0 <= tau < 1:
            raise ValueError(f"EMA tau must be in [0, 1), got {tau}")
        self.tau = float(tau)
        self.warmup = warmup_mode(warmup)
        self.updates = 0
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """One EMA step from the current weights of `model` (call after optimizer.step())."""
        self.updates += 1
        tau = self.decay()
        for ema_p, p in zip(self.model.parameters(), model.parameters(), strict=True):
            ema_p.mul_(tau).add_(p.detach(), alpha=1.0 - tau)
        for ema_b, b in zip(self.model.buffers(), model.buffers(), strict=True):
            ema_b.copy_(b)

    def decay(self) -> float:
        """The decay of the latest update (tau once warm-up is over)."""
        n = self.updates
        if self.warmup == "none":
            return self.tau
        if self.warmup == "timm":
            return min(self.tau, (1 + n) / (10 + n))
        return self.tau * (1 - self.tau ** (n - 1)) / (1 - self.tau**n) if n > 0 else 0.0

    def state_dict(self) -> dict:
        return {"tau": self.tau, "warmup": self.warmup, "updates": self.updates, "model": self.model.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.tau = float(state["tau"])
        self.warmup = warmup_mode(state.get("warmup", False))  # checkpoints from before warm-up existed
        self.updates = int(state.get("updates", 0))
        self.model.load_state_dict(state["model"])


@torch.no_grad()
def action_distance(base: nn.Module, ema: nn.Module, data, limit: int | None = 4096) -> float:
    """How far apart M_aug's two models act: the mean Euclidean distance between the base and EMA
    models' predicted 7-D actions, in the pool's raw action units, over the windows of the pool
    (`data`, a seil_core.dataset.PoolData; at most `limit`, evenly spaced, so that an rgb pool
    measured on a CPU stays quick) and every real (unpadded) step of each predicted chunk."""
    was = base.training, ema.training
    base.eval()
    ema.eval()
    total, count = 0.0, 0
    scale = torch.from_numpy(data.normalizer.scale.get("action", np.ones(1, np.float32)))
    try:
        for batch in data.every_window(limit=limit):
            obs = {k: batch[k] for k in base.config.obs_keys}
            diff = (base(obs, batch["task"]) - ema(obs, batch["task"])) * scale  # raw units: the shift cancels
            mask = batch["mask"]
            total += float(diff.norm(dim=-1)[mask].sum())
            count += int(mask.sum())
    finally:
        base.train(was[0])
        ema.train(was[1])
    return total / max(count, 1)


def checkpoint_action_distance(checkpoint: str | Path, pool: str | Path) -> float:
    """`action_distance` of a training checkpoint's base and EMA weights on the pool at `pool`,
    under the checkpoint's own normalisation."""
    from seil_core.dataset import PoolData
    from seil_core.normalize import Normalizer
    from seil_core.policy import build_model, checkpoint_config, read_checkpoint
    from seil_core.store import open_finished

    ckpt = read_checkpoint(checkpoint)
    config = checkpoint_config(ckpt, checkpoint)
    data = PoolData(open_finished(pool), config, Normalizer.from_state_dict(ckpt["normalizer"]))
    return action_distance(build_model(ckpt, checkpoint), build_model(ckpt, checkpoint, ema=True), data)
