"""EMA: the model-level augmentation M_aug of SEIL, an exponential moving average of the policy.

After every optimizer step,

    theta_ema <- tau * theta_ema + (1 - tau) * theta,        tau = 0.999 by default,

for every parameter (SEIL, "Self-evolved Imitation Learning in Simulated World", Sec. on model-level
augmentation: the EMA copy is a second, smoother policy that rolls out beside the base one and so
diversifies the recorded demonstrations). No gradient flows through it and no extra backward pass
is run; buffers (e.g. the spatial-softmax grids) are copied, not averaged. At step 0 the EMA equals
the initial weights (no warm-up: the paper's formula from the first step on).
"""
from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    """A frozen copy of `model` tracking its parameters as an exponential moving average."""

    def __init__(self, model: nn.Module, tau: float = 0.999):
        if not 0 <= tau < 1:
            raise ValueError(f"EMA tau must be in [0, 1), got {tau}")
        self.tau = float(tau)
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """One EMA step from the current weights of `model` (call after optimizer.step())."""
        for ema_p, p in zip(self.model.parameters(), model.parameters(), strict=True):
            ema_p.mul_(self.tau).add_(p.detach(), alpha=1.0 - self.tau)
        for ema_b, b in zip(self.model.buffers(), model.buffers(), strict=True):
            ema_b.copy_(b)

    def state_dict(self) -> dict:
        return {"tau": self.tau, "model": self.model.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.tau = float(state["tau"])
        self.model.load_state_dict(state["model"])
