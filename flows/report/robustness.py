"""The robustness view in the report: LIBERO-PRO's perturbed suites (`robustness.variants`), each a
view of its own (`summary.ROBUSTNESS` + variant) read like the official one, so its cells carry the
same Wilson intervals and its SEIL > baseline claim the same paired check (per seed, episodes
paired by the variant's initial state; a hierarchical bootstrap over seeds, then pairs, widened to
Student's t over the seeds where that is wider).

Three tables, only where some finished run measured the view: suite x variant x method (Table I's
baseline = round 0 and SEIL = the last round, per shot), per round (variant x round, base and EMA)
and SEIL > baseline per variant; then every variant a run skipped, with the reason it recorded.
"""

from __future__ import annotations

from .orderings import check
from .runs import Run, Sweep
from .summary import LAST, MODEL_TITLES, MODELS, ROBUSTNESS, ROBUSTNESS_KEY
from .tables import CSV_COLUMNS, Stat, _unique, groups, settings, stat, table1_methods, table1_row

ROBUSTNESS_TEXT = (
    "Each LIBERO-PRO variant evaluated like the official view: LIBERO's protocol on the variant's own "
    "official initial states (episode j from its state j), the base task's name as the policy's task, "
    "LIBERO's check of the variant's goal, no E_aug (`seil_core/robustness.py`; what each variant changes: "
    "`seil variants --suite S`). Cells as above: the pooled rate, its 95% Wilson interval, n, each seed's rate."
)


CLAIMS_TEXT = (
    "Table I's row, base model: its last round against round 0 of the same runs on each variant, over the "
    "seeds that scored the variant in both, paired by episode (the same variant initial state on both sides, "
    "lost episodes left out); the difference, its 95% interval (a bootstrap over seeds, then pairs, "
    "widened to Student's t over the seeds where that is wider), the MDE and "
    "the verdict as in the orderings above (seil_core/stats.py)."
)


def variants_measured(runs: list[Run]) -> list[str]:
    """The variants some finished run of `runs` scored, in the order the runs recorded them."""
    return _unique(
        v for r in runs if r.summary is not None for rec in r.summary["rounds"] for v in rec.get(ROBUSTNESS_KEY) or {}
    )


def view(variant: str) -> str:
    return ROBUSTNESS + variant


def skipped(runs: list[Run]) -> dict[tuple[str, str], str]:
    """(suite, variant) -> the reason a run recorded for skipping it (the first run's)."""
    out: dict[tuple[str, str], str] = {}
    for r in runs:
        for rec in (r.summary or {}).get("rounds", []):
            for v, why in (rec.get("robustness_skipped") or {}).items():
                out.setdefault((r.suite, v), why)
    return out


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    from .render import _md_table

    return _md_table(header, rows)


def method_markdown(sweep: Sweep) -> list[str]:
    """suite x variant x method (Table I's row, its methods), one column per shot, per model."""
    row = table1_row(sweep)
    cells = {(s, n): runs for (s, n, r), runs in groups(sweep).items() if r == row}
    variants = variants_measured([r for runs in cells.values() for r in runs])
    if not variants:
        return []
    methods = table1_methods(sweep)
    shots = sorted({n for _, n in cells})
    lines = []
    for model in MODELS:
        lines += [f"### Robustness, row `{row}`: {MODEL_TITLES[model]}", ""]
        lines += _table(
            ["suite", "variant", "method", *(f"{n} shot" for n in shots)],
            [
                [suite, v, method, *(stat(cells.get((suite, n), []), view(v), model, k).cell() for n in shots)]
                for suite in sorted({s for s, _ in cells})
                for v in variants_measured([r for (s, _), runs in cells.items() if s == suite for r in runs])
                for method, k in methods.items()
            ],
        )
    return lines


def per_round_markdown(sweep: Sweep) -> list[str]:
    lines = []
    for (suite, shots, row), runs in groups(sweep).items():
        variants = variants_measured(runs)
        if not variants:
            continue
        reached = sorted({rec["round"] for r in runs if r.summary is not None for rec in r.summary["rounds"]})
        lines += [f"### Robustness per round: {suite}, {shots}-shot, row `{row}`", ""]
        lines += _table(
            ["variant", "round", "SR base", "SR EMA"],
            [[v, str(k), *(stat(runs, view(v), m, k).cell() for m in MODELS)] for v in variants for k in reached],
        )
    return lines


def claims(sweep: Sweep) -> list[dict]:
    """SEIL > baseline on every variant, base model: Table I's row, last round against round 0 of
    the same runs, over the seeds that scored the variant in both (`orderings.check`)."""
    out = []
    row = table1_row(sweep)
    for (suite, shots), rows in settings(sweep).items():
        runs = {r.seed: r for r in rows.get(row, []) if r.summary is not None and len(r.summary["rounds"]) > 1}
        for v in variants_measured(list(runs.values())):
            seeds = sorted(s for s, r in runs.items() if _scored(r, v, 0) and _scored(r, v, LAST))
            if seeds:
                out.append(
                    {"suite": suite, "shots": shots, **check("SEIL > baseline", seeds, runs, LAST, runs, 0, view(v))}
                )
    return out


def _scored(run: Run, variant: str, round_) -> bool:
    from .summary import run_sr

    return run_sr(run.summary, view(variant), "base", round_) is not None


def robustness_markdown(sweep: Sweep) -> list[str]:
    """The report's robustness section; [] where no finished run measured the view."""
    finished = sweep.finished
    if not variants_measured(finished) and not skipped(finished):
        return []
    from .render import ORDERING_HEADER, _cell_text, ordering_rows

    lines = ["## Robustness: LIBERO-PRO perturbed suites, success rate (%)", "", ROBUSTNESS_TEXT, ""]
    lines += method_markdown(sweep) + per_round_markdown(sweep)
    found = claims(sweep)
    if found:
        lines += ["### Robustness: SEIL > baseline per variant, base model", "", CLAIMS_TEXT, ""]
        lines += _table([*ORDERING_HEADER[:3], "variant", *ORDERING_HEADER[4:]], ordering_rows(found))
    gone = skipped(finished)
    if gone:
        lines += ["### Variants not scored", ""]
        lines += _table(["suite", "variant", "why"], [[s, v, _cell_text(why)] for (s, v), why in sorted(gone.items())])
    return lines


def csv_rows(sweep: Sweep) -> list[list]:
    """robustness.csv: suite, shots, row, variant, round, model, then `Stat.csv`'s CSV_COLUMNS."""
    out = []
    for (suite, shots, row), runs in groups(sweep).items():
        reached = sorted({rec["round"] for r in runs if r.summary is not None for rec in r.summary["rounds"]})
        for v in variants_measured(runs):
            for k in [*reached, LAST]:
                for m in MODELS:
                    s: Stat = stat(runs, view(v), m, k)
                    out.append([suite, shots, row, v, k, m, *s.csv()])
    return out


CSV_HEADER = ["suite", "shots", "row", "variant", "round", "model", *CSV_COLUMNS]
