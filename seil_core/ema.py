"""EMA: the model-level augmentation M_aug of SEIL, an exponential moving average of the policy.

After every optimizer step,

    theta_ema <- tau * theta_ema + (1 - tau) * theta,        tau = 0.999 by default,

for every parameter (SEIL, "Self-evolved Imitation Learning in Simulated World", Sec. on model-level
augmentation: the EMA copy is a second, smoother policy that rolls out beside the base one and so
diversifies the recorded demonstrations). No gradient flows through it and no extra backward pass
is run; buffers (e.g. the spatial-softmax grids) are copied, not averaged.

Warm-up (on by default, as timm's and diffusion_policy's EMAs do): update n uses
min(tau, (1 + n) / (10 + n)), which is the paper's tau from update 8990 on. Without it the EMA keeps
tau^n of the random initial weights: 0.999^2000 = 13.5% after a 2000-step CPU round, and such an
EMA scored 0% where its base model scored 34% (configs/demo.yaml, round 0). `warmup=False` is the
paper's formula from the first step.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    """A frozen copy of `model` tracking its parameters as an exponential moving average."""

    def __init__(self, model: nn.Module, tau: float = 0.999, warmup: bool = True):
        if not 0 <= tau < 1:
            raise ValueError(f"EMA tau must be in [0, 1), got {tau}")
        self.tau = float(tau)
        self.warmup = bool(warmup)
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
        if not self.warmup:
            return self.tau
        return min(self.tau, (1 + self.updates) / (10 + self.updates))

    def state_dict(self) -> dict:
        return {"tau": self.tau, "warmup": self.warmup, "updates": self.updates, "model": self.model.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.tau = float(state["tau"])
        self.warmup = bool(state.get("warmup", False))  # checkpoints from before warm-up existed
        self.updates = int(state.get("updates", 0))
        self.model.load_state_dict(state["model"])
