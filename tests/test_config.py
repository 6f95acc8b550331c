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


def test_ablation_rows_differ_only_where_named():
    root = Path(__file__).resolve().parents[1] / "configs"
    paper = RunConfig.from_yaml(root / "paper.yaml").model_dump()
    row = RunConfig.from_yaml(root / "ablation" / "components-evolve-maug.yaml").model_dump()
    changed = {k for k in paper if paper[k] != row[k]}
    assert changed == {"rounds", "eaug", "use_selector"}
    assert row["maug"] and not row["eaug"] and not row["use_selector"]


@pytest.mark.parametrize(
    "text, field",
    [
        ("suite: libero_99", "suite"),
        ("shots: 0", "shots"),
        ("k: -1", "k"),
        ("scheme: random", "scheme"),
        ("tasks: [3, 12]", "tasks"),
        ("eaug_magnitude: 5", "eaug_magnitude"),
        ("rolouts_per_model: 10", "rolouts_per_model"),
        ("tasks: [2]", "use_selector"),
    ],
)
def test_bad_values_name_the_field(tmp_path, text, field):
    p = tmp_path / "bad.yaml"
    p.write_text(text + "\n")
    with pytest.raises(ConfigError) as e:
        RunConfig.from_yaml(p)
    assert str(p) in str(e.value) and field in str(e.value)


def test_extends_and_errors(tmp_path):
    (tmp_path / "base.yaml").write_text("suite: libero_goal\nshots: 4\n")
    (tmp_path / "row.yaml").write_text("extends: base.yaml\nshots: 2\n")
    cfg = RunConfig.from_yaml(tmp_path / "row.yaml")
    assert (cfg.suite, cfg.shots) == ("libero_goal", 2)
    (tmp_path / "loop.yaml").write_text("extends: loop.yaml\n")
    with pytest.raises(ConfigError, match="loops"):
        RunConfig.from_yaml(tmp_path / "loop.yaml")
    with pytest.raises(ConfigError, match="no such config"):
        RunConfig.from_yaml(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        RunConfig.from_yaml(tmp_path / "list.yaml")
