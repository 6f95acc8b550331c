"""Sweeps: the product of suites x shots x rows x seeds as evolve runs; stages that runs share are
computed once and copied; a finished run is never recomputed."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TINY_RUN, prefect_home

from flows.caching import copy_artifact, find_reusable, make_artifact, record_output, write_manifest
from flows.sweep import load_sweep
from seil_core.config import ConfigError

REPO = Path(__file__).resolve().parents[1]


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_expansion_order_names_and_row_files(tmp_path):
    _write(tmp_path / "base.yaml", "suite: libero_object\ntasks: [0, 1]\ndemos: {shots: 1}\nevolution: {rounds: 3}\n")
    _write(
        tmp_path / "ablation" / "no-maug.yaml",
        "extends: ../base.yaml\nrollout: {maug: false}\nevolution: {rounds: 2}\n",
    )
    sweep = _write(
        tmp_path / "sweeps" / "mini.yaml",
        """\
base: ../base.yaml
run: {policy: {train_steps: 7}}
suites: [libero_object, libero_spatial]
shots: [1, 2]
seeds: [3, 4]
rows:
  seil: {}
  no-maug: ../ablation/no-maug.yaml
""",
    )
    _, runs = load_sweep(sweep)
    assert len(runs) == 2 * 2 * 2 * 2
    # seed-major: every run of seed 3 before any of seed 4
    assert [r.seed for r in runs] == [3] * 8 + [4] * 8
    assert runs[0].run == "mini-libero_object-1shot-seil-seed3"
    assert runs[1].run == "mini-libero_object-1shot-no-maug-seed3"
    assert len({r.run for r in runs}) == len(runs)
    by_name = {r.run: r.config for r in runs}
    seil = by_name["mini-libero_spatial-2shot-seil-seed4"]
    assert (
        seil.suite,
        seil.demos.shots,
        seil.seed,
        seil.policy.train_steps,
        seil.evolution.rounds,
        seil.rollout.maug,
    ) == (
        "libero_spatial",
        2,
        4,
        7,
        3,
        True,
    )
    # a row file's own fields override; its `extends` does not re-apply the base over the sweep's `run`
    row = by_name["mini-libero_object-2shot-no-maug-seed3"]
    assert (row.rollout.maug, row.evolution.rounds, row.policy.train_steps) == (False, 2, 7)
    # sections merge field by field: the row set evolution.rounds, the base's other fields stay
    assert row.demos.shots == 2 and row.tasks == [0, 1]


@pytest.mark.parametrize(
    "body, message",
    [
        ("base: base.yaml\nrows: {a: {selection: {k: 0}}}\n", "row 'a'"),
        ("base: base.yaml\nrows: {a: nothere.yaml}\n", "no such config file"),
        ("base: base.yaml\nseeds: []\n", "seeds"),
        ("base: base.yaml\nsuites: [libero_100]\n", "suites"),
        ("base: missing.yaml\n", "missing.yaml"),
        ("base: base.yaml\nrows: {'a b': {}}\n", "row names"),
    ],
)
def test_bad_sweep_names_the_problem(tmp_path, body, message):
    _write(tmp_path / "base.yaml", "suite: libero_object\n")
    with pytest.raises(ConfigError, match=message) as e:
        load_sweep(_write(tmp_path / "bad.yaml", body))
    assert "bad.yaml" in str(e.value) or "missing.yaml" in str(e.value)


def test_reuse_copies_a_valid_output_and_moves_its_paths(tmp_path):
    index = tmp_path / "stage-index"
    a = _write(tmp_path / "runs" / "a" / "policy" / "checkpoint-latest.pt", "weights")
    art = make_artifact("checkpoint", a.parent, 0.0, 1.0, checkpoint=str(a))
    write_manifest(art, "K")
    record_output(index, "K", a.parent)
    out_b = tmp_path / "runs" / "b" / "policy"
    out_b.parent.mkdir(parents=True)
    src = find_reusable(index, "K", out_b)
    assert src is not None and src.path == str(a.parent)
    assert find_reusable(index, "other-key", out_b) is None
    copied = copy_artifact(src, out_b, 5.0, 0.1)
    assert copied.fingerprint == art.fingerprint and copied.reused_from == str(a.parent)
    assert copied.info["checkpoint"] == str(out_b / "checkpoint-latest.pt")
    assert (out_b / "checkpoint-latest.pt").read_text() == "weights"
    # an output changed after it was indexed is not reused
    a.write_text("overwritten")
    assert find_reusable(index, "K", out_b) is None


def test_reuse_skips_the_output_itself(tmp_path):
    index = tmp_path / "idx"
    f = _write(tmp_path / "eval.json", "{}")
    write_manifest(make_artifact("json", f, 0.0, 0.0), "K")
    record_output(index, "K", f)
    assert find_reusable(index, "K", f) is None


TINY_SWEEP = """\
base: tiny.yaml
run: {selection: {k: 1}}
rows:
  ascending: {selection: {scheme: ascending}}
  uniform: {selection: {scheme: uniform}}
"""


@pytest.mark.slow
def test_tiny_sweep_shares_stages_and_skips_finished_runs(tmp_path):
    _write(tmp_path / "tiny.yaml", TINY_RUN)
    sweep = _write(tmp_path / "mini.yaml", TINY_SWEEP)
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    cmd = [
        str(Path(sys.executable).with_name("seil")),
        "sweep",
        "--config",
        str(sweep),
        "--root",
        str(tmp_path / "art"),
    ]
    done = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    sweep_folder = tmp_path / "art" / "sweeps" / "mini"
    record = json.loads((sweep_folder / "sweep.json").read_text())
    assert [(r["row"], r["status"]) for r in record["runs"]] == [("ascending", "finished"), ("uniform", "finished")]
    # run folders are recorded relative to the sweep folder
    first, second = (json.loads((sweep_folder / r["run_dir"] / "summary.json").read_text()) for r in record["runs"])
    # The second row differs only in the scheme: everything up to round 0's rollouts is copied...
    shared = {
        "expert-demos": second["run_stages"]["expert-demos"],
        "train-selector": second["run_stages"]["train-selector"],
        **{f"r0:{k}": v for k, v in second["rounds"][0]["stages"].items() if k != "select" and k != "merge-pool"},
    }
    for name, stage in shared.items():
        assert stage["reused_from"] and "-ascending-" in stage["reused_from"], (name, stage)
    # ...the selection (and what depends on it) is its own
    assert second["rounds"][0]["stages"]["select"]["reused_from"] is None
    assert first["rounds"][0]["success_rate"] == second["rounds"][0]["success_rate"]
    # Again: both runs are finished and not started again.
    again = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.count("finished before, not rerun") == 2, again.stdout
    # A run finished by other stage code re-enters evolve; its stages, whose keys still hold, are
    # not recomputed (Prefect's cache), and its summary then names the current code.
    summary_path = sweep_folder / record["runs"][0]["run_dir"] / "summary.json"
    stale = {
        **first,
        "code": "0123456789abcdef",
        "stage_codes": {**first["stage_codes"], "evaluate": "0123456789abcdef"},
    }
    summary_path.write_text(json.dumps(stale))
    third = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert third.returncode == 0, third.stdout + third.stderr
    assert third.stdout.count("finished before, not rerun") == 1, third.stdout
    assert "finished before by other stage code: resuming" in third.stdout, third.stdout
    redone = json.loads(summary_path.read_text())
    assert redone["code"] == first["code"] != stale["code"]
    assert redone["stage_codes"] == first["stage_codes"] != stale["stage_codes"]
    stages = [redone["run_stages"]["expert-demos"], *redone["rounds"][0]["stages"].values()]
    assert all(s["cached"] for s in stages), stages
    assert redone["rounds"][0]["success_rate"] == first["rounds"][0]["success_rate"]
    # --done-in: a run whose collected records are finished there is not rerun though its folder
    # under the root is gone (a fresh clone of results/), and collecting again keeps those records
    from flows.sweep import collect

    results = tmp_path / "results"
    collect("mini", root=tmp_path / "art", results=results)
    run_dir = sweep_folder / record["runs"][0]["run_dir"]
    shutil.rmtree(run_dir)
    fourth = subprocess.run(
        [*cmd, "--done-in", str(results)], env=env, cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert fourth.returncode == 0, fourth.stdout + fourth.stderr
    assert fourth.stdout.count(f"finished in {results}, not rerun") == 1, fourth.stdout
    assert fourth.stdout.count("finished before, not rerun") == 1, fourth.stdout
    assert not run_dir.exists()
    kept = collect("mini", root=tmp_path / "art", results=results)
    assert [r["status"] for r in kept["runs"]] == ["finished", "finished"], kept["runs"]
    assert json.loads((results / "runs" / record["runs"][0]["run"] / "summary.json").read_text()) == redone


STOPPING_SWEEP = """\
import sys
import flows.evolve
from flows.sweep import sweep

class Interrupted:  # an evolve run stopped by Ctrl-C (SIGTERM reaches it as SystemExit, also a BaseException)
    def with_options(self, **kw):
        def run(*a, **k):
            raise KeyboardInterrupt
        return run

flows.evolve.evolve = Interrupted()
# --suite: a suite the sweep does not hold selects nothing, and nothing is run
assert [r["status"] for r in sweep(sys.argv[1], root=sys.argv[2], suites=["libero_spatial"])["runs"]] == [
    "not run (suite not selected)"] * 2
try:
    sweep(sys.argv[1], root=sys.argv[2])
except KeyboardInterrupt:
    sys.exit(130)
"""


@pytest.mark.slow
def test_interrupted_sweep_records_the_run_as_stopped(tmp_path):
    _write(tmp_path / "tiny.yaml", TINY_RUN)
    sweep = _write(tmp_path / "mini.yaml", TINY_SWEEP)
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    done = subprocess.run(
        [sys.executable, "-c", STOPPING_SWEEP, str(sweep), str(tmp_path / "art")],
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 130, done.stdout + done.stderr
    record = json.loads((tmp_path / "art" / "sweeps" / "mini" / "sweep.json").read_text())
    assert [r["status"].split(" ")[0] for r in record["runs"]] == ["stopped", "pending"], record["runs"]


def test_sweep_refuses_a_seed_suite_or_shots_it_does_not_hold(tmp_path):
    from typer.testing import CliRunner

    from flows.cli import app

    _write(tmp_path / "tiny.yaml", TINY_RUN)
    sweep = _write(tmp_path / "mini.yaml", TINY_SWEEP)
    res = CliRunner().invoke(app, ["sweep", "--config", str(sweep), "--suite", "libero_goal"])
    assert (
        res.exit_code == 2 and "--suite libero_goal: not in" in res.output and "its values: libero_object" in res.output
    )
    res = CliRunner().invoke(app, ["sweep", "--config", str(sweep), "--seed", "0", "--seed", "3"])
    assert res.exit_code == 2 and "--seed 3: not in" in res.output and "its values: 0)" in res.output, res.output
    # --dry-run lists what the same --seed / --suite choice would run
    two = _write(
        tmp_path / "two.yaml", TINY_SWEEP.replace("run: {selection: {k: 1}}", "run: {selection: {k: 1}}\nseeds: [0, 1]")
    )
    res = CliRunner().invoke(
        app, ["sweep", "--config", str(two), "--root", str(tmp_path / "art"), "--dry-run", "--seed", "1"]
    )
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert [line.split("  ")[0] for line in lines] == ["not run (seed not selected)"] * 2 + ["to run"] * 2, lines
    assert all(line.endswith("seed1") for line in lines[2:]) and all(line.endswith("seed0") for line in lines[:2]), (
        lines
    )
    # --shots: a sweep over 1 and 2 shots runs only the chosen count; an absent one is refused
    shots = _write(
        tmp_path / "shots.yaml",
        TINY_SWEEP.replace("run: {selection: {k: 1}}", "run: {selection: {k: 1}}\nshots: [1, 2]"),
    )
    res = CliRunner().invoke(app, ["sweep", "--config", str(shots), "--shots", "3"])
    assert res.exit_code == 2 and "--shots 3: not in" in res.output and "its values: 1, 2)" in res.output, res.output
    res = CliRunner().invoke(
        app, ["sweep", "--config", str(shots), "--root", str(tmp_path / "art"), "--dry-run", "--shots", "2"]
    )
    assert res.exit_code == 0, res.output
    states = {line.split("  ")[-1]: line.split("  ")[0] for line in res.output.splitlines()}
    assert len(states) == 4 and all(
        state == ("to run" if "-2shot-" in run else "not run (shots not selected)") for run, state in states.items()
    ), states
    # --row: only the chosen ablation rows run; a row the sweep lacks is refused, naming its rows
    res = CliRunner().invoke(app, ["sweep", "--config", str(sweep), "--row", "descending"])
    assert res.exit_code == 2 and "--row descending: not in" in res.output, res.output
    assert "its values: ascending, uniform)" in res.output, res.output
    res = CliRunner().invoke(
        app, ["sweep", "--config", str(two), "--root", str(tmp_path / "art"), "--dry-run", "--row", "uniform"]
    )
    assert res.exit_code == 0, res.output
    states = {line.split("  ")[-1]: line.split("  ")[0] for line in res.output.splitlines()}
    assert len(states) == 4 and all(
        state == ("to run" if "-uniform-" in run else "not run (row not selected)") for run, state in states.items()
    ), states


def test_a_run_recorded_before_a_field_existed_is_the_same_run():
    from flows.sweep import same_config
    from seil_core.config import RunConfig

    cfg = RunConfig(suite="libero_spatial", tasks=[0, 1], demos={"shots": 2})
    recorded = json.loads(cfg.model_dump_json())
    assert same_config(recorded, cfg)
    evolution = {k: v for k, v in recorded["evolution"].items() if k != "grow_pool"}
    older = {**recorded, "evolution": evolution}  # a summary from before grow_pool
    assert same_config(older, cfg)
    assert not same_config(
        older, cfg.model_copy(update={"evolution": cfg.evolution.model_copy(update={"grow_pool": False})})
    )
    assert not same_config({**recorded, "demos": {"shots": 1}}, cfg)
    assert not same_config({**recorded, "demos": {"shots": 0}}, cfg)  # invalid today: not this run
    assert not same_config({**recorded, "shots": 1}, cfg)  # two values for demos.shots
    assert not same_config({**recorded, "retired_field": 1}, cfg)
    # a summary written before the sections (flat fields, as the committed results/ runs)
    flat = {"suite": "libero_spatial", "tasks": [0, 1], "shots": 2, "rollouts_per_model": 25, "k": 15}
    assert same_config(flat, cfg)
    assert not same_config({**flat, "k": 3}, cfg)
    assert not same_config(None, cfg)


def _finished_run(run_dir: Path, cfg, code: str | None = None) -> Path:
    """A run folder as a finished evolve run leaves it (its records and one non-record output)."""
    from flows.stages import stages_code

    summary = {"config": json.loads(cfg.model_dump_json()), "code": code or stages_code()}
    _write(run_dir / "summary.json", json.dumps(summary))
    _write(run_dir / "config.yaml", "seed: 0\n")
    _write(run_dir / "round-0" / "eval-base.json", '{"success_rate": 0.5}')
    _write(run_dir / "init_states.json", '{"check": {"disjoint": true}}')
    _write(run_dir / "round-0" / "policy" / "model.pt", "weights")
    return run_dir


def test_collect_copies_finished_runs_and_keeps_committed_ones_whose_cache_is_gone(tmp_path):
    from flows.sweep import STALE, collect, committed

    _write(tmp_path / "tiny.yaml", TINY_RUN)
    cfg_path = _write(
        tmp_path / "mini.yaml",
        TINY_SWEEP.replace("run: {selection: {k: 1}}", "run: {selection: {k: 1}}\nseeds: [0, 1, 2, 3]"),
    )
    runs = load_sweep(cfg_path)[1]
    art, results = tmp_path / "art", tmp_path / "results"
    # seed 0: committed earlier, its artifacts/ folder gone; seed 1: finished under artifacts/ now;
    # seed 2: committed by other stage code, not selected now; seed 3: committed by other stage
    # code, selected now, and not finished this time
    old = [_finished_run(results / "runs" / r.run, r.config) for r in runs if r.seed == 0]
    new = [_finished_run(art / "runs" / r.run, r.config) for r in runs if r.seed == 1]
    kept = [_finished_run(results / "runs" / r.run, r.config, code="0123456789abcdef") for r in runs if r.seed == 2]
    stale = [_finished_run(results / "runs" / r.run, r.config, code="0123456789abcdef") for r in runs if r.seed == 3]
    status = {0: "not run (seed not selected)", 1: "finished", 2: "not run (seed not selected)", 3: "failed: killed"}
    record = {
        "name": "mini",
        "config_path": str(cfg_path),
        "rows": sorted({r.row for r in runs}),
        "runs": [
            {
                "run": r.run,
                "run_dir": str(art / "runs" / r.run),
                "suite": r.suite,
                "shots": r.shots,
                "row": r.row,
                "seed": r.seed,
                "status": status[r.seed],
            }
            for r in runs
        ],
    }
    _write(art / "sweeps" / "mini" / "sweep.json", json.dumps(record))
    assert committed(cfg_path, results, seeds=[0]) and not committed(cfg_path, results, seeds=[1])
    assert not committed(cfg_path, results, seeds=[2]) and not committed(cfg_path, results)

    got = collect("mini", root=art, results=results)
    assert [e["status"] for e in got["runs"]] == ["finished"] * 4 + [STALE] * 2 + ["failed: killed"] * 2
    assert all(e["run_dir"] == str(results / "runs" / e["run"]) for e in got["runs"])
    written = json.loads((results / "sweeps" / "mini" / "sweep.json").read_text())  # paths relative to its folder
    assert [e["run_dir"] for e in written["runs"]] == [f"../../runs/{e['run']}" for e in got["runs"]]
    assert written["config_path"] == os.path.relpath(cfg_path, results / "sweeps" / "mini")
    assert all((d / "summary.json").is_file() for d in old)  # kept: the cache is gone, the code the same
    for src in new:  # copied: the records, not the outputs
        dst = results / "runs" / src.name
        assert sorted(str(p.relative_to(dst)) for p in dst.rglob("*") if p.is_file()) == [
            "config.yaml",
            "init_states.json",
            "round-0/eval-base.json",
            "summary.json",
        ]
    # other code's records: kept until a step selects their run, then replaced or removed
    assert all((d / "summary.json").is_file() for d in kept) and not any(d.exists() for d in stale)
    assert committed(cfg_path, results, seeds=[0]) and committed(cfg_path, results, seeds=[1])
    assert not committed(cfg_path, results, seeds=[2])  # kept, and still to be re-made
    # and the report says whose numbers they are
    from flows.report.render import stale_markdown
    from flows.report.runs import load

    reported = load(results / "sweeps" / "mini")
    assert sorted(r.folder.name for r in reported.stale) == sorted(d.name for d in kept)
    listing = "\n".join(stale_markdown(reported))
    assert listing.startswith("## Made by other stage code (2)") and "all stages 0123456789abcdef" in listing


def test_finished_compares_the_stages_a_run_recorded(tmp_path, monkeypatch):
    """A run summary's per-stage codes: a stage added since does not make the run stale; a changed
    or removed one does; a summary with only the one hash of all stages is compared on it."""
    import flows.sweep as sweep_mod
    from flows.stages import stage_codes
    from flows.sweep import finished

    _write(tmp_path / "tiny.yaml", TINY_RUN)
    cfg_path = _write(tmp_path / "mini.yaml", TINY_SWEEP)
    cfg = load_sweep(cfg_path)[1][0].config
    run = tmp_path / "run"

    def summary(**extra):
        _write(run / "summary.json", json.dumps({"config": json.loads(cfg.model_dump_json()), **extra}))

    codes = stage_codes()
    summary(code="0123456789abcdef", stage_codes=codes)
    assert finished(run, cfg) is True  # the per-stage record decides, not the old all-stage hash
    monkeypatch.setattr(sweep_mod, "stage_codes", lambda: {**codes, "robustness": "feedfacefeedface"})
    assert finished(run, cfg) is True  # a stage added since: not the run's
    monkeypatch.setattr(sweep_mod, "stage_codes", lambda: {**codes, "evaluate": "feedfacefeedface"})
    assert finished(run, cfg) is None  # a stage it ran changed
    monkeypatch.setattr(sweep_mod, "stage_codes", lambda: {n: c for n, c in codes.items() if n != "select"})
    assert finished(run, cfg) is None  # a stage it recorded is gone
    monkeypatch.undo()
    summary(code="0123456789abcdef")
    assert finished(run, cfg) is None  # no per-stage record: the all-stage hash
    summary(code=sweep_mod.stages_code())
    assert finished(run, cfg) is True


def test_committed_counts_only_the_chosen_rows(monkeypatch):
    """`results/run.sh step SWEEP SEED SUITE SHOTS ROW...` skips a step when the runs of those rows are
    committed, whatever the other rows: cpu-evolve's libero_spatial 2-shot seed 0 has its `seil` and
    `control` runs in results/, not the fine-tuned ones. Judged as by the code that made them (their
    summaries' stage codes): under other code every committed run is not done, the line after."""
    import flows.sweep as sweep_module
    from flows.sweep import committed

    repo = Path(__file__).resolve().parent.parent
    sweep = repo / "configs" / "sweeps" / "cpu-evolve.yaml"
    kw = {"results": repo / "results", "seeds": [0], "suites": ["libero_spatial"], "shots": [2]}
    run = repo / "results" / "runs" / "cpu-evolve-libero_spatial-2shot-seil-seed0"
    made_by = json.loads((run / "summary.json").read_text())["stage_codes"]
    now = sweep_module.stage_codes()
    monkeypatch.setattr(sweep_module, "stage_codes", lambda: {**now, **made_by})
    assert committed(sweep, rows=["seil", "control"], **kw)
    assert not committed(sweep, rows=["seil", "seil-finetune"], **kw)
    assert not committed(sweep, **kw)
    monkeypatch.setattr(sweep_module, "stage_codes", lambda: {**made_by, "evaluate": "other code"})
    assert not committed(sweep, rows=["seil", "control"], **kw)
