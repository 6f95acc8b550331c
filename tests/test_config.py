"""Run configs: every shipped YAML validates; bad values are refused naming the field."""

from pathlib import Path

import pytest

from envs.suites import SUITES
from seil_core.config import ConfigError, RunConfig

ROOT = Path(__file__).resolve().parents[1] / "configs"
SWEEPS = sorted(ROOT.glob("sweeps/*.yaml"))
CONFIGS = sorted(set(ROOT.glob("**/*.yaml")) - set(SWEEPS))


def test_suites_match_env_layer():
    assert set(RunConfig.model_fields["suite"].annotation.__args__) == set(SUITES)


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_validate(path):
    RunConfig.from_yaml(path)


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.name)
def test_shipped_sweeps_expand(path):
    from flows.sweep import load_sweep

    sweep, runs = load_sweep(path)
    assert len(runs) == (len(sweep.seeds) * len(sweep.suites or [None]) * len(sweep.shots or [None]) * len(sweep.rows))


def _dotted(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_dotted(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def test_ablation_rows_differ_only_where_named():
    root = Path(__file__).resolve().parents[1] / "configs"
    paper = _dotted(RunConfig.from_yaml(root / "paper.yaml").dump())
    row = _dotted(RunConfig.from_yaml(root / "ablation" / "components-evolve-maug.yaml").dump())
    changed = {k for k in paper if paper[k] != row[k]}
    assert changed == {"evolution.rounds", "rollout.eaug", "selector.enabled"}
    assert row["rollout.maug"] and not row["rollout.eaug"] and not row["selector.enabled"]


def test_shipped_configs_use_the_sections():
    """No shipped config uses a flat (deprecated) field name."""
    import warnings

    from flows.sweep import load_sweep

    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        for path in CONFIGS:
            RunConfig.from_yaml(path)
        for path in SWEEPS:
            load_sweep(path)


@pytest.mark.parametrize(
    "text, field",
    [
        ("suite: libero_99", "suite"),
        ("demos: {shots: 0}", "demos.shots"),
        ("selection: {k: -1}", "selection.k"),
        ("selection: {scheme: random}", "selection.scheme"),
        ("tasks: [3, 12]", "tasks"),
        ("rollout: {eaug_magnitude: 5}", "rollout.eaug_magnitude"),
        ("rollout: {per_modell: 10}", "rollout.per_modell"),
        ("rolouts_per_model: 10", "rolouts_per_model"),
        ("tasks: [2]", "selector.enabled"),
        ("eval: 3", "eval"),
        ("rollout: {mix: p1p2p5}", "rollout.mix"),
        ("rollout: {mix: base-default-ema-eaug, maug: false}", "rollout.maug"),
        ("rollout: {mix: all, eaug: false}", "rollout.eaug"),
        ("policy: {retrain: warm}", "policy.retrain"),
        ("policy: {steps_per_episode: 0}", "policy.steps_per_episode"),
        ("policy: {max_train_steps: 5000}", "policy.steps_per_episode"),
        ("policy: {train_steps: 3000, steps_per_episode: 10, max_train_steps: 100}", "policy.max_train_steps"),
        ("policy: {ema_decay: 1.0}", "policy.ema_decay"),
        ("policy: {ema_warmup: sometimes}", "policy.ema_warmup"),
        ("selector: {holdout_per_task: 1}", "selector.holdout_per_task"),
        ("selector: {variant: sequence, pretrained_path: /x/resnet18.pth}", "selector.pretrained_path"),
    ],
)
def test_bad_values_name_the_field(tmp_path, text, field):
    p = tmp_path / "bad.yaml"
    p.write_text(text + "\n")
    with pytest.raises(ConfigError) as e:
        RunConfig.from_yaml(p)
    assert str(p) in str(e.value) and field in str(e.value)


def test_flat_files_still_load_with_a_warning_naming_the_new_names(tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("shots: 2\nrollouts_per_model: 10\nk: 3\nuse_selector: false\neval_episodes: 5\ndemos: null\n")
    nested = tmp_path / "nested.yaml"
    nested.write_text(
        "demos: {shots: 2, store: null}\nrollout: {per_model: 10}\nselection: {k: 3}\n"
        "selector: {enabled: false}\neval: {episodes: 5}\n"
    )
    with pytest.warns(FutureWarning) as w:
        old = RunConfig.from_yaml(flat)
    message = str(w[0].message)
    assert str(flat) in message
    for move in (
        "shots -> demos.shots",
        "k -> selection.k",
        "use_selector -> selector.enabled",
        "demos -> demos.store",
    ):
        assert move in message
    assert old == RunConfig.from_yaml(nested)


def test_a_field_given_flat_and_nested_is_refused(tmp_path):
    p = tmp_path / "both.yaml"
    p.write_text("k: 3\nselection: {k: 4}\n")
    with pytest.raises(ConfigError, match=r"selection.k is given twice: 3 \(as 'k'\) and 4 \(as 'selection.k'\)"):
        RunConfig.from_yaml(p)


def test_extends_merges_sections_field_by_field(tmp_path):
    (tmp_path / "base.yaml").write_text("rollout: {per_model: 7, eaug_magnitude: 0.05}\nselection: {k: 3}\n")
    (tmp_path / "row.yaml").write_text("extends: base.yaml\nrollout: {eaug: false}\n")
    cfg = RunConfig.from_yaml(tmp_path / "row.yaml")
    assert (cfg.rollout.per_model, cfg.rollout.eaug_magnitude, cfg.rollout.eaug, cfg.selection.k) == (7, 0.05, False, 3)


def test_stage_keys_take_their_sections():
    """A stage's config key changes with a field of a section it uses, never with one it does not;
    scheduling fields (rounds, maug, workers) are in no key."""
    from flows.stages import STAGES

    base = RunConfig()
    changes = {
        "demos.shots": 2,
        "policy.train_steps": 10,
        "rollout.per_model": 3,
        "rollout.eaug_magnitude": 0.05,
        "selector.epochs": 2,
        "selection.k": 4,
        "eval.episodes": 3,
        "rollout.maug": False,
        "evolution.rounds": 1,
        "workers": 4,
        "horizon": 100,
        "sim": "exact",
        "policy.steps_per_episode": 100,
        "policy.max_train_steps": 9000,
        "policy.retrain": "finetune",
        "policy.ema_decay": 0.99,
        "policy.ema_warmup": "timm",
        "rollout.mix": "all",
        "rollout.eaug_first_round": False,
        "selector.holdout_per_task": 1,
        "selector.pretrained_path": "/weights/resnet18.pth",
        "robustness.variants": ["swap"],
        "robustness.episodes": 3,
    }
    users = {
        "demos.shots": {"expert-demos"},
        "policy.train_steps": {"train-policy"},
        "rollout.per_model": {"record"},
        "rollout.eaug_magnitude": {"record"},
        "selector.epochs": {"train-selector"},
        "selection.k": {"select"},
        "eval.episodes": {"evaluate"},
        "rollout.maug": set(),
        "evolution.rounds": set(),
        "workers": set(),
        "horizon": {"record", "evaluate", "evaluate-robustness"},
        "sim": {"expert-demos", "record", "evaluate", "evaluate-robustness"},
        "policy.steps_per_episode": {"train-policy"},
        "policy.max_train_steps": {"train-policy"},
        # the mix, the E_aug schedule and fine-tuning pick stages, their `scenes` and inputs (in their keys)
        "policy.retrain": set(),
        "policy.ema_decay": {"train-policy"},
        "policy.ema_warmup": {"train-policy"},
        "rollout.mix": set(),
        "rollout.eaug_first_round": set(),
        "selector.holdout_per_task": {"train-selector"},
        "selector.pretrained_path": {"train-selector"},
        "robustness.variants": {"evaluate-robustness"},
        "robustness.episodes": {"evaluate-robustness"},
    }
    for dotted, value in changes.items():
        if "." in dotted:
            section, field = dotted.split(".")
            cfg = base.model_copy(update={section: getattr(base, section).model_copy(update={field: value})})
        else:
            cfg = base.model_copy(update={dotted: value})
        moved = {n for n, s in STAGES.items() if s.config_key(cfg) != s.config_key(base)}
        assert moved == users[dotted], dotted


def test_stage_bodies_read_only_what_their_key_holds():
    """Every `cfg.X` (and `cfg.X.Y`) a stage body or a helper it calls reads is in the stage's
    scope or sections, or is `workers` (how many processes, not what they compute)."""
    import ast
    import inspect
    import textwrap

    from flows import stages

    def reads(fn, seen):
        if fn in seen:
            return set()
        seen.add(fn)
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
        out = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and getattr(n.value, "id", None) == "cfg"}
        for n in ast.walk(tree):
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name):
                helper = getattr(stages, n.func.id, None)
                if inspect.isfunction(helper) and helper.__module__ == stages.__name__:
                    out |= reads(helper, seen)
        return out

    for name, stage in stages.STAGES.items():
        used = reads(stage.body, set())
        assert used or name == "merge-pool", name  # the check sees the reads (merge-pool reads none)
        assert used <= set(stage.scope) | set(stage.sections) | {"workers"}, (name, used)


def test_extends_and_errors(tmp_path):
    (tmp_path / "base.yaml").write_text("suite: libero_goal\ndemos: {shots: 4}\n")
    (tmp_path / "row.yaml").write_text("extends: base.yaml\ndemos: {shots: 2}\n")
    cfg = RunConfig.from_yaml(tmp_path / "row.yaml")
    assert (cfg.suite, cfg.demos.shots) == ("libero_goal", 2)
    (tmp_path / "loop.yaml").write_text("extends: loop.yaml\n")
    with pytest.raises(ConfigError, match="loops"):
        RunConfig.from_yaml(tmp_path / "loop.yaml")
    with pytest.raises(ConfigError, match="no such config"):
        RunConfig.from_yaml(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        RunConfig.from_yaml(tmp_path / "list.yaml")


def _rollout(**fields):
    from seil_core.config import RolloutSection

    return RolloutSection(**fields)


def test_the_mix_chooses_the_model_per_scene():
    """Which model rolls out on which scenes, per mix and round (the paper's Fig. 4 / Table II)."""
    today = _rollout()
    assert today.plan(0) == today.plan(3) == (("base", "eaug"), ("ema", "eaug"))
    assert _rollout(maug=False).plan(0) == (("base", "eaug"),)
    assert _rollout(eaug=False).plan(1) == (("base", "default"), ("ema", "default"))
    paper = _rollout(mix="base-default-ema-eaug")
    assert paper.plan(0) == paper.plan(2) == (("base", "default"), ("ema", "eaug"))
    every = _rollout(mix="all")
    assert every.plan(1) == (("base", "default"), ("ema", "default"), ("ema", "eaug"))
    # no E_aug in the first harvest (round 0's rollouts, which train round 1), E_aug from then on
    late = _rollout(eaug_first_round=False)
    assert late.plan(0) == (("base", "default"), ("ema", "default"))
    assert late.plan(1) == (("base", "eaug"), ("ema", "eaug"))
    assert _rollout(mix="base-default-ema-eaug", eaug_first_round=False).plan(0) == (
        ("base", "default"),
        ("ema", "default"),
    )
    assert _rollout(mix="all", eaug_first_round=False).plan(0) == (("base", "default"), ("ema", "default"))


def test_training_steps_fixed_or_scaled_with_the_pool():
    from seil_core.config import PolicySection

    assert PolicySection().steps_for(40) is None  # the preset's
    assert PolicySection(train_steps=500).steps_for(40) == 500
    scaled = PolicySection(train_steps=1000, steps_per_episode=100, max_train_steps=5000)
    assert [scaled.steps_for(n) for n in (4, 10, 20, 60, 500)] == [1000, 1000, 2000, 5000, 5000]
    # the preset's steps are the floor when train_steps is null (cpu: 3000), no cap without max_train_steps
    assert PolicySection(steps_per_episode=100).steps_for(10) == 3000
    assert PolicySection(steps_per_episode=100).steps_for(100) == 10_000


def test_policy_overrides_leave_the_preset_alone_unless_given():
    from seil_core.config import PolicySection
    from seil_core.policy_config import PolicyConfig

    assert PolicySection().overrides() == {}
    assert PolicySection(ema_decay=0.99, ema_warmup="timm").overrides() == {"ema_decay": 0.99, "ema_warmup": "timm"}
    # the paper preset keeps the paper's EMA exactly; the cpu preset's differs from the base model
    paper, cpu = PolicyConfig.preset("paper"), PolicyConfig.preset("cpu")
    assert (paper.ema_decay, paper.ema_warmup) == (0.999, "none")
    assert cpu.ema_warmup == "debias"
    # checkpoints written before the modes stored a bool
    assert PolicyConfig.preset("cpu", ema_warmup=True).ema_warmup == "timm"
    assert PolicyConfig.preset("cpu", ema_warmup=False).ema_warmup == "none"


def test_old_configs_load_with_the_new_fields_at_their_defaults(tmp_path):
    p = tmp_path / "old.yaml"
    p.write_text("policy: {preset: cpu, train_steps: 2000, ema_decay: 0.999}\nrollout: {per_model: 4}\n")
    cfg = RunConfig.from_yaml(p)
    assert (cfg.policy.retrain, cfg.policy.steps_per_episode, cfg.policy.steps_for(99)) == ("scratch", None, 2000)
    assert cfg.policy.overrides() == {"ema_decay": 0.999}
    assert (cfg.rollout.mix, cfg.rollout.eaug_first_round) == ("same", True)
    assert (cfg.selector.holdout_per_task, cfg.selector.pretrained_path) == (0, None)


def test_env_batch_default_is_the_rollout_layers():
    from seil_core.config import RunConfig
    from seil_core.rollout import ENV_BATCH

    assert RunConfig().env_batch == ENV_BATCH
    with pytest.raises(ValueError, match="env_batch"):
        RunConfig(env_batch=0)
