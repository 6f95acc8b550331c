"""PolicyConfig: every setting of the policy (BAKU's architecture) and of its training, in one model.

Two presets share one code path (`PolicyConfig.preset(name)`):

- ``paper``: BAKU's LIBERO settings from its public code (cfgs/config.yaml, cfgs/suite/libero.yaml,
  agent/baku.py): two 128 px cameras through one shared ResNet-18 stem + layer1 + layer2 with
  GroupNorm and FiLM after every residual block, spatial softmax -> 512; MiniLM 384 -> MLP
  384-512-512 (FiLM input and prompt token); joint (7) + gripper (2) -> MLP -> 512; causal GPT 8
  layers, 4 heads, width 256, dropout 0.1, a learned action token per step; deterministic MLP head
  with tanh, chunk 10; batch 64, AdamW lr 1e-4, weight decay 1e-4, constant lr; history 1
  (`history: false` in BAKU's libero.yaml); temporal aggregation k = 0.01. BAKU's LIBERO loader sets
  its min/max statistics to 0/1, i.e. no normalisation at all (LIBERO actions are already in
  [-1, 1]): `action_norm="none"`, `obs_norm="none"` here too.
- ``cpu``: the same modules sized for a 2-core CPU: state observations (proprio token + a state
  token from ee_states and object_states), GPT 2 layers x 128 (tokens 128), batch 64, lr 1e-3 with
  a cosine decay to 0, 3000 steps (~35 ms a step on one core: about 2 minutes), min/max-scaled
  actions, standardised inputs, L1 loss. Measured on 1-shot libero_object scripted demos (5 official
  initial states per task, horizon 300): MSE gave base / EMA 44 / 16 % success, L1 50 / 62 %. At
  a constant 1e-3 the last iterate is noisy: a SEIL round's base model fell where its EMA copy held
  (libero_object 2 shots, seed 1, round 1 retrained on the same pool, 50 official episodes: constant
  44 %, cosine 66-68 %; `bench/lr_schedule.py`). BAKU's 600k steps at 1e-4 (``paper``) stay constant.

M_aug's EMA: ``paper`` is SEIL's (tau 0.999 from the first step, ``ema_warmup="none"``). ``cpu`` keeps
tau 0.999 with the 'debias' warm-up (seil_core/ema.py): an average of about the last 1000 of 3000
steps, where the cosine lr is still up to a quarter of its peak. Measured (`bench/ema_settings.py`,
libero_object tasks 0-3, 2 scripted demos each, 3000 steps, seed 0; the mean distance between the
EMA's and the base model's predicted actions on the pool, and the pool L1; for scale, the base
models of seeds 0 and 1 are 0.0325 apart at L1 0.0213 each):

    EMA                         distance to base   pool L1 (base 0.0213)
    0.999, timm warm-up (was)   0.0024             0.0215   the base model again
    0.999, none (the paper's)   0.0476             0.0315   5% of the random initial weights left
    0.999, debias (cpu)         0.0172             0.0235
    0.9993, debias              0.0252             0.0249
    0.998, debias               0.0054             0.0219

The horizon 1/(1 - tau) is in steps: a round trained for many more steps (policy.steps_per_episode)
needs a tau closer to 1 for the same share of the run (policy.ema_decay).

Training-only fields (`TRAINING_FIELDS`) may differ between a checkpoint and a resumed run where
they do not change the result of a step (`steps`, `checkpoint_every`, `log_every`; `steps` only at a
constant lr: a cosine schedule's lr at every step depends on it); every other field must match exactly.
"""

from __future__ import annotations

from typing import Any, Literal

import pydantic

PRESETS = ("paper", "cpu")
CPU_EMA_DECAY = 0.999  # the cpu preset's tau, with the 'debias' warm-up (module docstring: measured)
IMAGE_KEYS = ("agentview_rgb", "eye_in_hand_rgb")
PROPRIO_KEYS = ("joint_states", "gripper_states")
STATE_KEYS = ("ee_states", "object_states")
# Fields that say how long / how verbosely to train, not what a step computes.
TRAINING_FIELDS = frozenset({"steps", "checkpoint_every", "log_every"})


class PolicyConfig(pydantic.BaseModel):
    """The policy's architecture, its observation mode, and its training settings (BAKU's names)."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True)

    # ---- observations
    obs_mode: Literal["state", "rgb"] = "rgb"  # 'rgb': cameras + proprio tokens; 'state': proprio + state tokens
    image_keys: tuple[str, ...] = IMAGE_KEYS  # camera keys (rgb mode), one shared encoder, one token each
    image_size: int = 128  # px, square; pool images of another size are resized (area) on load and at act()
    proprio_keys: tuple[str, ...] = PROPRIO_KEYS  # concatenated into the proprio token (BAKU: joints 7 + gripper 2)
    state_keys: tuple[str, ...] = STATE_KEYS  # concatenated into the state token (state mode only)
    history: int = 1  # observation frames in the trunk's context (BAKU LIBERO: 1, i.e. `history: false`)
    # ---- model
    repr_dim: int = 512  # width of every observation / prompt token before the trunk (BAKU: 512)
    image_channels: int = 64  # ResNet-18 stem and layer1 channels; layer2 has twice this (ResNet-18: 64)
    lang_encoder: Literal["auto", "minilm", "learned"] = "auto"  # instruction embedding; 'auto' = minilm if installed
    lang_dim: int = 384  # sentence embedding size (all-MiniLM-L6-v2: 384; also the learned embedding's size)
    lang_hidden: int = 512  # hidden width of the language MLP lang_dim -> lang_hidden -> repr_dim (BAKU: 512)
    film: bool = True  # FiLM the image encoder's blocks from the language features (rgb mode)
    n_layer: int = 8  # GPT blocks (BAKU: 8)
    n_head: int = 4  # attention heads (BAKU: 4)
    n_embd: int = 256  # GPT width (BAKU: hidden_dim 256)
    dropout: float = 0.1  # GPT dropout on embeddings, attention and residuals (BAKU: 0.1)
    head_layers: int = 2  # hidden layers of the action head MLP, width n_embd (BAKU: 2)
    chunk: int = 10  # actions predicted per step (BAKU num_queries: 10)
    action_dim: int = 7  # OSC_POSE delta xyz, delta axis-angle, gripper
    # ---- normalisation (statistics from the pool, saved in the checkpoint)
    action_norm: Literal["none", "minmax"] = "none"  # 'minmax': per dim to [-1, 1] (the tanh range) from pool min/max
    obs_norm: Literal["none", "standard"] = "none"  # 'standard': low-dim keys to zero mean, unit std (std >= 1e-2)
    # ---- training
    loss: Literal["mse", "l1"] = "mse"  # on normalised actions; BAKU's -log N(a; mu, 0.1) is MSE x 50 + const
    batch_size: int = 64  # samples per step (BAKU: 64)
    lr: float = 1e-4  # AdamW learning rate (BAKU: 1e-4, no schedule)
    lr_schedule: Literal["constant", "cosine"] = "constant"  # 'cosine': lr * (1 + cos(pi * step / steps)) / 2
    weight_decay: float = 1e-4  # AdamW weight decay (BAKU: 1e-4)
    ema_decay: float = 0.999  # M_aug decay: theta_ema = tau * theta_ema + (1 - tau) * theta per step (SEIL: 0.999)
    ema_warmup: Literal["none", "timm", "debias"] = "none"  # seil_core/ema.py; none: tau from step 1 (SEIL)
    steps: int = 600_000  # optimizer steps (BAKU on LIBERO: ~600k on a GPU)
    checkpoint_every: int = 25_000  # steps between periodic checkpoint-<step>.pt files (BAKU: save_every 25000)
    log_every: int = 50  # steps between progress-bar loss updates
    # ---- inference
    temporal_k: float = 0.01  # temporal aggregation weight exp(-k * i), i = 0 for the oldest prediction (ACT/BAKU)

    @pydantic.field_validator(
        "image_size",
        "repr_dim",
        "image_channels",
        "lang_dim",
        "lang_hidden",
        "n_layer",
        "n_head",
        "n_embd",
        "chunk",
        "action_dim",
        "batch_size",
        "steps",
        "checkpoint_every",
        "log_every",
        "history",
    )
    @classmethod
    def _positive(cls, v: int, info: pydantic.ValidationInfo) -> int:
        if v < 1:
            raise ValueError(f"{info.field_name} must be >= 1, got {v}")
        return v

    @pydantic.field_validator("image_size")
    @classmethod
    def _image_size(cls, v: int) -> int:
        if v < 32 or v % 8:
            raise ValueError(f"image_size must be a multiple of 8 and >= 32 (the stem downsamples 8x), got {v}")
        return v

    @pydantic.field_validator("image_channels")
    @classmethod
    def _channels(cls, v: int) -> int:
        if v % 8:
            raise ValueError(f"image_channels must be a multiple of 8 (GroupNorm groups of 16 or 8), got {v}")
        return v

    @pydantic.field_validator("dropout")
    @classmethod
    def _dropout(cls, v: float) -> float:
        if not 0 <= v < 1:
            raise ValueError(f"dropout must be in [0, 1), got {v}")
        return v

    @pydantic.field_validator("lr", "temporal_k")
    @classmethod
    def _positive_float(cls, v: float, info: pydantic.ValidationInfo) -> float:
        if not v > 0:
            raise ValueError(f"{info.field_name} must be > 0, got {v}")
        return v

    @pydantic.field_validator("weight_decay")
    @classmethod
    def _weight_decay(cls, v: float) -> float:
        if v < 0:
            raise ValueError(f"weight_decay must be >= 0, got {v}")
        return v

    @pydantic.field_validator("ema_decay")
    @classmethod
    def _tau(cls, v: float) -> float:
        if not 0 <= v < 1:
            raise ValueError(f"ema_decay must be in [0, 1), got {v}")
        return v

    @pydantic.field_validator("ema_warmup", mode="before")
    @classmethod
    def _warmup_of_old_checkpoints(cls, v: Any) -> Any:
        # checkpoints before 'debias' wrote a bool: True was timm's warm-up
        return ("timm" if v else "none") if isinstance(v, bool) else v

    @pydantic.field_validator("head_layers")
    @classmethod
    def _head_layers(cls, v: int) -> int:
        if v < 0:
            raise ValueError(f"head_layers must be >= 0, got {v}")
        return v

    @pydantic.model_validator(mode="after")
    def _consistent(self) -> PolicyConfig:
        if self.n_embd % self.n_head:
            raise ValueError(f"n_embd ({self.n_embd}) must be divisible by n_head ({self.n_head})")
        if self.repr_dim % 2:
            raise ValueError(f"repr_dim must be even (spatial softmax keypoints x, y), got {self.repr_dim}")
        if self.obs_mode == "rgb" and not self.image_keys:
            raise ValueError("obs_mode 'rgb' needs at least one image key in image_keys")
        if self.obs_mode == "state" and not (self.proprio_keys or self.state_keys):
            raise ValueError("obs_mode 'state' needs proprio_keys or state_keys")
        keys = self.obs_keys
        if len(set(keys)) != len(keys):
            raise ValueError(f"an observation key is listed twice: {keys}")
        return self

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """Every observation key the policy reads in its mode."""
        if self.obs_mode == "rgb":
            return (*self.image_keys, *self.proprio_keys)
        return (*self.proprio_keys, *self.state_keys)

    @property
    def tokens_per_step(self) -> int:
        """Observation tokens per frame (the action token comes on top)."""
        if self.obs_mode == "rgb":
            return len(self.image_keys) + bool(self.proprio_keys)
        return bool(self.proprio_keys) + bool(self.state_keys)

    def architecture(self) -> dict[str, Any]:
        """The fields a checkpoint and a run resuming it must share (all but TRAINING_FIELDS)."""
        # A cosine schedule's lr at each step depends on `steps`: then it must match too.
        return self.model_dump(exclude=set(TRAINING_FIELDS) - ({"steps"} if self.lr_schedule == "cosine" else set()))

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> PolicyConfig:
        """The named preset with `overrides` applied (validated; unknown fields are refused)."""
        if name not in _PRESETS:
            raise ValueError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
        return cls(**{**_PRESETS[name], **overrides})


_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "cpu": dict(
        obs_mode="state",
        n_layer=2,
        n_head=4,
        n_embd=128,
        repr_dim=128,
        lang_hidden=128,
        image_channels=16,
        image_size=64,
        action_norm="minmax",
        obs_norm="standard",
        loss="l1",
        batch_size=64,
        lr=1e-3,
        lr_schedule="cosine",
        steps=3000,
        checkpoint_every=1000,
        ema_decay=CPU_EMA_DECAY,
        ema_warmup="debias",
    ),
}
