"""Writing the report (`report`): report.md (Table I, the ablation, the orderings, per round, the
robustness view where runs measured it, time per stage, missing runs), the CSVs with the same
numbers, and the plots."""

from __future__ import annotations

import csv
import statistics
from collections.abc import Iterable
from pathlib import Path

from seil_core.artifacts import relative
from seil_core.stats import VERDICTS, wilson

from . import robustness
from .episodes import episodes
from .orderings import NOT_CHECKED, orderings
from .plots import plot_name, write_plots
from .runs import Run, Sweep, load, shown_path
from .summary import LAST, METHODS, MODEL_TITLES, MODELS, ROBUSTNESS, VIEW_TITLES, VIEWS, stage_rows
from .tables import (
    CSV_COLUMNS,
    HARVEST_COLUMNS,
    Stat,
    _pct,
    _unique,
    by_round,
    groups,
    harvest_cells,
    selector_holdout,
    settings,
    stage_stats,
    stat,
    table1,
    table1_row,
)

HARVEST_NOTE = (
    "Beside the rates, over the seeds: the policy's training steps; the mean distance between the EMA and base "
    "models' predicted actions on the pool (raw action units); the rollout start states both models rolled out "
    "where exactly one succeeded (the scenes compared, base/EMA); the round's recorded successes per Fig. 4 "
    "category (P1 base only, P2/P3 both by base/EMA, P4 EMA only, on default scenes; P5 EMA under E_aug), or per "
    "rollout set where the mix defines none; the selector's task accuracy on those successes, which it never "
    "trained on; the pool after merging (per seed)."
)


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
    methods = _unique(k[1] for k in cells) or list(METHODS)
    what = "baseline (round 0) and SEIL (last round)" if "SEIL" in methods else "baseline (round 0; no SEIL round)"
    lines = [f"## Table I: success rate (%), {what}, row `{table1_row(sweep)}`", ""]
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
                    for method in methods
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
        if rounds == [0, LAST]:  # round 0 only (a baseline sweep): its last round is round 0 again
            rounds = [0]
        for view in _unique(v for _, v, _ in cells):
            lines += [f"### {suite}, {shots}-shot: {VIEW_TITLES[view]}, base model", ""]
            lines += _md_table(
                ["row", *map(_round_label, rounds)],
                [[row, *(stat(runs, view, "base", k).cell() for k in rounds)] for row, runs in rows.items()],
            )
    return ["## Ablation: success rate (%) per round, rows in the sweep's order", "", *lines] if lines else []


ORDERINGS_TEXT = (
    'Base model, last round (SEIL > baseline: against round 0 of the same runs; a claim "at round k": '
    "round k of both rows, over the seeds whose runs went past it), over the seeds both "
    "sides finished; the official initial states, and the perturbed view where both sides measured it. "
    "Each claim is checked on per-episode outcomes paired by episode: the same (initial state, E_aug "
    "offsets) on both sides, lost episodes left out. Difference: the mean over seeds of each seed's "
    "claimed-better minus claimed-worse success rate over its paired episodes, in points, with its 95% "
    "interval by a hierarchical bootstrap (10000 resamples of the seeds, then of each drawn seed's pairs), "
    "widened over two or more seeds to Student's t interval of the seeds' differences where that is wider "
    "(a percentile bootstrap over 2-5 seeds covers less than 95%); "
    "with one seed, McNemar's exact p beside it. Per seed: the two sides' rates over the paired episodes "
    "and their difference. Verdict: agrees when the interval lies above 0, disagrees when it lies below 0, "
    "inconclusive when it contains or touches 0. MDE: the smallest difference (points) a two-sided 5% test "
    "detects with 80% power from this many pairs, (1.96 + 0.84) * sqrt(p_d / pairs), at the discordance "
    "p_d = 0.5 (the most two independent sides of equal rate discord) / at the observed share p_d of pairs "
    "whose outcomes differ (-: none differ); episode noise only: the spread between seeds adds to it."
)


def _pts(x: float) -> str:
    return f"{100 * x:+.1f}"


def _per_seed_text(o: dict) -> str:
    d = o["diff"]
    return "; ".join(
        f"{seed}: {100 * p.a_rate:.1f} / {100 * p.b_rate:.1f} ({_pts(p.diff)})" for seed, p in d.per_seed.items()
    )


def _sides(o: dict) -> tuple[float, float]:
    """The claimed-better and -worse sides' rates over the paired episodes, mean over seeds."""
    per = list(o["diff"].per_seed.values())
    return statistics.fmean(p.a_rate for p in per), statistics.fmean(p.b_rate for p in per)


def _difference_text(o: dict) -> str:
    d = o["diff"]
    text = f"{_pts(d.mean)} [{_pts(d.lo)}, {_pts(d.hi)}]"
    return text + (f", McNemar p {d.mcnemar_p:.3g}" if d.mcnemar_p is not None else "")


def orderings_markdown(sweep: Sweep) -> list[str]:
    found = orderings(sweep)
    if not found:
        return []
    counts = {v: sum(o["verdict"] == v for o in found) for v in (*VERDICTS, NOT_CHECKED)}
    lines = [
        "## Against the paper's orderings",
        "",
        ORDERINGS_TEXT,
        "",
        f"{len(found)} checked: {counts['agrees']} agree, {counts['inconclusive']} inconclusive, "
        f"{counts['disagrees']} disagree" + (f", {counts[NOT_CHECKED]} not checked." if counts[NOT_CHECKED] else "."),
        "",
    ]
    return lines + _md_table(ORDERING_HEADER, ordering_rows(found))


ORDERING_HEADER = [
    "claim",
    "suite",
    "shots",
    "view",
    "claimed better / worse (%)",
    "per seed: better / worse (difference)",
    "pairs (seeds)",
    "difference, points [95% interval]",
    "MDE, points: p_d 0.5 / observed",
    "verdict",
    "note",
]


def ordering_rows(found: list[dict]) -> list[list[str]]:
    """The orderings table's rows (ORDERING_HEADER) of checked claims (`orderings.check` entries
    with suite and shots); a robustness view shows as its variant's name."""
    rows = []
    for o in found:
        d = o["diff"]
        if d is None:
            cells = ["-"] * 5
        else:
            better, worse = _sides(o)
            cells = [
                f"{100 * better:.1f} / {100 * worse:.1f}",
                _per_seed_text(o),
                f"{d.n_pairs} ({d.n_seeds})",
                _difference_text(o),
                f"{100 * o['mde_ref']:.1f} / "
                + (
                    "- (p_d 0)"
                    if o["mde_observed"] is None
                    else f"{100 * o['mde_observed']:.1f} (p_d {d.discordance:.2f})"
                ),
            ]
        view = o["view"].removeprefix(ROBUSTNESS)
        rows.append([o["claim"], o["suite"], str(o["shots"]), view, *cells, o["verdict"], _cell_text(o["note"])])
    return rows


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
        harvest = harvest_cells(runs)  # columns only where runs recorded them: older reports stay as they were
        extra = list(HARVEST_COLUMNS) if harvest else []
        lines += _md_table(
            [
                "round",
                *(f"SR {m} ({v})" if v != "official" else f"SR {m}" for v in views for m in ("base", "EMA")),
                *extra,
            ],
            [
                [
                    str(k),
                    *(cells[k, v, m].cell() for v in views for m in MODELS),
                    *((harvest or {}).get(k, dict.fromkeys(extra, "-"))[c] for c in extra),
                ]
                for k in _unique(k for k, _, _ in cells)
                if k != LAST
            ],
        )
        if harvest:
            lines += [HARVEST_NOTE, ""]
        held = selector_holdout(runs)
        if held:
            lines += [f"Selector accuracy on held-out expert demos (Table V): {held}.", ""]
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


def stale_markdown(sweep: Sweep) -> list[str]:
    """The finished runs made by other stage code (sweep.json's status when they were collected):
    per run, the code of each stage it ran as its summary records it (`stage_codes`, first 8 hex
    digits), to compare with `flows.stages.stage_codes()` now."""
    if not sweep.stale:
        return []
    rows = []
    for r in sweep.stale:
        recorded = r.summary.get("stage_codes") or {}
        codes = ", ".join(f"{n} {c[:8]}" for n, c in sorted(recorded.items()))
        rows.append([r.name, f"`{_folder_text(sweep, r)}`", codes or f"all stages {r.summary.get('code', '?')}"])
    return [f"## Made by other stage code ({len(sweep.stale)})", ""] + _md_table(
        ["run", "folder", "code of each stage it ran"], rows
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
        "Cells: the success rate of the seeds' episodes pooled, in percent, its 95% Wilson interval "
        "[lo, hi] and the episode count n (lost episodes, a worker crash, left out and counted); over "
        "several seeds each seed's own rate after `seeds`, in seed order. The Wilson interval counts "
        "the episodes' binomial noise only: the spread between seeds shows in the seeds' rates, in "
        "the CSVs' seeds_lo / seeds_hi (a bootstrap over seeds, then episodes, widened to Student's t "
        "over the seeds' rates where that is wider) and in the orderings' "
        "intervals. A cell whose runs hold no per-episode records: mean ± std over seeds (sample "
        "standard deviation) as the summaries record them, saying so. `-`: no finished run. The CSV "
        "files hold the same numbers in percent to 2 decimals.",
        "",
    ]
    lines += table1_markdown(sweep, cells) + ablation_markdown(sweep) + orderings_markdown(sweep)
    lines += per_round_markdown(sweep) + robustness.robustness_markdown(sweep)
    if sweep.stale:
        lines[2:2] = [
            f"{len(sweep.stale)} of the finished runs were made by other stage code than the current one "
            '(listed in "Made by other stage code" at the end, with the code of each stage they ran): their '
            "numbers are what that code made; `results/run.sh` re-makes them at their steps.",
            "",
        ]
    lines += stages_markdown(sweep) + missing_markdown(sweep) + stale_markdown(sweep)
    return "\n".join(lines)


def _write_csv(path: Path, header: list[str], rows: Iterable[list]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def write_csvs(sweep: Sweep, out: Path) -> None:
    """table1.csv and ablation.csv (every (suite, shots, row), not only multi-row settings) hold the
    cells (CSV_COLUMNS: `Stat.csv`); orderings.csv the paper's orderings checked; rounds.csv every
    run's success rates with their episode counts and Wilson intervals; robustness.csv, where a run
    measured the robustness view, its cells per variant, round and model; stages.csv every stage of
    every run."""
    _write_csv(
        out / "table1.csv",
        ["suite", "method", "shots", "view", "model", *CSV_COLUMNS],
        [[*key, *s.csv()] for key, s in table1(sweep).items()],
    )
    _write_csv(
        out / "ablation.csv",
        ["suite", "shots", "row", "round", "view", "model", *CSV_COLUMNS],
        [[*setting, *key, *s.csv()] for setting, runs in groups(sweep).items() for key, s in by_round(runs).items()],
    )
    _write_csv(
        out / "rounds.csv",
        [
            "run",
            "suite",
            "shots",
            "row",
            "seed",
            "round",
            "view",
            "model",
            "sr",
            "successes",
            "episodes",
            "lost",
            "lo",
            "hi",
        ],
        [
            [
                r.name,
                r.suite,
                r.shots,
                r.row,
                r.seed,
                rec["round"],
                view,
                model,
                _pct(rec[VIEWS[view]][model]),
                *_counts_csv(episodes(r, view, model, rec["round"]).counts),
            ]
            for r in sweep.finished
            for rec in r.summary["rounds"]
            for view in VIEWS
            if rec.get(VIEWS[view])
            for model in MODELS
        ],
    )
    _write_csv(
        out / "orderings.csv",
        [
            "claim",
            "suite",
            "shots",
            "view",
            "seeds",
            "pairs",
            "better",
            "worse",
            "per_seed",
            "difference",
            "lo",
            "hi",
            "mcnemar_p",
            "discordance",
            "mde_ref",
            "mde_observed",
            "verdict",
            "note",
        ],
        [_ordering_csv(o) for o in orderings(sweep)],
    )
    rows = robustness.csv_rows(sweep)
    if rows:  # only where a run measured the view: older reports keep their files
        _write_csv(out / "robustness.csv", robustness.CSV_HEADER, rows)
    _write_csv(
        out / "stages.csv",
        ["run", "round", "stage", "seconds", "cached", "reused"],
        [
            [r.name, s["round"], s["stage"], f"{s['seconds']:.2f}", s["cached"], _reused_text(r, s)]
            for r in sweep.finished
            for s in stage_rows(r.summary)
        ],
    )


def _counts_csv(counts: tuple[int, int, int] | None) -> list[str]:
    """successes, episodes, lost and the Wilson interval (percent) of one evaluation; empty where it
    holds no per-episode records."""
    if counts is None:
        return [""] * 5
    k, n, lost = counts
    lo, hi = wilson(k, n) if n else (None, None)
    return [str(k), str(n), str(lost), _pct(lo), _pct(hi)]


def _ordering_csv(o: dict) -> list:
    d = o["diff"]
    head = [o["claim"], o["suite"], o["shots"], o["view"], " ".join(map(str, o["seeds"]))]
    if d is None:
        return [*head, *[""] * 11, o["verdict"], o["note"]]
    better, worse = _sides(o)
    per_seed = " ".join(
        f"{seed}:{_pct(p.a_rate)}/{_pct(p.b_rate)}/{100 * p.diff:+.2f}" for seed, p in d.per_seed.items()
    )
    return [
        *head,
        d.n_pairs,
        _pct(better),
        _pct(worse),
        per_seed,
        _pct(d.mean),
        _pct(d.lo),
        _pct(d.hi),
        "" if d.mcnemar_p is None else f"{d.mcnemar_p:.4g}",
        f"{d.discordance:.4f}",
        _pct(o["mde_ref"]),
        _pct(o["mde_observed"]),
        o["verdict"],
        o["note"],
    ]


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
