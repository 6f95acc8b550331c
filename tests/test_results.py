"""The committed results are what `seil report` makes of the committed records: every report.md
and CSV under results/ is re-made byte for byte, and every table line of the README's results
section is a line of a committed report."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from flows.report import report

REPO = Path(__file__).resolve().parents[1]
SWEEPS = sorted(p.parent for p in (REPO / "results").rglob("sweep.json"))


@pytest.mark.parametrize("folder", SWEEPS, ids=[str(p.relative_to(REPO)) for p in SWEEPS])
def test_committed_report_is_remade_from_the_records(folder: Path, tmp_path: Path):
    report(folder, tmp_path)
    made = sorted(p.name for p in tmp_path.glob("*") if p.suffix in (".md", ".csv"))
    assert made and made == sorted(p.name for p in folder.glob("*") if p.suffix in (".md", ".csv")), made
    for name in made:
        assert (tmp_path / name).read_text() == (folder / name).read_text(), (
            f"{folder / name} is not what `seil report {folder.relative_to(REPO)}` makes of the committed records"
        )


def _table_rows(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("|") and not line.startswith("|---")]


# the globs the READMEs quote, in the folders that hold them (the old protocol's records are archived)
INTERVAL_RUNS = (  # (runs, folder, extra arguments)
    ("cpu-table1-*-seil-seed*", "results/archive/old-protocol/runs"),
    ("cpu-control-*-control-seed*", "results/archive/old-protocol/runs"),
    # round 2 against round 1 of cpu-evolve's libero_object rows (results/README.md, issue 19)
    ("cpu-evolve-libero_object-1shot-*-seed*", "results/runs", "--rounds", "1,2"),
    ("cpu-evolve-libero_object-1shot-*-seed*", "results/runs", "--rounds", "1,2", "--view", "perturbed"),
)


# the folders whose cpu-baseline runs results/replay.py splits (the records from before the arm-noise
# fix of the fresh placements are archived; results/runs holds those re-made since)
REPLAY_RUNS = ("results/runs", "results/archive/nominal-arm/runs")


def _reported() -> set[str]:
    """Every line of a committed report, of a diagnosis script's committed table, and of
    results/intervals.py's and results/replay.py's tables of the committed records."""
    import subprocess
    import sys

    lines = {line for folder in SWEEPS for line in (folder / "report.md").read_text().splitlines()}
    # the diagnosis scripts' committed tables (results/diagnose_*.py write results/diagnose/<name>/table.md,
    # diagnose_pool.py one per cell: results/diagnose/pool/<cell>/table.md)
    lines |= {
        line for table in (REPO / "results" / "diagnose").rglob("table.md") for line in table.read_text().splitlines()
    }
    for runs, folder, *extra in INTERVAL_RUNS:
        cmd = [sys.executable, str(REPO / "results" / "intervals.py"), "--runs", runs, "--dir", str(REPO / folder)]
        cmd += extra
        lines |= set(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines())
    for runs in REPLAY_RUNS:
        cmd = [sys.executable, str(REPO / "results" / "replay.py"), "--dir", str(REPO / runs)]
        lines |= set(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines())
    return lines


def test_readme_results_tables_come_from_committed_reports():
    readme = (REPO / "README.md").read_text()
    section = readme[readme.index("## Results at CPU scale") :]
    section = section[: section.index("\n## ", 1)]
    rows = _table_rows(section)
    assert len(rows) >= 4, "no result table in the README's results section"
    stray = [line for line in rows if line not in _reported()]
    assert not stray, f"README table lines found in no committed report.md: {stray}"


@pytest.mark.slow
def test_results_readme_tables_come_from_committed_reports():
    """results/README.md: every table line that reports a success rate is a line of a committed
    report (its other tables, such as the scale against the paper, quote no result)."""
    rows = [
        line
        for line in _table_rows((REPO / "results" / "README.md").read_text())
        if re.search(r" \(\d+\) \|", line) or " ep.) " in line or "(n=" in line  # "200 (2) |": pairs (seeds)
    ]
    assert len(rows) >= 4, "no result tables in results/README.md"
    stray = [line for line in rows if line not in _reported()]
    assert not stray, f"results/README.md table lines found in no committed report.md: {stray}"


def _pool_cells() -> list[Path]:
    return sorted(
        p for p in (REPO / "results" / "diagnose" / "pool").glob("*-*shot-round*") if (p / "table.md").exists()
    )


@pytest.mark.parametrize("cell", _pool_cells(), ids=lambda p: p.name)
def test_diagnose_pool_tables_are_remade_from_the_committed_records(cell: Path):
    """results/diagnose_pool.py --check re-makes each committed cell's table from its committed
    evaluations, sizes.json and run configs alone (no store, no artifacts) and compares it byte for
    byte; a seed folder with a missing evaluation fails it."""
    import re
    import subprocess
    import sys

    suite, shots, rnd = re.fullmatch(r"(.+)-(\d+)shot-round(\d+)", cell.name).groups()
    seeds = sorted(int(p.name[4:]) for p in cell.glob("seed*"))
    draws = {len(list(p.glob("pool-draw*"))) for p in cell.glob("seed*")}
    assert seeds and len(draws) == 1, (cell, seeds, draws)
    cmd = [sys.executable, str(REPO / "results" / "diagnose_pool.py"), "--suite", suite, "--shots", shots]
    cmd += ["--round", rnd, "--seeds", ",".join(map(str, seeds)), "--draws", str(draws.pop()), "--check"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]


def test_no_results_script_shadows_an_installed_module():
    """The results/ scripts run with results/ first on sys.path (and import diagnose_common from it),
    so a script named like an installed module would be imported in its place by any library: a
    results/coverage.py once broke numba's `import coverage`, and with it every simulator import."""
    import importlib.util
    import subprocess
    import sys

    here = str(REPO / "results")
    saved = sys.path[:]
    try:
        sys.path[:] = [p for p in sys.path if p not in ("", ".", here) and Path(p).resolve() != REPO / "results"]
        shadowing = [
            p.name
            for p in sorted((REPO / "results").glob("*.py"))
            if p.stem in sys.builtin_module_names or importlib.util.find_spec(p.stem) is not None
        ]
    finally:
        sys.path[:] = saved
    assert not shadowing, f"results/ scripts named like installed modules (rename them): {shadowing}"
    # a library's optional import (numba tries `import coverage`, not installed here) is not found
    # above: import the stack the scripts use the way they run, results/ first on the path
    code = "import sys; sys.path.insert(0, sys.argv[1]); import numba, robosuite, torch, zarr, prefect, libero"
    done = subprocess.run([sys.executable, "-c", code, here], capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 0, (
        f"the simulator stack does not import with results/ first on sys.path:\n{done.stderr[-2000:]}"
    )
