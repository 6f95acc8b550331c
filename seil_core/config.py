"""One run's configuration: every knob of a SEIL evolution, defined once, with its unit and default.

Loaded from YAML (`configs/*.yaml`); the same model is the Prefect deployment's parameter form.
Defaults are the paper's where the hardware allows (seil-method.md); `configs/demo.yaml` is the
small CPU run of the README.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import pydantic
import yaml

from seil_core.errors import SeilError


class RunConfig(pydantic.BaseModel):
    """A SEIL evolution: round 0 trains on the expert demos, rounds 1.. evolve the pool."""

    model_config = pydantic.ConfigDict(extra="forbid")

    suite: Literal["libero_spatial", "libero_object", "libero_goal", "libero_10"] = pydantic.Field(
        "libero_object", description="LIBERO suite the run trains and evaluates on."
    )
    tasks: list[int] | None = pydantic.Field(None, description="Task indices of the suite (0-9); null: all ten.")
    shots: int = pydantic.Field(1, ge=1, le=50, description="Expert demos per task (the paper's N: 1, 2, 4, 8).")
    demos: str | None = pydantic.Field(
        None,
        description="An existing expert demo store (your own few-shot data); null: scripted experts make "
        "`shots` per task.",
    )
    obs: Literal["state", "rgb"] = pydantic.Field(
        "state", description="Policy observations: proprio + object poses, or cameras + proprio."
    )
    preset: Literal["cpu", "paper"] = pydantic.Field(
        "cpu", description="Policy size and training settings: 'paper' is BAKU's, 'cpu' fits a 2-core CPU."
    )
    train_steps: int | None = pydantic.Field(
        None, ge=1, description="Optimizer steps per round; null: the preset's default."
    )
    rounds: int = pydantic.Field(
        5, ge=0, le=50, description="Most evolution rounds after round 0 (the paper ablates up to 5)."
    )
    patience: int = pydantic.Field(
        2, ge=1, description="Stop when the mean success rate has not improved for this many rounds (saturation)."
    )
    rollouts_per_model: int = pydantic.Field(25, ge=1, description="Rollouts per task per model per round (paper: 25).")
    k: int = pydantic.Field(15, ge=1, description="Recorded demos selected per task per round (paper: 15).")
    scheme: Literal["uniform", "descending", "ascending", "mixed"] = pydantic.Field(
        "ascending", description="Selection order by selector confidence (paper: ascending, lowest first)."
    )
    eaug: bool = pydantic.Field(True, description="E_aug: perturb initial object positions in rollouts.")
    eaug_magnitude: float = pydantic.Field(
        0.03, gt=0, le=0.2, description="E_aug offset bound in metres (max |dx|, |dy|)."
    )
    maug: bool = pydantic.Field(True, description="M_aug: the EMA model rolls out beside the base model.")
    ema_decay: float = pydantic.Field(0.999, gt=0, lt=1, description="EMA decay tau (paper: 0.999).")
    grow_pool: bool = pydantic.Field(
        True,
        description="Merge each round's recorded demos into the pool. Off: the control for SEIL's gain, "
        "where every round records nothing and retrains the unchanged pool with its own "
        "training seed (seed + round), so only the new seed differs from round 0.",
    )
    use_selector: bool = pydantic.Field(
        True, description="Score successes with the selector and keep k per task; off: keep every success."
    )
    selector_variant: Literal["image", "sequence"] = pydantic.Field(
        "image", description="Selector input: first frame + actions, or actions only (the paper's ablation)."
    )
    selector_epochs: int = pydantic.Field(80, ge=1, description="Selector training epochs (paper: 80).")
    eval_episodes: int = pydantic.Field(
        50, ge=1, le=50, description="Evaluation episodes per task, on the official initial states (LIBERO: 50)."
    )
    eval_eaug_magnitude: float = pydantic.Field(
        0.0,
        ge=0,
        le=0.2,
        description="If > 0, also evaluate on official states plus offsets of this size (robustness view).",
    )
    horizon: int | None = pydantic.Field(
        None,
        ge=1,
        le=2000,
        description="Step limit of rollouts and evaluation; null: LIBERO's (600). Lower it only for smoke tests.",
    )
    seed: int = pydantic.Field(0, description="Seed of everything random in the run.")
    workers: int = pydantic.Field(2, ge=1, le=64, description="Simulator worker processes per rollout/eval stage.")

    @pydantic.field_validator("tasks")
    @classmethod
    def _tasks_in_suite(cls, v):
        if v is None:
            return v
        bad = [t for t in v if not 0 <= t <= 9]
        if bad or not v or len(set(v)) != len(v):
            raise ValueError(f"tasks must be distinct indices 0-9, got {v}")
        return sorted(v)

    @pydantic.model_validator(mode="after")
    def _selector_needs_tasks(self):
        if self.use_selector and self.rounds > 0 and self.tasks is not None and len(self.tasks) < 2:
            raise ValueError(
                "use_selector needs at least 2 tasks (the selector classifies trajectories "
                f"by task), got tasks {self.tasks}; add tasks or set use_selector: false"
            )
        return self

    @classmethod
    def from_yaml(cls, path: str | Path) -> RunConfig:
        """Load and validate; errors name the file and the field. A file may start from another
        with `extends: OTHER.yaml` (relative to it) and override fields."""
        raw = _load_yaml(Path(path), seen=())
        try:
            return cls.model_validate(raw)
        except pydantic.ValidationError as e:
            raise ConfigError(f"{path}: {format_validation_error(e)}") from e


def _load_yaml(path: Path, seen: tuple[Path, ...]) -> dict:
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file" + (f" (extended by {seen[-1]})" if seen else ""))
    if path.resolve() in seen:
        raise ConfigError(f"{path}: 'extends' loops back to itself")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from e
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of fields, got {type(raw).__name__}")
    parent = raw.pop("extends", None)
    if parent is None:
        return raw
    return {**_load_yaml(path.parent / parent, (*seen, path.resolve())), **raw}


class ConfigError(SeilError, ValueError):
    """A config that cannot be used; the message names the file, the field and the reason."""


def format_validation_error(e: pydantic.ValidationError) -> str:
    parts = []
    for err in e.errors():
        field = ".".join(str(x) for x in err["loc"]) or "(root)"
        parts.append(f"{field}: {err['msg']} (got {err.get('input')!r})")
    return "; ".join(parts)
