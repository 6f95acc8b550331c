"""`seil report`: Table I, ablation, per-round and stage tables, CSVs and plots of a run or a sweep,
computed from synthetic summary.json files and per-episode evaluation records with known numbers:
every rate with its Wilson interval and episode count, every ordering paired by episode with its
interval and a three-way verdict."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flows.cli import app
from flows.report import Stat, Sweep, load, report, report_markdown, table1_row, write_csvs
from seil_core.stats import wilson

PNG = b"\x89PNG\r\n\x1a\n"
EPISODES = 20  # per round, view and model: 2 tasks x 10 episodes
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


def eval_view(rate: float, round_: int, view: str) -> dict:
    """A view of an eval-<model>.json (seil_core/evaluate.py): EPISODES episodes, episode i (task i
    // 10, episode i % 10, initial state i % 10) succeeds when (i - 3 * round) mod EPISODES is below
    rate * EPISODES, so rounds of one run overlap in part (their discordant pairs go both ways) and
    runs of one round are nested (a higher rate wins every discordant pair). Perturbed: E_aug seed
    and offsets a function of the episode alone, as every arm gets them."""
    k = round(rate * EPISODES)
    rows = []
    for i in range(EPISODES):
        perturbed = view == "perturbed"
        rows.append(
            {
                "task_index": i // 10,
                "episode": i % 10,
                "init_state_index": i % 10,
                "seed": 1000 + i if perturbed else None,
                "eaug_offsets": {"bowl_1": [0.001 * i, -0.002 * i]} if perturbed else {},
                "success": (i - 3 * round_) % EPISODES < k,
                "lost": False,
            }
        )
    return {"episodes_per_task": 10, "episodes": rows}


def write_evals(run_dir: Path, rounds: list[tuple]) -> None:
    """round-NNN/eval-<model>.json of every round of `rounds` (as `summary` takes them)."""
    for k, (base, ema, pbase, pema) in enumerate(rounds):
        folder = run_dir / f"round-{k:03d}"
        folder.mkdir(parents=True, exist_ok=True)
        for model, rate, prate in (("base", base, pbase), ("ema", ema, pema)):
            views = {"official": eval_view(rate, k, "official")}
            if prate is not None:
                views["perturbed"] = eval_view(prate, k, "perturbed")
            (folder / f"eval-{model}.json").write_text(json.dumps(views))


def write_sweep(root: Path, name: str, rows: list[str], runs: dict[tuple, tuple | None]) -> Path:
    """ROOT/sweeps/NAME with its runs under ROOT/runs: (row, shots, seed) -> (rounds, Prefect share,
    round 0's train-policy extras), or None for a failed run."""
    entries = []
    for (row, shots, seed), spec in runs.items():
        run = run_name(row, shots, seed)
        run_dir = root / "runs" / run
        entries.append(
            {
                "run": run,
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
            (run_dir / "summary.json").write_text(json.dumps(summary(run, shots, seed, rounds, share, r0)))
            write_evals(run_dir, rounds)
    folder = root / "sweeps" / name
    folder.mkdir(parents=True)
    (folder / "sweep.json").write_text(json.dumps({"name": name, "rows": rows, "runs": entries}))
    return folder


def last_rounds(values: dict[str, dict[int, float]]) -> dict[tuple, tuple]:
    """1-shot runs of two rounds: round 0 at 0.4, the last round at the given rate per row and seed."""
    return {
        (row, 1, seed): ([(0.4, 0.4, None, None), (sr, sr, None, None)], 0.1, None)
        for row, by_seed in values.items()
        for seed, sr in by_seed.items()
    }


@pytest.fixture
def sweep_dir(tmp_path: Path) -> Path:
    """ROOT/sweeps/abl with its runs under ROOT/runs, rows listed seil first (not alphabetical)."""
    return write_sweep(tmp_path, "abl", ["seil", "baseline"], RUNS)


def cell(k: int, n: int, seeds: str = "") -> str:
    """A rate cell as the report writes it, its interval computed here from k and n."""
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] (n={n}" + (f"; seeds {seeds})" if seeds else ")")


def markdown(folder: Path, csvs: Path | None = None) -> str:
    """report.md's text without the plots (the tests of the numbers need no PNGs), and the CSVs
    written to `csvs` where given."""
    sweep = load(folder)
    if csvs is not None:
        csvs.mkdir(parents=True, exist_ok=True)
        write_csvs(sweep, csvs)
    return report_markdown(sweep)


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
    # 8/20 and 12/20: 20 of 40 pooled, Wilson [35.2, 64.8]
    assert Stat((0.4, 0.6), ((8, 20), (12, 20))).cell() == "50.0 [35.2, 64.8] (n=40; seeds 40.0 / 60.0)"
    assert Stat((0.35,), ((7, 20),)).cell() == "35.0 [18.1, 56.7] (n=20)"
    assert Stat((0.5,), ((9, 18),), lost=2).cell() == "50.0 [29.0, 71.0] (n=18, 2 lost)"
    # no per-episode records: the summaries' mean ± sample std (sqrt(0.02) = 14.14 %), saying so
    assert Stat((0.4, 0.6)).cell() == "50.0 ± 14.1 (2 seeds; no per-episode records)"
    assert Stat((0.35,)).cell() == "35.0 (1 seed; no per-episode records)"
    assert Stat().cell() == "-"
    row = Stat((0.4, 0.6), ((8, 20), (12, 20))).csv()
    assert row[:10] == ["50.00", "14.14", "2", "40.00 60.00", "20", "40", "0", "50.00", "35.20", "64.80"]
    seeds_lo, seeds_hi = map(float, row[10:])  # the bootstrap over seeds, then episodes: wider than Wilson
    assert seeds_lo < 35.2 and seeds_hi > 64.8
    assert Stat((0.35,), ((7, 20),)).csv()[10:] == ["", ""]  # one seed: the Wilson interval only
    assert Stat((0.4, 0.6)).csv() == ["50.00", "14.14", "2", "40.00 60.00", *[""] * 8]


def test_table1_row_prefers_seil_else_first():
    assert table1_row(Sweep("s", ["baseline", "seil"], [])) == "seil"
    assert table1_row(Sweep("s", ["evolve", "baseline"], [])) == "evolve"


def test_sweep_report_tables(sweep_dir: Path, tmp_path: Path):
    md = report(sweep_dir, tmp_path / "out")
    assert md.startswith("# SEIL report: abl\n")
    assert "6 runs listed, 5 finished, 1 missing" in md
    assert "its 95% Wilson interval [lo, hi] and the episode count n" in md

    official = section(md, "### Official initial states, base model")
    # round 0 at 0.4 and 0.6 (seeds 0, 1), 0.5 at 2 shots (seed 0; seed 1 failed); 20 episodes each
    assert table_row(official, "libero_object", "baseline") == [
        "libero_object",
        "baseline",
        "50.0 [35.2, 64.8] (n=40; seeds 40.0 / 60.0)",
        "50.0 [29.9, 70.1] (n=20)",
    ]
    assert table_row(official, "libero_object", "SEIL")[2:] == [cell(34, 40, "80.0 / 90.0"), cell(15, 20)]
    assert "| suite | method | 1 shot | 2 shot |" in official
    perturbed = section(md, "### Official initial states + small E_aug offsets (perturbed), base model")
    assert table_row(perturbed, "libero_object", "baseline")[2:] == [cell(10, 40, "20.0 / 30.0"), "-"]
    assert table_row(perturbed, "libero_object", "SEIL")[2:] == [cell(26, 40, "60.0 / 70.0"), "-"]
    ema = section(md, "### Official initial states, EMA model")
    assert table_row(ema, "libero_object", "SEIL")[2:] == [cell(32, 40, "70.0 / 90.0"), cell(14, 20)]
    # the baseline row (no perturbed view, one round) does not feed Table I
    assert md.index("### Official initial states, base model") < md.index("### Official initial states + small")

    ablation = section(md, "### libero_object, 1-shot: Official initial states, base model")
    assert "| row | round 0 | round 1 | last |" in ablation
    r0, r1 = cell(20, 40, "40.0 / 60.0"), cell(34, 40, "80.0 / 90.0")
    assert table_row(ablation, "seil") == ["seil", r0, r1, r1]
    assert table_row(ablation, "baseline") == ["baseline", r0, "-", r0]
    assert ablation.index("| seil |") < ablation.index("| baseline |")  # the sweep's order, not sorted
    assert "### libero_object, 1-shot: Official initial states + small E_aug offsets (perturbed), base model" in md
    assert "### libero_object, 2-shot:" not in md  # one row only: no ablation table

    per_round = section(md, "### libero_object, 1-shot, row `seil` (seeds 0, 1)")
    assert "| round | SR base | SR EMA | SR base (perturbed) | SR EMA (perturbed) |" in per_round
    assert table_row(per_round, "1") == [
        "1",
        r1,
        cell(32, 40, "70.0 / 90.0"),
        cell(26, 40, "60.0 / 70.0"),
        cell(26, 40, "50.0 / 80.0"),
    ]
    assert "![libero_object 1-shot seil](sr-libero_object-1shot-seil.png)" in per_round
    two_shot = section(md, "### libero_object, 2-shot, row `seil` (seed 0)")
    assert "| round | SR base | SR EMA |\n" in two_shot
    assert table_row(two_shot, "0")[1:] == [cell(10, 20), cell(9, 20)]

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
    assert len(cell) == 1
    seeds = float(cell[0].pop("seeds_lo")), float(cell[0].pop("seeds_hi"))
    assert cell[0] == {
        "suite": "libero_object",
        "method": "SEIL",
        "shots": "1",
        "view": "official",
        "model": "base",
        "mean": "85.00",
        "std": "7.07",
        "n": "2",
        "values": "80.00 90.00",
        "successes": "34",
        "episodes": "40",
        "lost": "0",
        "rate": "85.00",
        "lo": f"{100 * wilson(34, 40)[0]:.2f}",
        "hi": f"{100 * wilson(34, 40)[1]:.2f}",
    }
    assert seeds[0] < 80 < 90 < seeds[1] <= 100
    assert {(r["view"], r["model"]) for r in t1} == {(v, m) for v in ("official", "perturbed") for m in ("base", "ema")}
    lonely = [
        r for r in t1 if (r["method"], r["shots"], r["view"], r["model"]) == ("baseline", "2", "official", "base")
    ]
    assert [(r["mean"], r["std"], r["n"], r["successes"], r["episodes"], r["seeds_lo"]) for r in lonely] == [
        ("50.00", "", "1", "10", "20", "")
    ]

    ab = rows_of(sweep_dir / "ablation.csv")
    base_rows = [
        (r["row"], r["round"], r["mean"], r["n"], r["successes"], r["episodes"])
        for r in ab
        if (r["shots"], r["view"], r["model"]) == ("1", "official", "base")
    ]
    assert base_rows == [
        ("seil", "0", "50.00", "2", "20", "40"),
        ("seil", "1", "85.00", "2", "34", "40"),
        ("seil", "last", "85.00", "2", "34", "40"),
        ("baseline", "0", "50.00", "2", "20", "40"),
        ("baseline", "last", "50.00", "2", "20", "40"),
    ]

    rounds = rows_of(sweep_dir / "rounds.csv")
    assert len(rounds) == 8 + 8 + 2 + 2 + 4  # runs x rounds x measured views x models
    lo, hi = wilson(16, 20)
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
        "successes": "16",
        "episodes": "20",
        "lost": "0",
        "lo": f"{100 * lo:.2f}",
        "hi": f"{100 * hi:.2f}",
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
    for name in ("report.md", "table1.csv", "ablation.csv", "rounds.csv", "orderings.csv", "stages.csv"):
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
    assert table_row(official, "libero_object", "baseline") == ["libero_object", "baseline", cell(12, 20)]
    assert table_row(official, "libero_object", "SEIL") == ["libero_object", "SEIL", cell(18, 20)]
    # one run: its last round against its round 0, 20 pairs of one seed, with McNemar's p
    found = section(result.stdout, "## Against the paper's orderings")
    assert table_row(found, "SEIL > baseline", "libero_object")[3:7] == [
        "official",
        "90.0 / 60.0",
        "1: 90.0 / 60.0 (+30.0)",
        "20 (1)",
    ]
    assert "McNemar p" in table_row(found, "SEIL > baseline", "libero_object")[7]
    assert "## Missing runs (0)\n\nnone" in result.stdout
    assert (tmp_path / "one" / "sr-libero_object-1shot-run.png").read_bytes().startswith(PNG)
    assert (tmp_path / "one" / "report.md").read_text() == result.stdout


def test_report_help_describes_the_verdicts():
    result = CliRunner().invoke(app, ["report", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.stdout.split())
    assert "Wilson interval" in text and "agrees only when the interval lies above 0" in text
    assert "inconclusive otherwise" in text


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
    """The paper's orderings the sweep can check, paired by episode within each seed: Table I's SEIL
    > baseline per shots and view, with the mean difference, its interval, each seed's pair and the
    MDE; and the verdict rule on rows whose answer is known."""
    md = report(sweep_dir, tmp_path / "out")
    found = section(md, "## Against the paper's orderings")
    assert "3 checked: 1 agree, 2 inconclusive, 0 disagree." in found
    assert "agrees when the interval lies above 0, disagrees when it lies below 0, inconclusive" in found
    assert "| claim | suite | shots | view | claimed better / worse (%) |" in found
    # 1 shot: seil 0.4 -> 0.8, 0.6 -> 0.9 over 20 paired episodes per seed (rounds overlap in part)
    row = table_row(found, "SEIL > baseline (row `seil`)", "libero_object")
    assert row[2:8] == [
        "1",
        "official",
        "85.0 / 50.0",
        "0: 80.0 / 40.0 (+40.0); 1: 90.0 / 60.0 (+30.0)",
        "40 (2)",
        row[7],
    ]
    # two seeds, +40 and +30: the bootstrap over them stays above 0, but Student's t over the two seed
    # differences (t(0.975, 1) = 12.706, sd / sqrt(2) = 5 points) is wider and is the interval
    assert row[7] == "+35.0 [-28.5, +98.5]"
    # MDE at p_d 0.5 from 40 pairs: 2.80 * sqrt(0.5 / 40) = 31.3 points; observed p_d 0.6
    assert row[8] == "31.3 / 34.3 (p_d 0.60)"
    assert row[9:] == ["inconclusive", ""]
    perturbed = [line for line in found.splitlines() if "| 1 | perturbed |" in line]
    # perturbed: both seeds +40, so t has no width and the bootstrap's interval (above 0) stands
    assert len(perturbed) == 1 and "| +40.0 [+17.5, +62.5] |" in perturbed[0] and "| agrees |" in perturbed[0]
    # 2 shots: seed 0 only (seed 1 failed), 0.5 -> 0.75: 8 pairs for SEIL, 3 against: inconclusive
    two = table_row(found, "SEIL > baseline", "libero_object")
    assert two[2:7] == ["2", "official", "75.0 / 50.0", "0: 75.0 / 50.0 (+25.0)", "20 (1)"]
    assert two[7].startswith("+25.0 [-") and two[7].endswith("McNemar p 0.227")  # 2 * P(X <= 3 | 11)
    assert two[9] == "inconclusive"
    o = rows_of(tmp_path / "out" / "orderings.csv")[0]
    assert {k: o[k] for k in ("claim", "shots", "view", "seeds", "pairs", "better", "worse", "per_seed")} == {
        "claim": "SEIL > baseline (row `seil`)",
        "shots": "1",
        "view": "official",
        "seeds": "0 1",
        "pairs": "40",
        "better": "85.00",
        "worse": "50.00",
        "per_seed": "0:80.00/40.00/+40.00 1:90.00/60.00/+30.00",
    }
    assert (o["difference"], o["mcnemar_p"], o["discordance"], o["mde_ref"], o["verdict"]) == (
        "35.00",
        "",
        "0.6000",
        "31.32",
        "inconclusive",
    )
    assert (o["lo"], o["hi"]) == ("-28.53", "98.53")  # the t interval of the markdown's row

    # The schemes, whose last rounds are nested (a higher rate wins every discordant pair): uniform
    # seed 1 only at 0.4 (Table I's row, the first: round 1 equal to round 0), descending 0.8 / 0.8,
    # ascending 0.1 / 0.1. The three verdicts.
    folder = write_sweep(
        tmp_path / "schemes",
        "schemes",
        ["uniform", "descending", "ascending"],
        last_rounds({"uniform": {1: 0.4}, "descending": {0: 0.8, 1: 0.8}, "ascending": {0: 0.1, 1: 0.1}}),
    )
    found = section(markdown(folder), "## Against the paper's orderings")
    assert "4 checked: 1 agree, 1 inconclusive, 2 disagree." in found
    equal = table_row(found, "SEIL > baseline (row `uniform`)")
    assert equal[4:8] == ["40.0 / 40.0", "1: 40.0 / 40.0 (+0.0)", "20 (1)", "+0.0 [-25.0, +25.0], McNemar p 1"]
    assert equal[9] == "inconclusive"
    loses = table_row(found, "ascending > descending")
    assert loses[4:7] == ["10.0 / 80.0", "0: 10.0 / 80.0 (-70.0); 1: 10.0 / 80.0 (-70.0)", "40 (2)"]
    assert loses[7].startswith("-70.0 [-") and loses[9] == "disagrees"
    wins = table_row(found, "descending > uniform")  # shared seeds only: seed 1
    assert wins[5:8] == ["1: 80.0 / 40.0 (+40.0)", "20 (1)", "+40.0 [+20.0, +60.0], McNemar p 0.00781"]
    assert wins[9] == "agrees"
    assert table_row(found, "ascending > uniform")[9] == "disagrees"
    assert "+ selector" not in found  # no such rows
    assert " tie" not in found


def test_control_row_is_paired_with_seil_by_seed(tmp_path: Path):
    """The control (round 0's pool retrained with the next seed) against SEIL on the last round,
    seed by seed: SEIL 0.8 / 0.5 vs control 0.6 / 0.5 is +20 and +0 points; a mean gain of 10 that
    the seed resampling cannot tell from 0 (a seed like seed 1 shows none)."""
    runs = {
        (row, 2, seed): spec
        for (row, _, seed), spec in last_rounds({"seil": {0: 0.8, 1: 0.5}, "control": {0: 0.6, 1: 0.5}}).items()
    }
    folder = write_sweep(tmp_path, "control", ["seil", "control"], runs)
    found = section(markdown(folder), "## Against the paper's orderings")
    control = table_row(found, "SEIL > control (pool not grown)")
    assert control[1:7] == [
        "libero_object",
        "2",
        "official",
        "65.0 / 55.0",
        "0: 80.0 / 60.0 (+20.0); 1: 50.0 / 50.0 (+0.0)",
        "40 (2)",
    ]
    # the bootstrap touches 0; Student's t over the two seeds (+20, +0: 12.706 * 10 points) reaches past
    # -100 and +100, and the interval stops there
    assert control[7] == "+10.0 [-100.0, +100.0]" and control[9] == "inconclusive"
    assert table_row(found, "SEIL > baseline (row `seil`)")[4:7] == [
        "65.0 / 40.0",
        "0: 80.0 / 40.0 (+40.0); 1: 50.0 / 40.0 (+10.0)",
        "40 (2)",
    ]


def test_seil_is_checked_against_the_control_at_round_1_where_both_went_past_it(tmp_path: Path):
    """Runs of three rounds: SEIL > control is checked on the last round and, as "at round 1", on
    round 1 of both rows (SEIL 0.7 / 0.6 against the control's 0.5 / 0.5 there, 0.5 against 0.5 at
    the last round); runs whose round 1 is their last get no round-1 claim (it would repeat the
    last round's)."""
    three = {
        (row, 1, seed): ([(0.4, 0.4, None, None), (r1, r1, None, None), (0.5, 0.5, None, None)], 0.1, None)
        for row, by_seed in {"seil": {0: 0.7, 1: 0.6}, "control": {0: 0.5, 1: 0.5}}.items()
        for seed, r1 in by_seed.items()
    }
    found = section(markdown(write_sweep(tmp_path / "a", "c", ["seil", "control"], three)), "## Against the paper's")
    r1 = table_row(found, "SEIL > control at round 1")
    assert r1[1:7] == [
        "libero_object",
        "1",
        "official",
        "65.0 / 50.0",
        "0: 70.0 / 50.0 (+20.0); 1: 60.0 / 50.0 (+10.0)",
        "40 (2)",
    ]
    assert table_row(found, "SEIL > control (pool not grown)")[4:6] == [
        "50.0 / 50.0",
        "0: 50.0 / 50.0 (+0.0); 1: 50.0 / 50.0 (+0.0)",
    ]
    two = last_rounds({"seil": {0: 0.7}, "control": {0: 0.5}})
    found = section(markdown(write_sweep(tmp_path / "b", "c", ["seil", "control"], two)), "## Against the paper's")
    assert "SEIL > control (pool not grown)" in found and "at round 1" not in found


def test_control_rows_are_checked_against_their_own_round_0(tmp_path: Path):
    """`control` and `control-finetune` (and `seil-finetune`) against the round 0 of the same runs:
    what a new training seed, more steps, or fine-tuned SEIL does to the baseline. Round 0 at 40
    (last_rounds), the control's last round 0.3 / 0.4 (-10, +0), the fine-tuned control's 0.8 / 0.8
    (+40, +40: two seeds that agree, so Student's t over them adds no width and the bootstrap's
    interval, above 0, stands); rows without such runs get no claim."""
    runs = last_rounds({"seil": {0: 0.5}, "control": {0: 0.3, 1: 0.4}, "control-finetune": {0: 0.8, 1: 0.8}})
    folder = write_sweep(tmp_path, "control", ["seil", "control", "control-finetune"], runs)
    found = section(markdown(folder), "## Against the paper's orderings")
    fell = table_row(found, "control > baseline (new training seeds, same pool)")
    assert fell[4:7] == ["35.0 / 40.0", "0: 30.0 / 40.0 (-10.0); 1: 40.0 / 40.0 (+0.0)", "40 (2)"]
    rose = table_row(found, "control fine-tuned > baseline (more steps, same pool)")
    assert rose[4:7] == ["80.0 / 40.0", "0: 80.0 / 40.0 (+40.0); 1: 80.0 / 40.0 (+40.0)", "40 (2)"]
    assert rose[9] == "agrees"
    assert "SEIL fine-tuned > baseline" not in found  # no seil-finetune row


def test_runs_without_episode_records_say_so(sweep_dir: Path, tmp_path: Path):
    """A run folder with its summary but no eval-<model>.json: its cells fall back to the summaries'
    rates, saying so, and an ordering on it is not checked, naming the seed and why."""
    for path in (tmp_path / "runs" / run_name("seil", 2, 0)).glob("round-*/eval-*.json"):
        path.unlink()
    md = markdown(sweep_dir, tmp_path / "out")
    official = section(md, "### Official initial states, base model")
    assert table_row(official, "libero_object", "SEIL")[3] == "75.0 (1 seed; no per-episode records)"
    assert table_row(official, "libero_object", "SEIL")[2] == cell(34, 40, "80.0 / 90.0")
    found = section(md, "## Against the paper's orderings")
    assert "3 checked: 1 agree, 1 inconclusive, 0 disagree, 1 not checked." in found
    row = table_row(found, "SEIL > baseline", "libero_object")
    assert row[4:10] == ["-", "-", "-", "-", "-", "not checked"]
    assert row[10] == (
        "seed 0: better side round 1: no per-episode records (no eval-base.json in the run folder); "
        "worse side round 0: no per-episode records (no eval-base.json in the run folder)"
    )
    o = [r for r in rows_of(tmp_path / "out" / "orderings.csv") if r["shots"] == "2"]
    assert [(r["verdict"], r["pairs"], r["difference"]) for r in o] == [("not checked", "", "")]
    t1 = [
        r
        for r in rows_of(tmp_path / "out" / "table1.csv")
        if (r["method"], r["shots"], r["view"], r["model"]) == ("SEIL", "2", "official", "base")
    ]
    assert [(r["mean"], r["successes"], r["lo"]) for r in t1] == [("75.00", "", "")]


def test_episodes_of_other_offsets_are_not_paired(sweep_dir: Path, tmp_path: Path):
    """Round 1 of seed 1 evaluated its perturbed view from other E_aug offsets than round 0 did: the
    seed is left out of that comparison (named in the note), the official view keeps it."""
    path = tmp_path / "runs" / run_name("seil", 1, 1) / "round-001" / "eval-base.json"
    rec = json.loads(path.read_text())
    rec["perturbed"]["episodes"][3]["eaug_offsets"] = {"bowl_1": [0.02, 0.0]}
    path.write_text(json.dumps(rec))
    found = section(markdown(sweep_dir, tmp_path / "out"), "## Against the paper's orderings")
    row = [line for line in found.splitlines() if "| 1 | perturbed |" in line][0].strip("|").split(" | ")
    assert row[5:7] == ["0: 60.0 / 20.0 (+40.0)", "20 (1)"]
    assert row[10].startswith(
        "seed 1 not paired: episode (seed 1003, task 0, initial state 3, episode 3, 1 offsets) of the first arm "
        "is not the same episode in the second: offsets of bowl_1 [0.02, 0.0] against [0.003, -0.006]"
    )
    assert table_row(found, "SEIL > baseline (row `seil`)", "libero_object")[6] == "40 (2)"  # official


def test_lost_episodes_are_left_out_and_counted(sweep_dir: Path, tmp_path: Path):
    path = tmp_path / "runs" / run_name("seil", 1, 0) / "round-001" / "eval-base.json"
    rec = json.loads(path.read_text())
    lost = rec["official"]["episodes"][5]
    assert lost["success"]  # round 1 at 0.8: episodes 3..18 succeed
    lost.update(success=False, lost=True, eaug_offsets={})
    path.write_text(json.dumps(rec))
    md = markdown(sweep_dir, tmp_path / "out")
    seil = table_row(section(md, "### Official initial states, base model"), "libero_object", "SEIL")
    assert seil[2] == "84.6 [70.3, 92.8] (n=39, 1 lost; seeds 78.9 / 90.0)"
    assert seil[2].startswith(f"{100 * 33 / 39:.1f} [{100 * wilson(33, 39)[0]:.1f}, ")
    found = section(md, "## Against the paper's orderings")
    assert table_row(found, "SEIL > baseline (row `seil`)", "libero_object")[6] == "39 (2)"


def test_episode_records_from_the_stage_path_or_the_summary(sweep_dir: Path, tmp_path: Path):
    """The records are read where the evaluate stage recorded them (a summary's stage path), or from
    the summary's round record itself, to the same report."""
    expected = markdown(sweep_dir)
    run_dir = tmp_path / "runs" / run_name("seil", 1, 0)
    path = run_dir / "summary.json"
    summary = json.loads(path.read_text())
    (run_dir / "round-001" / "eval-base.json").rename(run_dir / "round-001" / "evaluated.json")
    summary["rounds"][1]["stages"]["evaluate-base"]["path"] = "round-001/evaluated.json"
    ema = run_dir / "round-001" / "eval-ema.json"
    summary["rounds"][1]["episodes"] = {"ema": {v: r["episodes"] for v, r in json.loads(ema.read_text()).items()}}
    ema.unlink()
    path.write_text(json.dumps(summary))
    assert markdown(sweep_dir) == expected


def test_per_round_table_shows_the_harvest_where_runs_recorded_it(tmp_path: Path):
    """Runs that recorded their training and harvest (issue 19) get its columns in the per-round
    table, pooled over seeds; older summaries keep the table as it was (test_sweep_report_tables)."""
    folder = write_sweep(
        tmp_path,
        "h",
        ["seil"],
        {("seil", 1, s): ([(0.4, 0.4, None, None), (0.6, 0.5, None, None)], 0.1, None) for s in (0, 1)},
    )
    for seed, (dist, one, pairs, acc) in enumerate([(0.01, 3, 20, 8), (0.03, 1, 20, 6)]):
        path = tmp_path / "runs" / run_name("seil", 1, seed) / "summary.json"
        s = json.loads(path.read_text())
        for r in s["rounds"]:
            r["training"] = {"steps": 3000, "pool_episodes": 10, "finetuned": False, "ema_action_distance": dist}
        s["rounds"][0]["harvest"] = {
            "selected": 8,
            "pool": 18 + seed,
            "sets": {"base-default": {"episodes": 20, "successes": 9}, "ema-eaug": {"episodes": 20, "successes": 7}},
            "categories": {"P5": 7 - seed},
            "disagreement": {"scenes": "default/eaug", "pairs": pairs, "exactly_one": one, "fraction": one / pairs},
            "selector_accuracy": {"correct": acc, "episodes": 10, "accuracy": acc / 10},
        }
        s["run_stages"]["train-selector"] = {
            "cached": False,
            "seconds": 1.0,
            "started": 995.0,
            "info": {"train_accuracy": 1.0, "val_accuracy": 0.5 + 0.25 * seed, "val_episodes": 4},
        }
        path.write_text(json.dumps(s))
    md = section(markdown(folder), "### libero_object, 1-shot, row `seil`")
    assert "Selector accuracy on held-out expert demos (Table V): 62.5 (5/8)." in md
    header = md.splitlines()[2]
    assert "EMA-base action dist." in header and "M_aug exactly one (%)" in header
    r0, r1 = table_row(md, "0"), table_row(md, "1")
    assert r0[-6:] == ["3000", "0.0200", "10.0 (4/40, default/eaug)", "P5 13", "70.0 (14/20)", "18/19"]
    assert r1[-6:] == ["3000", "0.0200", "-", "-", "-", "-"]  # the last round harvests nothing
    assert "P1 base only" in md


def test_baseline_only_sweep_reports_no_seil_method(tmp_path: Path):
    """A sweep whose rows stop at round 0 (the held-out protocol's baseline cells): Table I lists the
    baseline alone, under a heading that says there is no SEIL round, and the ablation table has no
    "last" column repeating round 0; the orderings still compare the rows."""
    runs = {
        (row, 1, seed): ([(rate, rate, None, None)], 0.1, None)
        for row, rate in (("baseline", 0.7), ("baseline-official", 0.5))
        for seed in (0, 1)
    }
    md = markdown(write_sweep(tmp_path, "base", ["baseline", "baseline-official"], runs))
    table = md[md.index("## Table I") : md.index("## Ablation")]
    assert table.startswith("## Table I: success rate (%), baseline (round 0; no SEIL round), row `baseline`")
    assert "| libero_object | baseline | " + cell(28, 40, "70.0 / 70.0") + " |" in table
    assert "SEIL" not in table.split("\n", 1)[1]
    ablation = section(md, "### libero_object, 1-shot: Official initial states, base model")
    assert "| row | round 0 |\n" in ablation and "last" not in ablation
    claim = table_row(
        section(md, "## Against the paper's orderings"), "demos from evaluation states > from fresh placements"
    )
    assert claim[4] == "50.0 / 70.0" and claim[-2] == "disagrees", claim
