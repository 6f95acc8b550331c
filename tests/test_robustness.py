"""The robustness view in a run and in the report: `robustness.variants` adds an evaluate-robustness
stage per model and round (off by default: an old run's config is the same run), its record holds
each variant's rate and the variants skipped with the reason, and `seil report` tables it (suite x
variant x method, per round, SEIL > baseline paired per variant) with Wilson intervals, from a run's
per-episode records."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import prefect_home
from test_report import cell, eval_view, markdown, rows_of, section, table_row, write_sweep

from flows.report.publish import markdown as run_markdown
from seil_core.config import RunConfig

REPO = Path(__file__).resolve().parents[1]
SKIPPED = "an added object (libero_mug_yellow_1) that the state observation has no slot for"


def test_the_view_is_off_by_default_and_keys_only_its_stage():
    from flows.stages import STAGES
    from flows.sweep import same_config

    base = RunConfig()
    old = base.dump()
    old.pop("robustness")  # a run recorded before the section existed
    assert same_config(old, base)
    on = base.model_copy(update={"robustness": base.robustness.model_copy(update={"variants": ["swap"]})})
    assert {n for n, s in STAGES.items() if s.config_key(on) != s.config_key(base)} == {"evaluate-robustness"}
    assert STAGES["evaluate-robustness"].config_key(on)["robustness"] == {"variants": ["swap"], "episodes": 10}


def test_rounds_ends_measures_round_0_and_the_last_and_keys_nothing():
    from flows.stages import STAGES

    every = RunConfig(robustness={"variants": ["swap"]})
    ends = RunConfig(robustness={"variants": ["swap"], "rounds": "ends"})
    # which rounds run the stage is scheduling: the stage computes the same thing either way
    assert all(s.config_key(ends) == s.config_key(every) for s in STAGES.values())
    assert [every.robustness.measures(k, last=k == 3) for k in range(4)] == [True] * 4
    assert [ends.robustness.measures(k, last=k == 3) for k in range(4)] == [True, False, False, True]
    assert not RunConfig(robustness={"rounds": "ends"}).robustness.measures(0, last=True)  # no variants: off
    with pytest.raises(ValueError, match="rounds"):
        RunConfig(robustness={"variants": ["swap"], "rounds": "last"})


def _add_robustness(run_dir: Path, rates: list[float]) -> None:
    """A robustness view of variant swap (rate per round, base and EMA alike) into a run written by
    test_report.write_sweep: the summary's records and round-NNN/robustness-<model>.json."""
    path = run_dir / "summary.json"
    summary = json.loads(path.read_text())
    for k, rate in enumerate(rates):
        record = summary["rounds"][k]
        record["success_rate_robustness"] = {"swap": {"base": rate, "ema": rate}}
        record["robustness_skipped"] = {"with_mug": SKIPPED}
        for model in ("base", "ema"):
            out = run_dir / f"round-{k:03d}" / f"robustness-{model}.json"
            rows = eval_view(rate, k, "official")["episodes"]
            out.write_text(json.dumps({"variants": {"swap": {"episodes": rows}}, "skipped": {"with_mug": SKIPPED}}))
            record["stages"][f"evaluate-robustness-{model}"] = {
                "cached": False,
                "seconds": 5.0,
                "started": 1000.0,
                "info": {},
                "path": f"round-{k:03d}/robustness-{model}.json",
            }
    path.write_text(json.dumps(summary))


def test_report_tables_the_robustness_view(tmp_path):
    runs = {("seil", 1, s): ([(0.4, 0.4, None, None), (0.8, 0.8, None, None)], 0.1, None) for s in (0, 1)}
    folder = write_sweep(tmp_path, "rob", ["seil"], runs)
    before = markdown(folder)
    assert "Robustness" not in before  # no run measured it: the report is as it was
    rates = {0: [0.2, 0.6], 1: [0.3, 0.7]}  # 20 episodes per round and seed
    for seed, r in rates.items():
        _add_robustness(tmp_path / "runs" / f"abl-seil-1shot-seed{seed}", r)
    md = markdown(folder, tmp_path / "csv")
    rob = section(md, "## Robustness: LIBERO-PRO perturbed suites")
    assert before.split("## Time per stage")[0] in md  # the other sections are unchanged
    method = section(md, "### Robustness, row `seil`: base model")
    assert table_row(method, "libero_object", "swap")[2:] == ["baseline", cell(10, 40, "20.0 / 30.0")]
    assert f"| libero_object | swap | SEIL | {cell(26, 40, '60.0 / 70.0')} |" in method
    per_round = section(md, "### Robustness per round: libero_object, 1-shot, row `seil`")
    assert f"| swap | 1 | {cell(26, 40, '60.0 / 70.0')} | {cell(26, 40, '60.0 / 70.0')} |" in per_round
    claim = table_row(section(md, "### Robustness: SEIL > baseline per variant"), "SEIL > baseline")
    assert claim[1:4] == ["libero_object", "1", "swap"] and claim[6] == "40 (2)" and claim[-2] == "agrees"
    assert rob.startswith("## Robustness") and f"| libero_object | with_mug | {SKIPPED} |" in section(
        md, "### Variants not scored"
    )
    csv_rows = rows_of(tmp_path / "csv" / "robustness.csv")
    last = [r for r in csv_rows if r["round"] == "last" and r["model"] == "base"]
    assert [(r["variant"], r["successes"], r["episodes"]) for r in last] == [("swap", "26", "40")]


def test_a_runs_own_report_lists_the_variants():
    summary = {
        "rounds": [
            {
                "round": 0,
                "success_rate": {"base": 0.5, "ema": 0.25},
                "stages": {},
                "success_rate_robustness": {"swap": {"base": 0.1, "ema": 0.2}},
            }
        ],
        "run_stages": {},
        "wall_seconds": 10.0,
    }
    assert "| 0 | swap | 10.0 | 20.0 |" in run_markdown(summary)


TINY = """\
suite: libero_object
tasks: [0]
horizon: 30
workers: 2
demos: {shots: 1}
policy: {train_steps: 20}
evolution: {rounds: 0}
selector: {enabled: false}
eval: {episodes: 1}
robustness: {variants: [swap, with_mug], episodes: 2}
"""


@pytest.mark.slow
def test_a_tiny_run_evaluates_the_variants_and_reports_them(tmp_path):
    """Round 0 of a run (every round runs the same stages; the report's round-against-round claim
    is checked above on synthetic records): the evaluate-robustness stages of both models, their
    records, the skipped variant said so, and `seil report` on the run folder."""
    (tmp_path / "tiny.yaml").write_text(TINY)
    env = {
        **os.environ,
        "PREFECT_HOME": prefect_home(tmp_path),
        "PREFECT_LOGGING_LEVEL": "WARNING",
        "PYTHONPATH": str(REPO),
    }
    cmd = [sys.executable, "-m", "flows.cli", "evolve", "--config", str(tmp_path / "tiny.yaml"), "--name", "tiny"]
    done = subprocess.run(
        [*cmd, "--root", str(tmp_path / "art")], env=env, cwd=REPO, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "round 0 robustness: swap base" in done.stdout and f"robustness: with_mug skipped: {SKIPPED}" in done.stdout
    run_dir = tmp_path / "art" / "runs" / "tiny"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert "evaluate-robustness" in summary["stage_codes"]
    (record,) = summary["rounds"]
    assert list(record["success_rate_robustness"]) == ["swap"], record
    assert SKIPPED in record["robustness_skipped"]["with_mug"]
    assert {"evaluate-robustness-base", "evaluate-robustness-ema"} <= set(record["stages"])
    rows = {}
    for model in ("base", "ema"):
        result = json.loads((run_dir / "round-000" / f"robustness-{model}.json").read_text())
        rows[model] = result["variants"]["swap"]["episodes"]
        assert [(e["task_index"], e["init_state_index"], e["init_source"]) for e in rows[model]] == [
            (0, 0, "libero-pro"),
            (0, 1, "libero-pro"),
        ]
    from seil_core.stats import pair_outcomes

    assert [len(x) for x in pair_outcomes(rows["base"], rows["ema"])] == [2, 2]  # the same variant states
    out = subprocess.run(
        [sys.executable, "-m", "flows.cli", "report", str(run_dir), "--out", str(tmp_path / "rep")],
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "| libero_object | swap | baseline |" in md and "| libero_object | with_mug |" in md
    assert (tmp_path / "rep" / "robustness.csv").is_file()
