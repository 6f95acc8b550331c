"""`seil report`: Table I, ablation, per-round and stage tables, CSVs and plots of a run or a sweep,
computed from synthetic summary.json files with known numbers."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flows.cli import app
from flows.report import Stat, Sweep, report, table1_row

PNG = b"\x89PNG\r\n\x1a\n"
ROUND_STAGES = ("train-policy", "evaluate-base", "evaluate-ema", "record-base", "record-ema", "select", "merge-pool")


def summary(name: str, shots: int, seed: int, rounds: list[tuple], share: float, r0: dict | None = None) -> dict:
    """A summary.json as flows/evolve.py writes it. `rounds`: (base, ema, perturbed base, perturbed
    ema) per round, perturbed None where not measured; `r0`: extra fields of round 0's train-policy
    (cached, reused_from); stage k of round r took 10 * (k + 1) + r + seed seconds."""
    out = []
    for k, (base, ema, pbase, pema) in enumerate(rounds):
        last = k == len(rounds) - 1
        names = ROUND_STAGES[:3] if last else ROUND_STAGES
        stages = {
            s: {
                "cached": False,
                "seconds": 10.0 * (i + 1) + k + seed,
                "started": 1000.0 + 100 * i,
                "info": {},
                "path": f"round-{k:03d}/{s}",
            }
            for i, s in enumerate(names)
        }
        if k == 0 and r0:
            stages["train-policy"].update(r0)
        perturbed = None if pbase is None else {"base": pbase, "ema": pema}
        out.append(
            {
                "round": k,
                "success_rate": {"base": base, "ema": ema},
                "success_rate_perturbed": perturbed,
                "per_task": {"base": {"task-a": base}, "ema": {"task-a": ema}},
                "per_task_perturbed": None
                if perturbed is None
                else {"base": {"task-a": pbase}, "ema": {"task-a": pema}},
                "stopped": last,
                "stages": stages,
            }
        )
    return {
        "name": name,
        "run_dir": f"artifacts/runs/{name}",
        "config": {
            "suite": "libero_object",
            "tasks": None,
            "shots": shots,
            "rounds": len(rounds) - 1,
            "maug": True,
            "eaug": 0.03,
            "use_selector": True,
            "scheme": "ascending",
            "seed": seed,
        },
        "wall_seconds": 600.0 + 100 * seed,
        "started": 1000.0,
        "prefect_share": share,
        "run_stages": {"expert-demos": {"cached": False, "seconds": 5.0, "started": 990.0, "info": {}}},
        "rounds": out,
    }


# (row, shots, seed) -> rounds, Prefect share, round 0's train-policy extras; None: the run failed.
RUNS = {
    ("seil", 1, 0): ([(0.4, 0.3, 0.2, 0.1), (0.8, 0.7, 0.6, 0.5)], 0.10, None),
    ("seil", 1, 1): ([(0.6, 0.5, 0.3, 0.2), (0.9, 0.9, 0.7, 0.8)], 0.20, None),
    ("baseline", 1, 0): ([(0.4, 0.3, None, None)], 0.30, {"cached": True, "reused_from": "abl-seil-1shot-seed0"}),
    ("baseline", 1, 1): ([(0.6, 0.5, None, None)], 0.40, {"cached": True, "reused_from": "abl-seil-1shot-seed1"}),
    ("seil", 2, 0): ([(0.5, 0.45, None, None), (0.75, 0.7, None, None)], 0.25, {"cached": True}),
    ("seil", 2, 1): None,
}


def run_name(row: str, shots: int, seed: int) -> str:
    return f"abl-{row}-{shots}shot-seed{seed}"


@pytest.fixture
def sweep_dir(tmp_path: Path) -> Path:
    """ROOT/sweeps/abl with its runs under ROOT/runs, rows listed seil first (not alphabetical)."""
    entries = []
    for (row, shots, seed), spec in RUNS.items():
        name = run_name(row, shots, seed)
        run_dir = tmp_path / "runs" / name
        entries.append(
            {
                "run": name,
                "run_dir": str(run_dir),
                "suite": "libero_object",
                "shots": shots,
                "row": row,
                "seed": seed,
                "status": "finished" if spec else "failed: RuntimeError: boom",
            }
        )
        if spec:
            run_dir.mkdir(parents=True)
            rounds, share, r0 = spec
            (run_dir / "summary.json").write_text(json.dumps(summary(name, shots, seed, rounds, share, r0)))
    folder = tmp_path / "sweeps" / "abl"
    folder.mkdir(parents=True)
    (folder / "sweep.json").write_text(json.dumps({"name": "abl", "rows": ["seil", "baseline"], "runs": entries}))
    return folder


def rows_of(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def section(md: str, title: str) -> str:
    """The markdown from the heading that starts with `title` to the next heading."""
    start = md.index(title)
    end = md.find("\n#", start)
    return md[start:] if end < 0 else md[start:end]


def table_row(md: str, first: str, second: str | None = None) -> list[str]:
    """The cells of the table line whose first (and second) cell is given."""
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == first and (second is None or cells[1] == second):
            return cells
    raise AssertionError(f"no table row {first!r} {second!r} in\n{md}")


def test_stat_cells():
    assert Stat((0.4, 0.6)).cell() == "50.0 ± 14.1 (2)"  # sample std: sqrt(0.02) = 14.14 %
    assert Stat((0.35,)).cell() == "35.0 (1)"
    assert Stat().cell() == "-"
    assert Stat((0.4, 0.6)).csv() == ["50.00", "14.14", "2", "40.00 60.00"]


def test_table1_row_prefers_seil_else_first():
    assert table1_row(Sweep("s", ["baseline", "seil"], [])) == "seil"
    assert table1_row(Sweep("s", ["evolve", "baseline"], [])) == "evolve"


def test_sweep_report_tables(sweep_dir: Path, tmp_path: Path):
    md = report(sweep_dir, tmp_path / "out")
    assert md.startswith("# SEIL report: abl\n")
    assert "6 runs listed, 5 finished, 1 missing" in md

    official = section(md, "### Official initial states, base model")
    assert table_row(official, "libero_object", "baseline") == [
        "libero_object",
        "baseline",
        "50.0 ± 14.1 (2)",
        "50.0 (1)",
    ]
    assert table_row(official, "libero_object", "SEIL") == ["libero_object", "SEIL", "85.0 ± 7.1 (2)", "75.0 (1)"]
    assert "| suite | method | 1 shot | 2 shot |" in official
    perturbed = section(md, "### Official initial states + small E_aug offsets (perturbed), base model")
    assert table_row(perturbed, "libero_object", "baseline")[2:] == ["25.0 ± 7.1 (2)", "-"]
    assert table_row(perturbed, "libero_object", "SEIL")[2:] == ["65.0 ± 7.1 (2)", "-"]
    ema = section(md, "### Official initial states, EMA model")
    assert table_row(ema, "libero_object", "SEIL")[2:] == ["80.0 ± 14.1 (2)", "70.0 (1)"]
    # the baseline row (no perturbed view, one round) does not feed Table I
    assert md.index("### Official initial states, base model") < md.index("### Official initial states + small")

    ablation = section(md, "### libero_object, 1-shot: Official initial states, base model")
    assert "| row | round 0 | round 1 | last |" in ablation
    assert table_row(ablation, "seil") == ["seil", "50.0 ± 14.1 (2)", "85.0 ± 7.1 (2)", "85.0 ± 7.1 (2)"]
    assert table_row(ablation, "baseline") == ["baseline", "50.0 ± 14.1 (2)", "-", "50.0 ± 14.1 (2)"]
    assert ablation.index("| seil |") < ablation.index("| baseline |")  # the sweep's order, not sorted
    assert "### libero_object, 1-shot: Official initial states + small E_aug offsets (perturbed), base model" in md
    assert "### libero_object, 2-shot:" not in md  # one row only: no ablation table

    per_round = section(md, "### libero_object, 1-shot, row `seil` (seeds 0, 1)")
    assert "| round | SR base | SR EMA | SR base (perturbed) | SR EMA (perturbed) |" in per_round
    assert table_row(per_round, "1") == ["1", "85.0 ± 7.1 (2)", "80.0 ± 14.1 (2)", "65.0 ± 7.1 (2)", "65.0 ± 21.2 (2)"]
    assert "![libero_object 1-shot seil](sr-libero_object-1shot-seil.png)" in per_round
    two_shot = section(md, "### libero_object, 2-shot, row `seil` (seed 0)")
    assert "| round | SR base | SR EMA |\n" in two_shot

    stages = section(md, "## Time per stage")
    # round 0 train-policy: seil 1-shot seeds 0 and 1 computed (10 and 11 s); 2-shot cached; baselines reused
    assert table_row(stages, "0", "train-policy") == ["0", "train-policy", "2", "10.5", "1", "2"]
    assert table_row(stages, "-", "expert-demos") == ["-", "expert-demos", "5", "5.0", "0", "0"]
    assert table_row(stages, "1", "evaluate-ema") == ["1", "evaluate-ema", "3", "31.3", "0", "0"]
    assert stages.index("| - | expert-demos") < stages.index("| 0 | train-policy") < stages.index("| 1 | train-policy")
    assert "5 finished runs: total wall time 3200 s (0.9 h)" in stages
    assert "mean 25.0%, max 40.0%" in stages

    missing = section(md, "## Missing runs (1)")
    assert table_row(missing, "abl-seil-2shot-seed1")[1:5] == ["libero_object", "2", "seil", "1"]
    assert "failed: RuntimeError: boom" in missing


def test_sweep_report_csvs_and_plots(sweep_dir: Path):
    report(sweep_dir)  # default --out: the sweep folder itself
    t1 = rows_of(sweep_dir / "table1.csv")
    cell = [r for r in t1 if (r["method"], r["shots"], r["view"], r["model"]) == ("SEIL", "1", "official", "base")]
    assert cell == [
        {
            "suite": "libero_object",
            "method": "SEIL",
            "shots": "1",
            "view": "official",
            "model": "base",
            "mean": "85.00",
            "std": "7.07",
            "n": "2",
            "values": "80.00 90.00",
        }
    ]
    assert {(r["view"], r["model"]) for r in t1} == {(v, m) for v in ("official", "perturbed") for m in ("base", "ema")}
    lonely = [
        r for r in t1 if (r["method"], r["shots"], r["view"], r["model"]) == ("baseline", "2", "official", "base")
    ]
    assert [(r["mean"], r["std"], r["n"]) for r in lonely] == [("50.00", "", "1")]

    ab = rows_of(sweep_dir / "ablation.csv")
    base_rows = [
        (r["row"], r["round"], r["mean"], r["n"])
        for r in ab
        if (r["shots"], r["view"], r["model"]) == ("1", "official", "base")
    ]
    assert base_rows == [
        ("seil", "0", "50.00", "2"),
        ("seil", "1", "85.00", "2"),
        ("seil", "last", "85.00", "2"),
        ("baseline", "0", "50.00", "2"),
        ("baseline", "last", "50.00", "2"),
    ]

    rounds = rows_of(sweep_dir / "rounds.csv")
    assert len(rounds) == 8 + 8 + 2 + 2 + 4  # runs x rounds x measured views x models
    assert {
        "run": "abl-seil-1shot-seed1",
        "suite": "libero_object",
        "shots": "1",
        "row": "seil",
        "seed": "1",
        "round": "1",
        "view": "perturbed",
        "model": "ema",
        "sr": "80.00",
    } in rounds
    assert not [r for r in rounds if r["run"] == "abl-seil-2shot-seed1"]

    stages = rows_of(sweep_dir / "stages.csv")
    assert len(stages) == 11 + 11 + 4 + 4 + 11  # expert-demos + 7 stages of round 0 + 3 of the last round
    assert {
        "run": "abl-baseline-1shot-seed0",
        "round": "0",
        "stage": "train-policy",
        "seconds": "10.00",
        "cached": "True",
        "reused": "abl-seil-1shot-seed0",
    } in stages
    assert {
        "run": "abl-seil-1shot-seed1",
        "round": "1",
        "stage": "evaluate-base",
        "seconds": "22.00",
        "cached": "False",
        "reused": "",
    } in stages

    plots = sorted(p.name for p in sweep_dir.glob("*.png"))
    assert plots == [
        "sr-libero_object-1shot-baseline.png",
        "sr-libero_object-1shot-seil.png",
        "sr-libero_object-2shot-seil.png",
    ]
    for name in plots:
        data = (sweep_dir / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 5000


def test_report_is_reproducible(sweep_dir: Path, tmp_path: Path):
    first, second = tmp_path / "a", tmp_path / "b"
    report(sweep_dir, first)
    report(sweep_dir, second)
    for name in ("report.md", "table1.csv", "ablation.csv", "rounds.csv", "stages.csv"):
        assert (first / name).read_bytes() == (second / name).read_bytes(), name


def test_summary_of_another_setting_is_missing(sweep_dir: Path, tmp_path: Path):
    """A run folder whose summary is of another seed does not lend its numbers to the table."""
    path = tmp_path / "runs" / run_name("seil", 2, 0) / "summary.json"
    stale = json.loads(path.read_text())
    stale["config"]["seed"] = 7
    path.write_text(json.dumps(stale))
    md = report(sweep_dir, tmp_path / "out")
    assert "4 finished, 2 missing" in md
    assert "its summary.json is of suite libero_object, 2 shots, seed 7" in md
    assert table_row(section(md, "### Official initial states, base model"), "libero_object", "SEIL")[3] == "-"


def test_run_folder_report_via_cli(sweep_dir: Path, tmp_path: Path):
    run_dir = tmp_path / "runs" / run_name("seil", 1, 1)
    result = CliRunner().invoke(app, ["report", str(run_dir), "--out", str(tmp_path / "one")])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("# SEIL report: abl-seil-1shot-seed1\n")
    assert "row `run`" in result.stdout
    official = section(result.stdout, "### Official initial states, base model")
    assert "| suite | method | 1 shot |" in official
    assert table_row(official, "libero_object", "baseline") == ["libero_object", "baseline", "60.0 (1)"]
    assert table_row(official, "libero_object", "SEIL") == ["libero_object", "SEIL", "90.0 (1)"]
    assert "## Missing runs (0)\n\nnone" in result.stdout
    assert (tmp_path / "one" / "sr-libero_object-1shot-run.png").read_bytes().startswith(PNG)
    assert (tmp_path / "one" / "report.md").read_text() == result.stdout


@pytest.mark.parametrize("make", ["absent", "empty", "bad-json", "stray-row"])
def test_cli_bad_folder(tmp_path: Path, make: str):
    folder = tmp_path / "x"
    if make != "absent":
        folder.mkdir()
    if make == "bad-json":
        (folder / "sweep.json").write_text("{not json")
    if make == "stray-row":
        entry = {
            "run": "r",
            "run_dir": str(tmp_path / "r"),
            "suite": "libero_object",
            "shots": 1,
            "row": "other",
            "seed": 0,
        }
        (folder / "sweep.json").write_text(json.dumps({"name": "x", "rows": ["seil"], "runs": [entry]}))
    result = CliRunner().invoke(app, ["report", str(folder)])
    assert result.exit_code == 2
    assert result.stderr.startswith(f"error: {folder}")
    expected = {
        "absent": "no such folder",
        "empty": "no sweep.json or summary.json in it",
        "bad-json": "not readable as JSON",
        "stray-row": "runs of rows ['other'] that are not in its rows",
    }[make]
    assert expected in result.stderr
    if make in ("absent", "empty"):
        assert "expected a sweep folder (ROOT/sweeps/NAME with sweep.json) or a finished run folder" in result.stderr


def test_orderings_of_table1_and_ablation_rows(sweep_dir: Path, tmp_path: Path):
    """The paper's orderings the sweep can check, paired by seed: Table I's SEIL > baseline per
    shots, and ablation rows by name (a row the sweep lacks checks nothing)."""
    md = report(sweep_dir, tmp_path / "out")
    found = section(md, "## Against the paper's orderings")
    assert "2 checked: 2 agree, 0 tie, 0 disagree." in found
    # 1 shot: seil 0.4 -> 0.8, 0.6 -> 0.9; 2 shots: seed 0 only (seed 1 failed)
    assert table_row(found, "SEIL > baseline (row `seil`)", "libero_object") == [
        "SEIL > baseline (row `seil`)",
        "libero_object",
        "1",
        "85.0 ± 7.1 (2)",
        "50.0 ± 14.1 (2)",
        "2 / 0 / 0",
        "agrees",
    ]
    assert table_row(found, "SEIL > baseline", "libero_object")[2:] == [
        "2",
        "75.0 (1)",
        "50.0 (1)",
        "1 / 0 / 0",
        "agrees",
    ]
    assert rows_of(tmp_path / "out" / "orderings.csv")[0] == {
        "claim": "SEIL > baseline (row `seil`)",
        "suite": "libero_object",
        "shots": "1",
        "seeds": "0 1",
        "better_mean": "85.00",
        "worse_mean": "50.00",
        "higher": "2",
        "equal": "0",
        "lower": "0",
        "verdict": "agrees",
    }

    # The schemes (round 0: 0.4 everywhere): ascending 0.5 / 0.7, descending 0.7 / 0.6, uniform
    # seed 1 only, 0.4: Table I's row (the first, uniform) ties, ascending loses to descending on
    # the mean though it wins seed 1, both beat uniform.
    entries = []
    for row, values in {"uniform": {1: 0.4}, "descending": {0: 0.7, 1: 0.6}, "ascending": {0: 0.5, 1: 0.7}}.items():
        for seed, sr in values.items():
            name = run_name(row, 1, seed)
            run_dir = tmp_path / "schemes" / "runs" / name
            run_dir.mkdir(parents=True)
            rounds = [(0.4, 0.4, None, None), (sr, sr, None, None)]
            (run_dir / "summary.json").write_text(json.dumps(summary(name, 1, seed, rounds, 0.1)))
            entries.append(
                {
                    "run": name,
                    "run_dir": str(run_dir),
                    "suite": "libero_object",
                    "shots": 1,
                    "row": row,
                    "seed": seed,
                    "status": "finished",
                }
            )
    folder = tmp_path / "schemes" / "sweeps" / "schemes"
    folder.mkdir(parents=True)
    (folder / "sweep.json").write_text(
        json.dumps({"name": "schemes", "rows": ["uniform", "descending", "ascending"], "runs": entries})
    )
    found = section(report(folder), "## Against the paper's orderings")
    assert "4 checked: 2 agree, 1 tie, 1 disagree." in found
    assert table_row(found, "SEIL > baseline (row `uniform`)")[3:] == ["40.0 (1)", "40.0 (1)", "0 / 1 / 0", "tie"]
    assert table_row(found, "ascending > descending")[3:] == [
        "60.0 ± 14.1 (2)",
        "65.0 ± 7.1 (2)",
        "1 / 0 / 1",
        "disagrees",
    ]
    assert table_row(found, "descending > uniform")[3:] == ["60.0 (1)", "40.0 (1)", "1 / 0 / 0", "agrees"]
    assert table_row(found, "ascending > uniform")[3:] == ["70.0 (1)", "40.0 (1)", "1 / 0 / 0", "agrees"]
    assert "+ selector" not in found  # no such rows


def test_control_row_is_paired_with_seil_by_seed(tmp_path: Path):
    """The control (round 0's pool retrained with the next seed) against SEIL on the last round,
    seed by seed: SEIL 0.8 / 0.5 vs control 0.6 / 0.5 is 1 higher, 1 equal."""
    entries = []
    for row, last in {"seil": {0: 0.8, 1: 0.5}, "control": {0: 0.6, 1: 0.5}}.items():
        for seed, sr in last.items():
            name = run_name(row, 2, seed)
            run_dir = tmp_path / "runs" / name
            run_dir.mkdir(parents=True)
            rounds = [(0.4, 0.4, None, None), (sr, sr, None, None)]
            (run_dir / "summary.json").write_text(json.dumps(summary(name, 2, seed, rounds, 0.1)))
            entries.append(
                {
                    "run": name,
                    "run_dir": str(run_dir),
                    "suite": "libero_object",
                    "shots": 2,
                    "row": row,
                    "seed": seed,
                    "status": "finished",
                }
            )
    folder = tmp_path / "sweeps" / "control"
    folder.mkdir(parents=True)
    (folder / "sweep.json").write_text(json.dumps({"name": "control", "rows": ["seil", "control"], "runs": entries}))
    found = section(report(folder), "## Against the paper's orderings")
    assert table_row(found, "SEIL > control (pool not grown)")[1:] == [
        "libero_object",
        "2",
        "65.0 ± 21.2 (2)",
        "55.0 ± 7.1 (2)",
        "1 / 1 / 0",
        "agrees",
    ]
    assert table_row(found, "SEIL > baseline (row `seil`)")[3:] == [
        "65.0 ± 21.2 (2)",
        "40.0 ± 0.0 (2)",
        "2 / 0 / 0",
        "agrees",
    ]
