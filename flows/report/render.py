"""Writing the report (`report`): report.md (Table I, the ablation, the orderings, per round,
time per stage, missing runs), the CSVs with the same numbers, and the plots."""

from __future__ import annotations

import csv
import statistics
from collections.abc import Iterable
from pathlib import Path

from seil_core.artifacts import relative

from .orderings import orderings
from .plots import plot_name, write_plots
from .runs import Run, Sweep, load, shown_path
from .summary import LAST, METHODS, MODEL_TITLES, MODELS, VIEW_TITLES, VIEWS, stage_rows
from .tables import Stat, _pct, _unique, by_round, groups, settings, stage_stats, stat, table1, table1_row


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
    ]


def _round_label(k: int | str) -> str:
    return k if k == LAST else f"round {k}"


def table1_markdown(sweep: Sweep, cells: dict) -> list[str]:
    lines = [f"## Table I: success rate (%), baseline (round 0) and SEIL (last round), row `{table1_row(sweep)}`", ""]
    suites = sorted({k[0] for k in cells})
    shots = sorted({k[2] for k in cells})
    for model in MODELS:
        for view in _unique(k[3] for k in cells):
            lines += [f"### {VIEW_TITLES[view]}, {MODEL_TITLES[model]}", ""]
            lines += _md_table(
                ["suite", "method", *(f"{n} shot" for n in shots)],
                [
                    [suite, method, *(cells.get((suite, method, n, view, model), Stat()).cell() for n in shots)]
                    for suite in suites
                    for method in METHODS
                ],
            )
    return lines


def ablation_markdown(sweep: Sweep) -> list[str]:
    """One table per (suite, shots) with more than one row: the rows in the sweep's order, round by round."""
    lines = []
    for (suite, shots), rows in settings(sweep).items():
        if len(rows) < 2:
            continue
        cells = by_round([r for runs in rows.values() for r in runs])  # for the round columns and views
        rounds = _unique(k for k, _, _ in cells)
        for view in _unique(v for _, v, _ in cells):
            lines += [f"### {suite}, {shots}-shot: {VIEW_TITLES[view]}, base model", ""]
            lines += _md_table(
                ["row", *map(_round_label, rounds)],
                [[row, *(stat(runs, view, "base", k).cell() for k in rounds)] for row, runs in rows.items()],
            )
    return ["## Ablation: success rate (%) per round, rows in the sweep's order", "", *lines] if lines else []


def orderings_markdown(sweep: Sweep) -> list[str]:
    found = orderings(sweep)
    if not found:
        return []
    counts = {v: sum(o["verdict"] == v for o in found) for v in ("agrees", "tie", "disagrees")}
    lines = [
        "## Against the paper's orderings",
        "",
        "Official initial states, base model, last round (SEIL > baseline: against round 0), over "
        "the seeds both sides finished. Seeds: where the claimed-better side was higher / equal / "
        f"lower. {len(found)} checked: {counts['agrees']} agree, {counts['tie']} tie, "
        f"{counts['disagrees']} disagree.",
        "",
    ]
    return lines + _md_table(
        [
            "claim",
            "suite",
            "shots",
            "claimed better (%)",
            "claimed worse (%)",
            "seeds higher / equal / lower",
            "verdict",
        ],
        [
            [
                o["claim"],
                o["suite"],
                str(o["shots"]),
                o["better"].cell(),
                o["worse"].cell(),
                f"{o['higher']} / {o['equal']} / {o['lower']}",
                o["verdict"],
            ]
            for o in found
        ],
    )


def per_round_markdown(sweep: Sweep) -> list[str]:
    lines = ["## Per round: success rate (%)", ""]
    for (suite, shots, row), runs in groups(sweep).items():
        finished = [r for r in runs if r.summary is not None]
        if not finished:
            continue
        cells = by_round(runs)
        views = _unique(v for _, v, _ in cells)
        seeds = ", ".join(str(r.seed) for r in finished)
        lines += [f"### {suite}, {shots}-shot, row `{row}` (seed{'s' if len(finished) > 1 else ''} {seeds})", ""]
        lines += _md_table(
            ["round", *(f"SR {m} ({v})" if v != "official" else f"SR {m}" for v in views for m in ("base", "EMA"))],
            [
                [str(k), *(cells[k, v, m].cell() for v in views for m in MODELS)]
                for k in _unique(k for k, _, _ in cells)
                if k != LAST
            ],
        )
        lines += [f"![{suite} {shots}-shot {row}]({plot_name(suite, shots, row)})", ""]
    return lines


def stages_markdown(sweep: Sweep) -> list[str]:
    finished = sweep.finished
    lines = ["## Time per stage (seconds, over the runs that computed the stage)", ""]
    lines += _md_table(
        ["round", "stage", "computed", "mean s", "cached", "reused"],
        [
            [
                str(c["round"]),
                c["stage"],
                str(len(c["seconds"])),
                f"{statistics.fmean(c['seconds']):.1f}" if c["seconds"] else "-",
                str(c["cached"]),
                str(c["reused"]),
            ]
            for c in stage_stats(sweep)
        ],
    )
    if finished:
        wall = sum(r.summary["wall_seconds"] for r in finished)
        # A run whose stages were all cached or copied spends its few seconds in Prefect by definition.
        computing = [
            r
            for r in finished
            if any(not row["cached"] and not row.get("reused_from") for row in stage_rows(r.summary))
        ]
        shares = [r.summary["prefect_share"] for r in computing]
        lines += [
            f"{len(finished)} finished runs: total wall time {wall:.0f} s ({wall / 3600:.1f} h)"
            + (
                f"; Prefect's share of the wall time of the {len(computing)} that computed stages: mean "
                f"{100 * statistics.fmean(shares):.1f}%, max {100 * max(shares):.1f}%."
                if shares
                else "."
            ),
            "",
        ]
    return lines


def missing_markdown(sweep: Sweep) -> list[str]:
    lines = [f"## Missing runs ({len(sweep.missing)})", ""]
    if not sweep.missing:
        return lines + ["none", ""]
    return lines + _md_table(
        ["run", "suite", "shots", "row", "seed", "folder", "why"],
        [
            [
                r.name,
                r.suite,
                str(r.shots),
                r.row,
                str(r.seed),
                f"`{_folder_text(sweep, r)}`",
                _cell_text(r.why) or "no summary.json",
            ]
            for r in sweep.missing
        ],
    )


def _folder_text(sweep: Sweep, run: Run) -> str:
    """A run's folder relative to the folder reported (as sweep.json records it: ../../runs/RUN)."""
    return relative(run.folder, sweep.folder) if sweep.folder is not None else Path(run.folder).as_posix()


def _reused_text(run: Run, stage: dict) -> str:
    """Where a stage's output was copied from, relative to the run folder (summary.json's own form;
    an absolute path of an older summary relative to the run_dir it recorded)."""
    return shown_path(stage.get("reused_from"), run.folder, run.summary.get("run_dir"))


def _cell_text(text: str) -> str:
    """`text` (an error message, say) on one line of a markdown table cell."""
    return " ".join(text.split()).replace("|", "\\|")


def report_markdown(sweep: Sweep) -> str:
    cells = table1(sweep)
    lines = [
        f"# SEIL report: {sweep.name}",
        "",
        f"{len(sweep.runs)} runs listed, {len(sweep.finished)} finished, {len(sweep.missing)} missing. "
        "Cells: mean ± std (n seeds) in percent; std is the sample standard deviation (n - 1 in the "
        "denominator), left out for n = 1; `-`: no finished run. The CSV files hold the same numbers "
        "in percent to 2 decimals.",
        "",
    ]
    lines += table1_markdown(sweep, cells) + ablation_markdown(sweep) + orderings_markdown(sweep)
    lines += per_round_markdown(sweep)
    lines += stages_markdown(sweep) + missing_markdown(sweep)
    return "\n".join(lines)


def _write_csv(path: Path, header: list[str], rows: Iterable[list]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def write_csvs(sweep: Sweep, out: Path) -> None:
    """table1.csv and ablation.csv (every (suite, shots, row), not only multi-row settings) hold the
    cells; orderings.csv the paper's orderings checked; rounds.csv every run's success rates;
    stages.csv every stage of every run."""
    _write_csv(
        out / "table1.csv",
        ["suite", "method", "shots", "view", "model", "mean", "std", "n", "values"],
        [[*key, *s.csv()] for key, s in table1(sweep).items()],
    )
    _write_csv(
        out / "ablation.csv",
        ["suite", "shots", "row", "round", "view", "model", "mean", "std", "n"],
        [
            [*setting, *key, *s.csv()[:3]]
            for setting, runs in groups(sweep).items()
            for key, s in by_round(runs).items()
        ],
    )
    _write_csv(
        out / "rounds.csv",
        ["run", "suite", "shots", "row", "seed", "round", "view", "model", "sr"],
        [
            [r.name, r.suite, r.shots, r.row, r.seed, rec["round"], view, model, _pct(rec[VIEWS[view]][model])]
            for r in sweep.finished
            for rec in r.summary["rounds"]
            for view in VIEWS
            if rec.get(VIEWS[view])
            for model in MODELS
        ],
    )
    _write_csv(
        out / "orderings.csv",
        ["claim", "suite", "shots", "seeds", "better_mean", "worse_mean", "higher", "equal", "lower", "verdict"],
        [
            [
                o["claim"],
                o["suite"],
                o["shots"],
                " ".join(map(str, o["seeds"])),
                _pct(o["better"].mean),
                _pct(o["worse"].mean),
                o["higher"],
                o["equal"],
                o["lower"],
                o["verdict"],
            ]
            for o in orderings(sweep)
        ],
    )
    _write_csv(
        out / "stages.csv",
        ["run", "round", "stage", "seconds", "cached", "reused"],
        [
            [r.name, s["round"], s["stage"], f"{s['seconds']:.2f}", s["cached"], _reused_text(r, s)]
            for r in sweep.finished
            for s in stage_rows(r.summary)
        ],
    )


def report(folder: Path, out: Path | None = None) -> str:
    """Write report.md, the CSVs and the plots of a run or sweep folder to `out` (default: the folder
    itself) and return the markdown."""
    sweep = load(Path(folder))
    out = Path(out) if out is not None else Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    write_csvs(sweep, out)
    write_plots(sweep, out)
    md = report_markdown(sweep)
    (out / "report.md").write_text(md + "\n")
    return md
