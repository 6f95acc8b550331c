"""Normalisation statistics from the pool, saved in the checkpoint, applied by training and PolicyRunner.

Actions ('minmax'): a -> 2 (a - min) / (max - min) - 1 per dimension, so the pool's range fills the
head's tanh range [-1, 1] and an un-normalised prediction stays inside the pool's range; a dimension
whose range is under 1e-4 (constant in the pool) is only shifted (scale 1). 'none' is the identity (BAKU on
LIBERO: its loader's min/max are 0/1).

Low-dim observations ('standard'): x -> (x - mean) / max(std, 1e-2) per dimension, so constant
dimensions (zero-padded object slots, a gripper that never moved) stay zero instead of blowing up.
Images are never normalised here (the encoder sees uint8 / 255, as in BAKU with `norm: false`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

MIN_RANGE = 1e-4  # action dims with a smaller pool range are treated as constant
MIN_STD = 1e-2  # floor of the observation std


@dataclass
class Normalizer:
    """Affine maps x -> (x - shift) / scale, one per key ('action' included); absent keys pass through."""

    shift: dict[str, np.ndarray]
    scale: dict[str, np.ndarray]

    @classmethod
    def fit(cls, arrays: dict[str, np.ndarray], *, action_norm: str, obs_norm: str) -> Normalizer:
        """Statistics over every step of `arrays` (key -> (N, d) float array, 'action' included)."""
        shift, scale = {}, {}
        for key, x in arrays.items():
            x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
            if key == "action":
                if action_norm == "minmax":
                    lo, hi = x.min(0), x.max(0)
                    rng = hi - lo
                    shift[key] = (lo + hi) / 2
                    scale[key] = np.where(rng < MIN_RANGE, 1.0, rng / 2)
                elif action_norm != "none":
                    raise ValueError(f"unknown action_norm {action_norm!r}; valid: none, minmax")
            elif obs_norm == "standard":
                shift[key] = x.mean(0)
                scale[key] = np.maximum(x.std(0), MIN_STD)
            elif obs_norm != "none":
                raise ValueError(f"unknown obs_norm {obs_norm!r}; valid: none, standard")
        return cls(
            {k: v.astype(np.float32) for k, v in shift.items()}, {k: v.astype(np.float32) for k, v in scale.items()}
        )

    def normalize(self, key: str, x: np.ndarray) -> np.ndarray:
        if key not in self.shift:
            return np.asarray(x, dtype=np.float32)
        return ((np.asarray(x, dtype=np.float32) - self.shift[key]) / self.scale[key]).astype(np.float32)

    def unnormalize(self, key: str, x: np.ndarray) -> np.ndarray:
        if key not in self.shift:
            return np.asarray(x, dtype=np.float32)
        return (np.asarray(x, dtype=np.float32) * self.scale[key] + self.shift[key]).astype(np.float32)

    def state_dict(self) -> dict[str, dict[str, torch.Tensor]]:
        return {
            "shift": {k: torch.from_numpy(v) for k, v in self.shift.items()},
            "scale": {k: torch.from_numpy(v) for k, v in self.scale.items()},
        }

    @classmethod
    def from_state_dict(cls, d: dict) -> Normalizer:
        return cls({k: v.numpy() for k, v in d["shift"].items()}, {k: v.numpy() for k, v in d["scale"].items()})
