"""The report's numbers: a cell over seeds (`Stat`), the runs of each setting, Table I's cells, the
cells per round and the time per stage."""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from dataclasses import dataclass

from .runs import Run, Sweep
from .summary import LAST, METHODS, MODELS, VIEWS, run_sr, stage_rows


@dataclass(frozen=True)
class Stat:
    """One table cell: success rates (fractions) over seeds, in seed order."""

    values: tuple[float, ...] = ()

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float | None:
        return statistics.fmean(self.values) if self.values else None

    @property
    def std(self) -> float | None:
        """Sample standard deviation (n - 1 in the denominator): the spread a further seed would show."""
        return statistics.stdev(self.values) if self.n > 1 else None

    def cell(self) -> str:
        if not self.values:
            return "-"
        spread = "" if self.std is None else f" ± {100 * self.std:.1f}"
        return f"{100 * self.mean:.1f}{spread} ({self.n})"

    def csv(self) -> list[str]:
        """mean, std, n, values: percentages to 2 decimals, values space-separated in seed order."""
        return [_pct(self.mean), _pct(self.std), str(self.n), " ".join(_pct(v) for v in self.values)]


def _pct(x: float | None) -> str:
    return "" if x is None else f"{100 * x:.2f}"


def stat(runs: Iterable[Run], view: str, model: str, round_: int | str) -> Stat:
    return Stat(
        tuple(v for r in runs if r.summary is not None and (v := run_sr(r.summary, view, model, round_)) is not None)
    )


def views_measured(runs: Iterable[Run]) -> list[str]:
    """The views some finished run measured: official always, perturbed where E_aug evaluation ran."""
    runs = [r for r in runs if r.summary is not None]
    return [v for v in VIEWS if any(rec.get(VIEWS[v]) for r in runs for rec in r.summary["rounds"])]


def _unique(items: Iterable) -> list:
    return list(dict.fromkeys(items))


def groups(sweep: Sweep) -> dict[tuple[str, int, str], list[Run]]:
    """The runs of each (suite, shots, row): seeds of one setting."""
    out: dict[tuple[str, int, str], list[Run]] = {}
    for r in sweep.runs:
        out.setdefault((r.suite, r.shots, r.row), []).append(r)
    return out


def table1_row(sweep: Sweep) -> str:
    """The sweep row Table I reports: "seil" (the full method) where the sweep has it, else its first row."""
    return "seil" if "seil" in sweep.rows else sweep.rows[0]


def table1(sweep: Sweep) -> dict[tuple[str, str, int, str, str], Stat]:
    """Table I's cells by (suite, method, shots, view, model), for every listed suite and shots of
    Table I's row (a setting whose runs are all missing gets n = 0)."""
    row = table1_row(sweep)
    settings = {(s, n): runs for (s, n, r), runs in groups(sweep).items() if r == row}
    views = views_measured(r for runs in settings.values() for r in runs)
    return {
        (suite, method, shots, view, model): stat(runs, view, model, round_)
        for view in views
        for model in MODELS
        for (suite, shots), runs in settings.items()
        for method, round_ in METHODS.items()
    }


def by_round(runs: list[Run]) -> dict[tuple[int | str, str, str], Stat]:
    """Cells by (round, view, model) over `runs`: rounds 0 to the last any run reached, then LAST."""
    reached = [rec["round"] for r in runs if r.summary is not None for rec in r.summary["rounds"]]
    rounds = [*range(max(reached, default=-1) + 1), LAST]
    return {
        (k, view, model): stat(runs, view, model, k)
        for k in rounds
        for view in views_measured(runs)
        for model in MODELS
    }


def stage_stats(sweep: Sweep) -> list[dict]:
    """Per round ("-": run-level stages) and stage: how many runs computed it and their mean seconds,
    how many found it cached, how many reused another run's artifact (`reused_from`)."""
    cells: dict[tuple, dict] = {}
    for r in sweep.finished:
        for s in stage_rows(r.summary):
            c = cells.setdefault(
                (s["round"], s["stage"]),
                {"round": s["round"], "stage": s["stage"], "seconds": [], "cached": 0, "reused": 0},
            )
            if s.get("reused_from"):
                c["reused"] += 1
            elif s["cached"]:
                c["cached"] += 1
            else:
                c["seconds"].append(s["seconds"])
    stage_order = {stage: i for i, stage in enumerate(_unique(stage for _, stage in cells))}
    return sorted(
        cells.values(),
        key=lambda c: (c["round"] != "-", c["round"] if c["round"] != "-" else 0, stage_order[c["stage"]]),
    )


def settings(sweep: Sweep) -> dict[tuple[str, int], dict[str, list[Run]]]:
    """The runs of each (suite, shots), by row in the sweep's order."""
    out: dict[tuple[str, int], dict[str, list[Run]]] = {}
    for (suite, shots, row), runs in groups(sweep).items():
        out.setdefault((suite, shots), {})[row] = runs
    return out
