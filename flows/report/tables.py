"""The report's numbers: a cell over seeds (`Stat`: the summaries' rates and the per-episode counts
behind its interval), the runs of each setting, Table I's cells, the cells per round and the time
per stage."""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from dataclasses import dataclass

from seil_core.stats import RateSummary, rate_summary_from_counts, wilson

from .episodes import episodes
from .runs import Run, Sweep
from .summary import LAST, METHODS, MODELS, VIEWS, run_sr, stage_rows


@dataclass(frozen=True)
class Stat:
    """One table cell: success rates (fractions) over seeds, in seed order, as the summaries record
    them (`values`), and where every seed's per-episode records were found, each seed's (successes,
    episodes) over the episodes not lost (`counts`; None: some seed has no records) and how many
    were lost (a worker crash: no outcome of the policy, left out of the counts)."""

    values: tuple[float, ...] = ()
    counts: tuple[tuple[int, int], ...] | None = None
    lost: int = 0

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

    @property
    def pooled(self) -> tuple[int, int] | None:
        """(successes, episodes) over every seed's episodes; None without per-episode records."""
        if self.counts is None:
            return None
        return sum(k for k, _ in self.counts), sum(n for _, n in self.counts)

    def summary(self) -> RateSummary | None:
        """The cell's `seil_core.stats.RateSummary` (pooled Wilson interval; over several seeds the
        mean over seeds with its bootstrap-over-seeds-then-episodes interval, widened to Student's t over
        the seeds' rates where that is wider); None without
        per-episode records or with a seed of no episode."""
        if self.counts is None or not self.counts or any(n == 0 for _, n in self.counts):
            return None
        return rate_summary_from_counts(dict(enumerate(self.counts)))

    def cell(self) -> str:
        """`54.2 [41.0, 66.8] (n=120; seeds 50.0 / 55.0 / 57.5)`: the rate of the pooled episodes,
        its 95% Wilson interval, the episode count, and over several seeds each seed's rate; without
        per-episode records the summaries' mean ± std over seeds, saying so."""
        if not self.values:
            return "-"
        pooled = self.pooled
        if pooled is None:
            spread = "" if self.std is None else f" ± {100 * self.std:.1f}"
            return f"{100 * self.mean:.1f}{spread} ({self.n} seed{'s' if self.n > 1 else ''}; no per-episode records)"
        k, n = pooled
        if n == 0:
            return f"- (n=0, {self.lost} lost)"
        lo, hi = wilson(k, n)
        notes = [f"n={n}"] + ([f"{self.lost} lost"] if self.lost else [])
        text = f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] ({', '.join(notes)}"
        if len(self.counts) > 1:
            text += "; seeds " + " / ".join(f"{100 * k_s / n_s:.1f}" if n_s else "-" for k_s, n_s in self.counts)
        return text + ")"

    def csv(self) -> list[str]:
        """CSV_COLUMNS: the summaries' mean, std, n (seeds) and values (space-separated in seed order), then
        over the per-episode records: successes, episodes, lost, the pooled rate and its Wilson
        interval, and over two or more seeds the seed-then-episode bootstrap interval of the mean
        over seeds (widened to Student's t where that is wider); percentages to 2 decimals, empty
        where not known."""
        head = [_pct(self.mean), _pct(self.std), str(self.n), " ".join(_pct(v) for v in self.values)]
        s = self.summary()
        if s is None:
            pooled = self.pooled
            return head + ([str(pooled[0]), str(pooled[1]), str(self.lost)] if pooled else ["", "", ""]) + [""] * 5
        return head + [
            str(s.k),
            str(s.n),
            str(self.lost),
            _pct(s.rate),
            _pct(s.lo),
            _pct(s.hi),
            _pct(s.seed_lo),
            _pct(s.seed_hi),
        ]


CSV_COLUMNS = [
    "mean",
    "std",
    "n",
    "values",
    "successes",
    "episodes",
    "lost",
    "rate",
    "lo",
    "hi",
    "seeds_lo",
    "seeds_hi",
]


def _pct(x: float | None) -> str:
    return "" if x is None else f"{100 * x:.2f}"


def stat(runs: Iterable[Run], view: str, model: str, round_: int | str) -> Stat:
    """The cell of `runs` (seeds of one setting) in `view`, `model`, round `round_`: every run that
    measured it, with its per-episode counts where all of them have records."""
    values, counts, lost = [], [], 0
    for r in runs:
        if r.summary is None or (v := run_sr(r.summary, view, model, round_)) is None:
            continue
        values.append(v)
        c = episodes(r, view, model, round_).counts
        if c is None:
            counts = None
        elif counts is not None:
            counts.append(c[:2])
            lost += c[2]
    return Stat(tuple(values), None if counts is None or not values else tuple(counts), lost)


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


def table1_methods(sweep: Sweep) -> dict[str, int | str]:
    """Table I's methods (name -> round): baseline and SEIL, or the baseline alone when every
    finished run of Table I's row stopped at round 0 (a baseline sweep: its "SEIL" would be its
    round 0 again)."""
    row = table1_row(sweep)
    finished = [r for (_, _, name), runs in groups(sweep).items() if name == row for r in runs if r.summary]
    if finished and all(len(r.summary.get("rounds", [])) <= 1 for r in finished):
        return {"baseline": 0}
    return METHODS


def table1(sweep: Sweep) -> dict[tuple[str, str, int, str, str], Stat]:
    """Table I's cells by (suite, method, shots, view, model), for every listed suite and shots of
    Table I's row (a setting whose runs are all missing gets n = 0); methods: `table1_methods`."""
    row = table1_row(sweep)
    settings = {(s, n): runs for (s, n, r), runs in groups(sweep).items() if r == row}
    views = views_measured(r for runs in settings.values() for r in runs)
    methods = table1_methods(sweep)
    return {
        (suite, method, shots, view, model): stat(runs, view, model, round_)
        for view in views
        for model in MODELS
        for (suite, shots), runs in settings.items()
        for method, round_ in methods.items()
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


HARVEST_COLUMNS = (
    "train steps",
    "EMA-base action dist.",
    "M_aug exactly one (%)",
    "successes",
    "selector acc. (%)",
    "pool",
)


def harvest_cells(runs: list[Run]) -> dict[int, dict[str, str]] | None:
    """Per round, over the runs' seeds, what the loop did beside the success rates (HARVEST_COLUMNS):
    training steps and the EMA's mean action distance to the base model on the pool (mean over
    seeds), the rollout start states where exactly one of base/EMA succeeded, successes per Fig. 4
    category where the mix defines them (else per rollout set), the selector's accuracy on the
    recorded successes (pooled over seeds), and the pool after merging. None: no run recorded them
    (summaries before these fields)."""
    records = [rec for r in runs if r.summary is not None for rec in r.summary["rounds"]]
    if not any("training" in rec or rec.get("harvest") for rec in records):
        return None
    out: dict[int, dict[str, str]] = {}
    for k in sorted({rec["round"] for rec in records}):
        at = [rec for rec in records if rec["round"] == k]
        training = [rec["training"] for rec in at if rec.get("training")]
        harvests = [rec["harvest"] for rec in at if rec.get("harvest")]
        cells = dict.fromkeys(HARVEST_COLUMNS, "-")
        steps = [t["steps"] for t in training if "steps" in t]
        if steps:
            cells["train steps"] = "/".join(str(x) for x in _unique(steps))
        dist = [t["ema_action_distance"] for t in training if t.get("ema_action_distance") is not None]
        if dist:
            cells["EMA-base action dist."] = f"{statistics.fmean(dist):.4f}"
        pairs = [h["disagreement"] for h in harvests if h.get("disagreement")]
        if pairs and sum(p["pairs"] for p in pairs):
            one, n = sum(p["exactly_one"] for p in pairs), sum(p["pairs"] for p in pairs)
            scenes = "/".join(_unique(p["scenes"] for p in pairs))
            cells["M_aug exactly one (%)"] = f"{100 * one / n:.1f} ({one}/{n}, {scenes})"
        if harvests:
            cats: dict[str, int] = {}
            sets: dict[str, int] = {}
            for h in harvests:
                for c, v in h.get("categories", {}).items():
                    cats[c] = cats.get(c, 0) + v
                for name, v in h.get("sets", {}).items():
                    sets[name] = sets.get(name, 0) + v["successes"]
            cells["successes"] = (
                ", ".join(
                    [f"{c} {v}" for c, v in sorted(cats.items())]
                    + [f"{name} {v}" for name, v in sorted(sets.items()) if not cats]
                )
                or "0"
            )
            acc = [h["selector_accuracy"] for h in harvests if h.get("selector_accuracy")]
            if acc:
                right, n = sum(a["correct"] for a in acc), sum(a["episodes"] for a in acc)
                cells["selector acc. (%)"] = f"{100 * right / n:.1f} ({right}/{n})"
            pools = [h["pool"] for h in harvests if h.get("pool") is not None]
            if pools:
                cells["pool"] = "/".join(str(x) for x in pools)
        out[k] = cells
    return out


def selector_holdout(runs: list[Run]) -> str | None:
    """The selector's task accuracy on the expert demos held out of its training
    (`selector.holdout_per_task`; the paper's Table V), pooled over the runs' seeds; None where no
    run held any out."""
    held = [
        (stage["info"]["val_accuracy"], stage["info"]["val_episodes"])
        for r in runs
        if r.summary is not None
        for stage in [r.summary["run_stages"].get("train-selector") or {}]
        if (stage.get("info") or {}).get("val_episodes")
    ]
    if not held:
        return None
    right, n = round(sum(a * e for a, e in held)), sum(e for _, e in held)
    return f"{100 * right / n:.1f} ({right}/{n})"
