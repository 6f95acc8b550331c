"""One run's configuration: every knob of a SEIL evolution, defined once, with its unit and bounds.

Loaded from YAML (`configs/*.yaml`); the same model is the Prefect deployment's parameter form.
Defaults are the paper's where the hardware allows; `configs/demo.yaml` is the README's small CPU
run. The run's scope sits at the top (suite, tasks, observations, horizon, sim, seed, workers); every
stage's knobs live in one section, and a stage's cache key takes the dumps of its sections
(`flows/stages.py`, `Stage.sections`):

    demos      round 0's pool: expert demos per task, or your own store
    policy     the policy's preset, optimizer steps (fixed or scaled with the pool), from scratch or
               fine-tuned, and M_aug's EMA (tau, warm-up)
    evolution  how many rounds, when to stop, whether the pool grows (the control)
    rollout    rollouts per task per model, E_aug and M_aug, which model rolls out where (the mix)
    selector   the trajectory selector (on/off, input variant, epochs, held-out demos, pretrained encoder)
    selection  how many recorded demos per task join the pool, and in which order
    eval       evaluation episodes per task and the perturbed view
    robustness LIBERO-PRO's perturbed suites evaluated at every round (off by default)

Files written before the sections (flat fields: `shots`, `k`, `eval_episodes`, ...) still load: each
flat field is moved to its section, and `from_yaml` warns naming the file and the new names.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Literal

import pydantic
import yaml

from envs.suites import SIM_MODES, SUITES
from seil_core.errors import SeilError
from seil_core.policy_config import CPU_EMA_DECAY, PolicyConfig

Suite = Literal[SUITES]  # the four LIBERO suites, listed once (envs/suites.py)
Sim = Literal[SIM_MODES]


def _schedule(**kw) -> dict:
    """A field that decides which stages run (with which params and inputs, which are in their keys)
    or how many processes they use, never what a stage computes from those: left out of the
    section's key dump (`Section.key_dump`)."""
    return {"json_schema_extra": {"schedule": True}, **kw}


class Section(pydantic.BaseModel):
    """One section of a RunConfig: the knobs of one part of the method."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True)

    def key_dump(self) -> dict[str, Any]:
        """What goes into the cache key of a stage that uses this section: every field except the
        scheduling ones (`_schedule`)."""
        return self.model_dump(
            mode="json",
            exclude={n for n, f in type(self).model_fields.items() if (f.json_schema_extra or {}).get("schedule")},
        )


class DemosSection(Section):
    """Round 0's pool: the expert demonstrations (the paper's recorded expert demos, N per task)."""

    shots: int = pydantic.Field(1, ge=1, le=50, description="Expert demos per task (the paper's N: 1, 2, 4, 8).")
    store: str | None = pydantic.Field(
        None,
        description="An existing expert demo store (your own few-shot data); null: scripted experts make "
        "`shots` per task.",
    )
    starts: Literal["sampled", "official"] = pydantic.Field(
        "sampled",
        description="Where scripted demos start: 'sampled', fresh placements of the task's BDDL regions chosen "
        "by the run's seed (never an evaluation state); 'official', official initial states 0, 1, ... (the old "
        "protocol: the evaluation then includes the demos' own scenes).",
    )


class PolicySection(Section):
    """The policy (BAKU) and its training; every other PolicyConfig field comes from the preset."""

    preset: Literal["cpu", "paper"] = pydantic.Field(
        "cpu", description="Policy size and training settings: 'paper' is BAKU's, 'cpu' fits a 2-core CPU."
    )
    train_steps: int | None = pydantic.Field(
        None,
        ge=1,
        description="Optimizer steps per round (with steps_per_episode: the fewest); null: the preset's default.",
    )
    steps_per_episode: int | None = pydantic.Field(
        None,
        ge=1,
        le=100_000,
        description="Scale training with the pool: a pool of E episodes trains max(train_steps, "
        "steps_per_episode * E) steps, at most max_train_steps; null: train_steps for every pool.",
    )
    max_train_steps: int | None = pydantic.Field(
        None,
        ge=1,
        le=10_000_000,
        description="Most optimizer steps of a scaled round (steps_per_episode); null: no cap.",
    )
    retrain: Literal["scratch", "finetune"] = pydantic.Field(
        "scratch",
        description="Rounds 1..: train from scratch (new weights, training seed seed + round), or fine-tune "
        "the previous round's base and EMA weights (and keep its normalisation) on the grown pool.",
        # the previous round's policy is then an input of the stage, and inputs are in its key
        **_schedule(),
    )
    ema_decay: float | None = pydantic.Field(
        None,
        gt=0,
        lt=1,
        description=f"M_aug's EMA decay tau per optimizer step; null: the preset's (paper 0.999, cpu {CPU_EMA_DECAY}).",
    )
    ema_warmup: Literal["none", "timm", "debias"] | None = pydantic.Field(
        None,
        description="EMA warm-up (seil_core/ema.py): 'none', the paper's formula from the first step; 'timm', "
        "decay min(tau, (1+n)/(10+n)); 'debias', Adam's bias correction (no share of the initial weights); "
        "null: the preset's (paper 'none', cpu 'debias').",
    )

    @pydantic.model_validator(mode="after")
    def _steps_consistent(self):
        if self.max_train_steps is not None and self.steps_per_episode is None:
            raise ValueError("policy.max_train_steps caps scaled training: set policy.steps_per_episode too")
        fewest = self.train_steps or PolicyConfig.preset(self.preset).steps
        if self.max_train_steps is not None and self.max_train_steps < fewest:
            raise ValueError(
                f"policy.max_train_steps ({self.max_train_steps}) is below the fewest steps of a round "
                f"({fewest}, {'train_steps' if self.train_steps else 'the preset'}'s); raise it or lower train_steps"
            )
        return self

    def steps_for(self, pool_episodes: int) -> int | None:
        """Optimizer steps of a round training on a pool of `pool_episodes` episodes; None: the preset's."""
        if self.steps_per_episode is None:
            return self.train_steps
        steps = max(self.train_steps or PolicyConfig.preset(self.preset).steps, self.steps_per_episode * pool_episodes)
        return steps if self.max_train_steps is None else min(steps, self.max_train_steps)

    def overrides(self) -> dict[str, Any]:
        """The PolicyConfig fields this section sets on top of the preset (`seil_core.train.train`)."""
        given = {"ema_decay": self.ema_decay, "ema_warmup": self.ema_warmup}
        return {k: v for k, v in given.items() if v is not None}


class EvolutionSection(Section):
    """The rounds: round 0 trains on the expert demos, rounds 1.. on the grown pool."""

    rounds: int = pydantic.Field(
        5, ge=0, le=50, description="Most evolution rounds after round 0 (the paper ablates up to 5).", **_schedule()
    )
    patience: int = pydantic.Field(
        2,
        ge=1,
        description="Stop when the mean success rate has not improved for this many rounds (saturation).",
        **_schedule(),
    )
    grow_pool: bool = pydantic.Field(
        True,
        description="Merge each round's recorded demos into the pool. Off: the control for SEIL's gain, "
        "where every round records nothing and retrains the unchanged pool with its own "
        "training seed (seed + round), so only the new seed differs from round 0.",
        **_schedule(),
    )


MIXES = ("same", "base-default-ema-eaug", "all")  # RolloutSection.mix
Scenes = Literal["default", "eaug"]  # a rollout set's scenes: fresh placements as they are, or under E_aug


class RolloutSection(Section):
    """Each round's rollouts: the base model (and with M_aug its EMA copy) on the round's start
    scenes, as they are or under E_aug. `plan` says which model rolls out on which scenes."""

    per_model: int = pydantic.Field(
        25, ge=1, description="Rollouts per task per model (and per scene set) per round (paper: 25)."
    )
    eaug: bool = pydantic.Field(True, description="E_aug: perturb initial object positions in rollouts.")
    eaug_magnitude: float = pydantic.Field(
        0.03, gt=0, le=0.2, description="E_aug offset bound in metres (max |dx|, |dy|)."
    )
    maug: bool = pydantic.Field(
        True, description="M_aug: the EMA model rolls out beside the base model.", **_schedule()
    )
    mix: Literal[MIXES] = pydantic.Field(
        "same",
        description="Which model rolls out where (the paper's Fig. 4): 'same', every model on the same scenes, "
        "under E_aug when `eaug` is on; 'base-default-ema-eaug', the base model on the default scenes and the "
        "EMA model under E_aug (P1+P2+P5, the paper's best); 'all', base and EMA on the default scenes and the "
        "EMA model under E_aug as well (every P-category, P1-P5; 1.5x the rollouts). The last two need maug "
        "and eaug.",
        **_schedule(),  # it picks the record stages and their `scenes`, which are in their keys
    )
    eaug_first_round: bool = pydantic.Field(
        True,
        description="E_aug in the first harvest (round 0's rollouts, which train round 1); false: default scenes "
        "then, E_aug from the next round on (Table II's '+ E_aug only' row: '-' in round 1).",
        **_schedule(),
    )
    starts: Literal["sampled", "official"] = pydantic.Field(
        "sampled",
        description="Where rollouts start before E_aug: 'sampled', fresh placements (the same scenes for the base "
        "and EMA model; never an evaluation state); 'official', the official initial states (the old protocol).",
    )

    @pydantic.model_validator(mode="after")
    def _mix_needs_both(self):
        if self.mix != "same" and not (self.maug and self.eaug):
            raise ValueError(
                f"rollout.mix {self.mix!r} puts the EMA model under E_aug: it needs rollout.maug and "
                f"rollout.eaug true (got maug {self.maug}, eaug {self.eaug}); or use mix 'same'"
            )
        return self

    def plan(self, round: int) -> tuple[tuple[str, Scenes], ...]:
        """The (model, scenes) rollout sets of round `round`'s harvest, in recording order."""
        eaug = self.eaug and (round > 0 or self.eaug_first_round)
        ema_scenes: Scenes = "eaug" if eaug else "default"
        if self.mix == "same":
            return tuple((m, ema_scenes) for m in (("base", "ema") if self.maug else ("base",)))
        if self.mix == "base-default-ema-eaug":
            return (("base", "default"), ("ema", ema_scenes))
        return (("base", "default"), ("ema", "default"), *((("ema", "eaug"),) if eaug else ()))


class SelectorSection(Section):
    """The trajectory selector, trained once on the expert demos; it scores recorded demos."""

    enabled: bool = pydantic.Field(
        True, description="Score successes with the selector and keep k per task; off: keep every success."
    )
    variant: Literal["image", "sequence"] = pydantic.Field(
        "image", description="Selector input: first frame + actions, or actions only (the paper's ablation)."
    )
    epochs: int = pydantic.Field(80, ge=1, description="Selector training epochs (paper: 80).")
    holdout_per_task: int = pydantic.Field(
        0,
        ge=0,
        le=49,
        description="Expert demos per task held out of the selector's training to measure its accuracy (Table V); "
        "they still join the pool. Each round's recorded successes, which it never trains on, are measured too.",
    )
    pretrained_path: str | None = pydantic.Field(
        None,
        description="A torchvision ResNet-18 state_dict file you have, to start the image encoder from (the "
        "paper's is pretrained); null: from scratch. Never downloaded.",
    )

    @pydantic.model_validator(mode="after")
    def _pretrained_needs_image(self):
        if self.pretrained_path is not None and self.variant != "image":
            raise ValueError(
                f"selector.pretrained_path ({self.pretrained_path}) is for the image encoder; "
                "the 'sequence' variant has none: drop it or use variant 'image'"
            )
        return self


class SelectionSection(Section):
    """Which recorded demos join the pool."""

    k: int = pydantic.Field(15, ge=1, description="Recorded demos selected per task per round (paper: 15).")
    scheme: Literal["uniform", "descending", "ascending", "mixed"] = pydantic.Field(
        "ascending", description="Selection order by selector confidence (paper: ascending, lowest first)."
    )


class EvalSection(Section):
    """Evaluation of the base and EMA models at every round."""

    episodes: int = pydantic.Field(
        50, ge=1, le=50, description="Evaluation episodes per task, on the official initial states (LIBERO: 50)."
    )
    eaug_magnitude: float = pydantic.Field(
        0.0,
        ge=0,
        le=0.2,
        description="If > 0 (metres), also evaluate on official states plus offsets of this size (robustness view).",
    )


class RobustnessSection(Section):
    """The robustness view: the base and EMA models of every round evaluated on LIBERO-PRO's
    perturbed suites (envs/variants.py, seil_core/robustness.py), on each variant's own initial states."""

    variants: list[str] = pydantic.Field(
        [],
        description="LIBERO-PRO variants of the run's suite (swap, object, temp_x0.1, with_mug, ...; 'all': every "
        "one the suite has); empty: off. A name the suite lacks, or a variant the policy cannot be scored on "
        "(a new task, a paraphrase, an object the state observation has no slot for), is skipped with the reason.",
    )
    episodes: int = pydantic.Field(
        10, ge=1, le=50, description="Episodes per task and variant, on the variant's initial states 0, 1, ..."
    )
    rounds: Literal["every", "ends"] = pydantic.Field(
        "every",
        description="Which rounds get the view: 'every' round, or only the 'ends': round 0 (the baseline) and the "
        "run's last round (SEIL; Table I's two methods), at about 1/(rounds+1) x 2 of the cost. A run later "
        "resumed with more rounds has the view on its old last round too.",
        **_schedule(),  # it picks the rounds that run the stage, not what the stage computes
    )

    def measures(self, round_index: int, last: bool) -> bool:
        """Whether round `round_index` (`last`: the run stops after it) evaluates the view."""
        return bool(self.variants) and (self.rounds == "every" or round_index == 0 or last)

    @pydantic.field_validator("variants")
    @classmethod
    def _known_variants(cls, v: list[str]) -> list[str]:
        if not v:
            return v
        from envs.variants import all_variant_names

        known = sorted({n for names in all_variant_names().values() for n in names})
        bad = [n for n in v if n != "all" and n not in known]
        if bad:
            raise ValueError(f"unknown LIBERO-PRO variant {', '.join(map(repr, bad))}; known: all, {', '.join(known)}")
        dupes = sorted({n for n in v if v.count(n) > 1})
        if dupes:
            raise ValueError(f"variant given twice: {', '.join(dupes)}")
        return v


SECTIONS: dict[str, type[Section]] = {
    "demos": DemosSection,
    "policy": PolicySection,
    "evolution": EvolutionSection,
    "rollout": RolloutSection,
    "selector": SelectorSection,
    "selection": SelectionSection,
    "eval": EvalSection,
    "robustness": RobustnessSection,
}

# Flat field of the configs written before the sections -> (section, field).
FLAT_FIELDS: dict[str, tuple[str, str]] = {
    "shots": ("demos", "shots"),
    "demos": ("demos", "store"),  # flat `demos` was the store path (a string or null)
    "preset": ("policy", "preset"),
    "train_steps": ("policy", "train_steps"),
    "ema_decay": ("policy", "ema_decay"),
    "rounds": ("evolution", "rounds"),
    "patience": ("evolution", "patience"),
    "grow_pool": ("evolution", "grow_pool"),
    "rollouts_per_model": ("rollout", "per_model"),
    "eaug": ("rollout", "eaug"),
    "eaug_magnitude": ("rollout", "eaug_magnitude"),
    "maug": ("rollout", "maug"),
    "use_selector": ("selector", "enabled"),
    "selector_variant": ("selector", "variant"),
    "selector_epochs": ("selector", "epochs"),
    "k": ("selection", "k"),
    "scheme": ("selection", "scheme"),
    "eval_episodes": ("eval", "episodes"),
    "eval_eaug_magnitude": ("eval", "eaug_magnitude"),
}


class RunConfig(pydantic.BaseModel):
    """A SEIL evolution: round 0 trains on the expert demos, rounds 1.. evolve the pool."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True)

    suite: Suite = pydantic.Field("libero_object", description="LIBERO suite the run trains and evaluates on.")
    tasks: list[int] | None = pydantic.Field(None, description="Task indices of the suite (0-9); null: all ten.")
    obs: Literal["state", "rgb"] = pydantic.Field(
        "state", description="Policy observations: proprio + object poses, or cameras + proprio."
    )
    horizon: int | None = pydantic.Field(
        None,
        ge=1,
        le=2000,
        description="Step limit of rollouts and evaluation; null: LIBERO's (600). Lower it only for smoke tests.",
    )
    sim: Sim = pydantic.Field(
        "fast",
        description="Physics stepping of every env: 'fast' (one MuJoCo pass per substep, envs/fast_sim.py) or "
        "'exact' (robosuite's step); they agree to the solver's tolerance, not bit for bit.",
    )
    seed: int = pydantic.Field(0, description="Seed of everything random in the run.")
    workers: int = pydantic.Field(2, ge=1, le=64, description="Simulator worker processes per rollout/eval stage.")
    env_batch: int = pydantic.Field(
        8,
        ge=1,
        le=64,
        description="Episodes each worker steps side by side in rollouts and evaluations, the policy choosing "
        "their actions in one forward pass (seil_core.rollout.policy_episodes); results depend on it at float "
        "precision; 1: one episode at a time.",
    )

    demos: DemosSection = DemosSection()
    policy: PolicySection = PolicySection()
    evolution: EvolutionSection = EvolutionSection()
    rollout: RolloutSection = RolloutSection()
    selector: SelectorSection = SelectorSection()
    selection: SelectionSection = SelectionSection()
    eval: EvalSection = EvalSection()
    robustness: RobustnessSection = RobustnessSection()

    @pydantic.model_validator(mode="before")
    @classmethod
    def _sections_from_flat(cls, data: Any) -> Any:
        """A flat config (the fields before the sections) is moved into sections; `from_yaml` says so."""
        return nest(data)[0] if isinstance(data, dict) else data

    @pydantic.field_validator("tasks")
    @classmethod
    def _tasks_in_suite(cls, v):
        if v is None:
            return v
        bad = [t for t in v if not 0 <= t <= 9]
        if bad or not v or len(set(v)) != len(v):
            raise ValueError(f"tasks must be distinct indices 0-9, got {list(v)}")
        return sorted(v)

    @pydantic.model_validator(mode="after")
    def _holdout_leaves_training_demos(self):
        held, shots = self.selector.holdout_per_task, self.demos.shots
        if self.selector.enabled and held and self.demos.store is None and held >= shots:
            raise ValueError(
                f"selector.holdout_per_task ({held}) leaves no expert demo of {shots} per task (demos.shots) to "
                f"train the selector on; hold out fewer than {shots}, or 0 (its accuracy is then measured on "
                "the recorded demos only)"
            )
        return self

    @pydantic.model_validator(mode="after")
    def _selector_needs_tasks(self):
        if self.selector.enabled and self.evolution.rounds > 0 and self.tasks is not None and len(self.tasks) < 2:
            raise ValueError(
                "selector.enabled needs at least 2 tasks (the selector classifies trajectories "
                f"by task), got tasks {list(self.tasks)}; add tasks or set selector.enabled: false"
            )
        return self

    def dump(self) -> dict[str, Any]:
        """The config as plain YAML/JSON values, sections nested (what a run folder records)."""
        return self.model_dump(mode="json")

    @classmethod
    def from_yaml(cls, path: str | Path) -> RunConfig:
        """Load and validate; errors name the file and the field. A file may start from another
        with `extends: OTHER.yaml` (relative to it) and override fields (sections merge field by
        field)."""
        raw = load_yaml(Path(path))
        try:
            return cls.model_validate(raw)
        except pydantic.ValidationError as e:
            raise ConfigError(f"{path}: {format_validation_error(e)}") from e


def nest(raw: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """`raw` with every flat field (FLAT_FIELDS) moved into its section, and the list of moves
    ("k -> selection.k"). A field given both ways is an error naming both."""
    out: dict[str, Any] = {}
    moved: list[str] = []
    given: dict[str, str] = {}  # "section.field" -> how the file named it

    def put(section: str, field: str, value: Any, name: str) -> None:
        target = out.setdefault(section, {})
        where = f"{section}.{field}"
        if field in target and target[field] != value:
            raise ConfigError(
                f"{where} is given twice: {target[field]!r} (as {given[where]!r}) and {value!r} (as {name!r}); keep one"
            )
        target[field], given[where] = value, name

    for name, value in raw.items():
        flat = name in FLAT_FIELDS and not (name == "demos" and not (value is None or isinstance(value, str)))
        if flat:
            section, field = FLAT_FIELDS[name]
            put(section, field, value, name)
            moved.append(f"{name} -> {section}.{field}")
        elif name in SECTIONS and isinstance(value, dict) and isinstance(out.get(name, {}), dict):
            for field, v in value.items():
                put(name, field, v, f"{name}.{field}")
        else:
            out[name] = value  # a scope field, a section instance, or a bad value for validation to name
    return out, moved


def merge(*layers: dict[str, Any]) -> dict[str, Any]:
    """Later layers override earlier ones; sections (nested mappings) merge field by field. Flat
    fields are nested first (`nest`)."""
    out: dict[str, Any] = {}
    for layer in layers:
        for k, v in nest(layer)[0].items():
            out[k] = {**out[k], **v} if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def nested(where: str, fields: dict[str, Any]) -> dict[str, Any]:
    """`fields` with flat ones moved into their sections (`nest`), with a FutureWarning naming
    `where` and the new names; errors name `where`."""
    try:
        own, moved = nest(fields)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    if moved:
        warnings.warn(
            f"{where}: flat config fields are deprecated, use the sections: {', '.join(moved)}",
            FutureWarning,
            stacklevel=3,
        )
    return own


def load_yaml(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A config file's fields, nested, with the files it `extends` merged under it. Flat fields are
    moved into their sections with a FutureWarning that names the file and the new names."""
    if path.resolve() in seen:
        raise ConfigError(f"{path}: 'extends' loops back to itself")
    raw = read_mapping(path, f" (extended by {seen[-1]})" if seen else "")
    parent = raw.pop("extends", None)
    own = nested(str(path), raw)
    if parent is None:
        return own
    return merge(load_yaml(path.parent / parent, (*seen, path.resolve())), own)


def read_mapping(path: Path, note: str = "") -> dict[str, Any]:
    """The YAML mapping in the file at `path`, as written (no `extends`, no nesting)."""
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file{note}")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from e
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of fields, got {type(raw).__name__}")
    return raw


class ConfigError(SeilError, ValueError):
    """A config that cannot be used; the message names the file, the field and the reason."""


def format_validation_error(e: pydantic.ValidationError) -> str:
    parts = []
    for err in e.errors():
        field = ".".join(str(x) for x in err["loc"]) or "(root)"
        parts.append(f"{field}: {err['msg']} (got {err.get('input')!r})")
    return "; ".join(parts)
