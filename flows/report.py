"""The record of finished runs.

`publish` (called by flows/evolve.py when a run ends) writes the run's summary.json, a short
report.md, sr.png and Prefect artifacts. `report` (`seil report FOLDER`) reads finished runs back,
one run folder or a whole sweep (sweep.json), and writes the paper's views of them: Table I
(baseline = round 0 against SEIL = the last round, per suite and shot), the ablation table (the
sweep's rows round by round), the paper's orderings checked against them, a per-round table, time per stage, the same numbers as CSV, and SR
per round plots like the paper's Figure 3. It reads nothing but the JSON files and orders
everything by name, suite, shots, row and seed, so re-running it on committed results reproduces
the same markdown and CSVs.
"""
from __future__ import annotations

import csv
import json
import statistics
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable

from seil_core.artifacts import write_json

MODELS = ("base", "ema")
VIEWS = {"official": "success_rate", "perturbed": "success_rate_perturbed"}  # view -> summary key
VIEW_TITLES = {"official": "Official initial states",
               "perturbed": "Official initial states + small E_aug offsets (perturbed)"}
MODEL_TITLES = {"base": "base model", "ema": "EMA model"}
LAST = "last"  # a run's final round, whichever number it has (runs can stop early on saturation)
METHODS = {"baseline": 0, "SEIL": LAST}  # Table I: round 0 is the few-shot baseline
# The paper's orderings among ablation rows (seil-method.md: the 8-shot Long ablation and the
# selection schemes), and our control's, by the row names of configs/sweeps/: (claim, better row,
# worse row), each compared on the last round. Table I's own claim, SEIL > baseline, compares a
# run's last round with its round 0.
ORDERINGS = (
    ("evolve only > baseline", "evolve", "baseline"),
    ("+ M_aug + E_aug > + M_aug only", "evolve-maug-eaug", "evolve-maug"),
    ("+ M_aug + E_aug > + E_aug only", "evolve-maug-eaug", "evolve-eaug"),
    ("+ selector > no selector", "seil", "evolve-maug-eaug"),
    # not the paper's: SEIL's gain over retraining the unchanged pool with the next training seed
    ("SEIL > control (pool not grown)", "seil", "control"),
    ("ascending > descending", "ascending", "descending"),
    ("descending > uniform", "descending", "uniform"),
    ("ascending > uniform", "ascending", "uniform"),
)


def stage_rows(summary: dict) -> list[dict]:
    """Every stage of the run that did work, with its start and duration."""
    rows = [{"round": "-", "stage": name, **s} for name, s in summary["run_stages"].items()]
    for r in summary["rounds"]:
        rows += [{"round": r["round"], "stage": name, **s} for name, s in r["stages"].items()]
    return rows


def busy_seconds(rows: list[dict]) -> float:
    """Length of the union of the stage bodies' time intervals (base and EMA stages overlap)."""
    spans = sorted((r["started"], r["started"] + r["seconds"]) for r in rows
                   if not r["cached"] and r["seconds"] > 0)
    total, end = 0.0, float("-inf")
    for a, b in spans:
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total


def prefect_share(summary: dict) -> float:
    """Share of the run's wall time spent outside stage bodies: Prefect (flow/task runs, result
    persistence, the API) plus our cache checks. Meaningful for a run that computed its stages."""
    wall = summary["wall_seconds"]
    return max(0.0, 1.0 - busy_seconds(stage_rows(summary)) / wall) if wall > 0 else 0.0


def success_table(summary: dict) -> list[dict]:
    rows = []
    for r in summary["rounds"]:
        row = {"round": r["round"], "SR base": round(100 * r["success_rate"]["base"], 1),
               "SR EMA": round(100 * r["success_rate"]["ema"], 1)}
        for name, sr in sorted(r["per_task"]["base"].items()):
            row[f"base {name[:24]}"] = round(100 * sr, 1)
        rows.append(row)
    return rows


def run_sr(summary: dict, view: str, model: str, round_: int | str) -> float | None:
    """A run's success rate in round `round_` (a number, or LAST); None where the run has no such
    round or did not measure that view."""
    rounds = summary["rounds"]
    if round_ == LAST:
        record = rounds[-1] if rounds else None
    else:
        record = next((r for r in rounds if r["round"] == round_), None)
    measured = record.get(VIEWS[view]) if record else None
    return measured[model] if measured else None


def plot_sr(summaries: list[dict], title: str, path: Path) -> None:
    """SR per round as the paper's Figure 3: base red, EMA blue; the mean over the runs with markers
    and their min..max shaded (the spread over seeds); official states solid, perturbed dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rounds = sorted({r["round"] for s in summaries for r in s["rounds"]})
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    for model, colour, label in (("base", "tab:red", "Base"), ("ema", "tab:blue", "EMA")):
        for view, style in (("official", "-"), ("perturbed", "--")):
            points = [(k, [100 * v for s in summaries if (v := run_sr(s, view, model, k)) is not None])
                      for k in rounds]
            points = [(k, vs) for k, vs in points if vs]
            if not points:
                continue
            xs = [k for k, _ in points]
            ax.plot(xs, [statistics.fmean(vs) for _, vs in points], marker="o", linestyle=style, color=colour,
                    label=label + ("" if view == "official" else " (perturbed)"))
            ax.fill_between(xs, [min(vs) for _, vs in points], [max(vs) for _, vs in points],
                            color=colour, alpha=0.15, linewidth=0)
    ax.set_xlabel("round")
    ax.set_ylabel("success rate (%)")
    ax.set_xticks(rounds)
    ax.set_ylim(0, 100)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot(summary: dict, path: Path) -> None:
    plot_sr([summary], f"{summary['config']['suite']}, {summary['config']['shots']}-shot: {summary['name']}", path)


def markdown(summary: dict) -> str:
    lines = ["| round | SR base | SR EMA |", "|---|---|---|"]
    for r in summary["rounds"]:
        lines.append(f"| {r['round']} | {100 * r['success_rate']['base']:.1f} | {100 * r['success_rate']['ema']:.1f} |")
    lines += ["", "| round | stage | seconds | cached |", "|---|---|---|---|"]
    for row in stage_rows(summary):
        lines.append(f"| {row['round']} | {row['stage']} | {row['seconds']:.1f} | {'yes' if row['cached'] else ''} |")
    lines += ["", f"wall time {summary['wall_seconds']:.0f} s, Prefect's share {100 * prefect_share(summary):.1f}%"]
    return "\n".join(lines)


def publish(summary: dict[str, Any], run_dir: Path) -> None:
    """Write summary.json, report.md and sr.png under the run folder and post the table to Prefect."""
    summary["prefect_share"] = prefect_share(summary)
    write_json(run_dir / "summary.json", summary)
    (run_dir / "report.md").write_text(markdown(summary) + "\n")
    plot(summary, run_dir / "sr.png")
    from prefect.artifacts import create_markdown_artifact, create_table_artifact

    key = "".join(c if c.isalnum() else "-" for c in summary["name"].lower())
    create_table_artifact(success_table(summary), key=f"{key}-success-rates",
                          description=f"SEIL run {summary['name']}: success rate per round (%)")
    create_markdown_artifact(markdown(summary) + f"\n\nPlot: `{run_dir / 'sr.png'}`", key=f"{key}-report",
                             description=f"SEIL run {summary['name']}: rounds, stage times")


def slug(text: str) -> str:
    """`text` safe for a file name."""
    return "".join(c if c.isalnum() or c in "_." else "-" for c in text)


# ---- reading runs back: `seil report` ----

class ReportError(ValueError):
    """Input `seil report` cannot use; the message names the file and what was expected."""


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its place in the tables, its summary (None: not finished, failed, or a
    summary of another setting) and, for a missing run, why (sweep.json's status, or the mismatch)."""
    name: str
    suite: str
    shots: int
    row: str
    seed: int
    folder: Path
    summary: dict | None
    why: str = ""


@dataclass(frozen=True)
class Sweep:
    """Runs sorted by suite, shots, row (in the sweep's order) and seed; `rows` in the sweep's order."""
    name: str
    rows: list[str]
    runs: list[Run]

    @property
    def finished(self) -> list[Run]:
        return [r for r in self.runs if r.summary is not None]

    @property
    def missing(self) -> list[Run]:
        return [r for r in self.runs if r.summary is None]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ReportError(f"{path}: not readable as JSON ({e})") from e


def load(folder: Path) -> Sweep:
    """A sweep folder (sweep.json) or a run folder (summary.json: a sweep of that one run, row "run")."""
    if (folder / "sweep.json").is_file():
        return _load_sweep(folder)
    if (folder / "summary.json").is_file():
        return _load_run(folder)
    found = "no such folder" if not folder.is_dir() else "no sweep.json or summary.json in it"
    raise ReportError(f"{folder}: {found}; expected a sweep folder (ROOT/sweeps/NAME with sweep.json) "
                      "or a finished run folder (ROOT/runs/NAME with summary.json)")


def _load_run(folder: Path) -> Sweep:
    path = folder / "summary.json"
    summary = _read_json(path)
    try:
        cfg = summary["config"]
        run = Run(summary["name"], cfg["suite"], int(cfg["shots"]), "run", int(cfg["seed"]), folder, summary)
    except (KeyError, TypeError, ValueError) as e:
        raise ReportError(f"{path}: no usable name, config.suite, config.shots, config.seed ({e!r})") from e
    return Sweep(run.name, ["run"], [run])


def _load_sweep(folder: Path) -> Sweep:
    path = folder / "sweep.json"
    spec = _read_json(path)
    try:
        rows = [str(r) for r in spec["rows"]]
        runs = [_sweep_run(folder, entry) for entry in spec["runs"]]
        name = spec["name"]
    except (KeyError, TypeError, ValueError) as e:
        raise ReportError(f"{path}: expected name, rows and runs of {{run, run_dir, suite, shots, row, seed}} "
                          f"({e!r})") from e
    strays = sorted({r.row for r in runs} - set(rows))
    if strays or not rows:
        raise ReportError(f"{path}: runs of rows {strays or '[]'} that are not in its rows {rows}; "
                          "expected every run's row among the rows")
    order = {row: i for i, row in enumerate(rows)}
    runs.sort(key=lambda r: (r.suite, r.shots, order[r.row], r.seed, r.name))
    return Sweep(name, rows, runs)


def _sweep_run(sweep_folder: Path, entry: dict) -> Run:
    """A sweep.json entry with its summary; a summary of another suite, shots or seed (a folder
    reused by a different sweep) counts as missing rather than lending its numbers to this cell."""
    run = Run(entry["run"], entry["suite"], int(entry["shots"]), entry["row"], int(entry["seed"]),
              _run_folder(sweep_folder, entry), None, entry.get("status", ""))
    path = run.folder / "summary.json"
    if not path.is_file():
        return run
    summary = _read_json(path)
    cfg = summary.get("config", {})
    found = (cfg.get("suite"), cfg.get("shots"), cfg.get("seed"))
    if found != (run.suite, run.shots, run.seed):
        return replace(run, why=f"its summary.json is of suite {found[0]}, {found[1]} shots, seed {found[2]}")
    return replace(run, summary=summary, why="")


def _run_folder(sweep_folder: Path, entry: dict) -> Path:
    """The run's folder: `run_dir` as sweep.json has it or, where that holds no summary (a relative
    path read from another working directory, an artifact root copied elsewhere), the run's place in
    the artifact layout beside the sweep, ROOT/runs/RUN. A run with neither is missing."""
    written = Path(entry["run_dir"])
    for folder in (written, sweep_folder.parent.parent / "runs" / entry["run"]):
        if (folder / "summary.json").is_file():
            return folder
    return written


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
    return Stat(tuple(v for r in runs if r.summary is not None
                      and (v := run_sr(r.summary, view, model, round_)) is not None))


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
    return {(suite, method, shots, view, model): stat(runs, view, model, round_)
            for view in views for model in MODELS for (suite, shots), runs in settings.items()
            for method, round_ in METHODS.items()}


def by_round(runs: list[Run]) -> dict[tuple[int | str, str, str], Stat]:
    """Cells by (round, view, model) over `runs`: rounds 0 to the last any run reached, then LAST."""
    reached = [rec["round"] for r in runs if r.summary is not None for rec in r.summary["rounds"]]
    rounds = [*range(max(reached, default=-1) + 1), LAST]
    return {(k, view, model): stat(runs, view, model, k)
            for k in rounds for view in views_measured(runs) for model in MODELS}


def stage_stats(sweep: Sweep) -> list[dict]:
    """Per round ("-": run-level stages) and stage: how many runs computed it and their mean seconds,
    how many found it cached, how many reused another run's artifact (`reused_from`)."""
    cells: dict[tuple, dict] = {}
    for r in sweep.finished:
        for s in stage_rows(r.summary):
            c = cells.setdefault((s["round"], s["stage"]), {"round": s["round"], "stage": s["stage"],
                                                           "seconds": [], "cached": 0, "reused": 0})
            if s.get("reused_from"):
                c["reused"] += 1
            elif s["cached"]:
                c["cached"] += 1
            else:
                c["seconds"].append(s["seconds"])
    stage_order = {stage: i for i, stage in enumerate(_unique(stage for _, stage in cells))}
    return sorted(cells.values(), key=lambda c: (c["round"] != "-", c["round"] if c["round"] != "-" else 0,
                                                 stage_order[c["stage"]]))


def settings(sweep: Sweep) -> dict[tuple[str, int], dict[str, list[Run]]]:
    """The runs of each (suite, shots), by row in the sweep's order."""
    out: dict[tuple[str, int], dict[str, list[Run]]] = {}
    for (suite, shots, row), runs in groups(sweep).items():
        out.setdefault((suite, shots), {})[row] = runs
    return out


def _by_seed(runs: list[Run], round_: int | str) -> dict[int, float]:
    return {r.seed: v for r in runs if r.summary is not None
            and (v := run_sr(r.summary, "official", "base", round_)) is not None}


def orderings(sweep: Sweep) -> list[dict]:
    """The paper's orderings this sweep can check, per suite and shots: official initial states,
    base model, over the seeds both sides finished (paired). `verdict`: agrees (higher mean), tie,
    disagrees; `higher` / `equal` / `lower`: seeds where the claimed-better side was."""
    out = []
    for (suite, shots), rows in settings(sweep).items():
        claims = []
        t1 = table1_row(sweep)
        if t1 in rows:
            claims.append(("SEIL > baseline" + (f" (row `{t1}`)" if len(rows) > 1 else ""),
                           _by_seed(rows[t1], LAST), _by_seed(rows[t1], 0)))
        claims += [(claim, _by_seed(rows[better], LAST), _by_seed(rows[worse], LAST))
                   for claim, better, worse in ORDERINGS if better in rows and worse in rows]
        for claim, better, worse in claims:
            seeds = sorted(better.keys() & worse.keys())
            if not seeds:
                continue
            b = Stat(tuple(better[s] for s in seeds))
            w = Stat(tuple(worse[s] for s in seeds))
            diffs = [round(better[s] - worse[s], 6) for s in seeds]
            gap = round(b.mean - w.mean, 6)
            out.append({"claim": claim, "suite": suite, "shots": shots, "seeds": seeds, "better": b, "worse": w,
                        "higher": sum(d > 0 for d in diffs), "equal": sum(d == 0 for d in diffs),
                        "lower": sum(d < 0 for d in diffs),
                        "verdict": "agrees" if gap > 0 else "tie" if gap == 0 else "disagrees"})
    return out


# ---- writing the report ----

def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(row) + " |" for row in rows), ""]


def _round_label(k: int | str) -> str:
    return k if k == LAST else f"round {k}"


def plot_name(suite: str, shots: int, row: str) -> str:
    return f"sr-{slug(suite)}-{shots}shot-{slug(row)}.png"


def table1_markdown(sweep: Sweep, cells: dict) -> list[str]:
    lines = [f"## Table I: success rate (%), baseline (round 0) and SEIL (last round), row `{table1_row(sweep)}`", ""]
    suites = sorted({k[0] for k in cells})
    shots = sorted({k[2] for k in cells})
    for model in MODELS:
        for view in _unique(k[3] for k in cells):
            lines += [f"### {VIEW_TITLES[view]}, {MODEL_TITLES[model]}", ""]
            lines += _md_table(["suite", "method", *(f"{n} shot" for n in shots)],
                               [[suite, method, *(cells.get((suite, method, n, view, model), Stat()).cell()
                                                  for n in shots)]
                                for suite in suites for method in METHODS])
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
            lines += _md_table(["row", *map(_round_label, rounds)],
                               [[row, *(stat(runs, view, "base", k).cell() for k in rounds)]
                                for row, runs in rows.items()])
    return ["## Ablation: success rate (%) per round, rows in the sweep's order", "", *lines] if lines else []


def orderings_markdown(sweep: Sweep) -> list[str]:
    found = orderings(sweep)
    if not found:
        return []
    counts = {v: sum(o["verdict"] == v for o in found) for v in ("agrees", "tie", "disagrees")}
    lines = ["## Against the paper's orderings", "",
             "Official initial states, base model, last round (SEIL > baseline: against round 0), over "
             "the seeds both sides finished. Seeds: where the claimed-better side was higher / equal / "
             f"lower. {len(found)} checked: {counts['agrees']} agree, {counts['tie']} tie, "
             f"{counts['disagrees']} disagree.", ""]
    return lines + _md_table(
        ["claim", "suite", "shots", "claimed better (%)", "claimed worse (%)", "seeds higher / equal / lower",
         "verdict"],
        [[o["claim"], o["suite"], str(o["shots"]), o["better"].cell(), o["worse"].cell(),
          f"{o['higher']} / {o['equal']} / {o['lower']}", o["verdict"]] for o in found])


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
        lines += _md_table(["round", *(f"SR {m} ({v})" if v != "official" else f"SR {m}"
                                       for v in views for m in ("base", "EMA"))],
                           [[str(k), *(cells[k, v, m].cell() for v in views for m in MODELS)]
                            for k in _unique(k for k, _, _ in cells) if k != LAST])
        lines += [f"![{suite} {shots}-shot {row}]({plot_name(suite, shots, row)})", ""]
    return lines


def stages_markdown(sweep: Sweep) -> list[str]:
    finished = sweep.finished
    lines = ["## Time per stage (seconds, over the runs that computed the stage)", ""]
    lines += _md_table(["round", "stage", "computed", "mean s", "cached", "reused"],
                       [[str(c["round"]), c["stage"], str(len(c["seconds"])),
                         f"{statistics.fmean(c['seconds']):.1f}" if c["seconds"] else "-",
                         str(c["cached"]), str(c["reused"])] for c in stage_stats(sweep)])
    if finished:
        wall = sum(r.summary["wall_seconds"] for r in finished)
        # A run whose stages were all cached or copied spends its few seconds in Prefect by definition.
        computing = [r for r in finished if any(not row["cached"] and not row.get("reused_from")
                                                for row in stage_rows(r.summary))]
        shares = [r.summary["prefect_share"] for r in computing]
        lines += [f"{len(finished)} finished runs: total wall time {wall:.0f} s ({wall / 3600:.1f} h)"
                  + (f"; Prefect's share of the wall time of the {len(computing)} that computed stages: mean "
                     f"{100 * statistics.fmean(shares):.1f}%, max {100 * max(shares):.1f}%." if shares else "."), ""]
    return lines


def missing_markdown(sweep: Sweep) -> list[str]:
    lines = [f"## Missing runs ({len(sweep.missing)})", ""]
    if not sweep.missing:
        return lines + ["none", ""]
    return lines + _md_table(["run", "suite", "shots", "row", "seed", "folder", "why"],
                             [[r.name, r.suite, str(r.shots), r.row, str(r.seed), f"`{r.folder}`",
                               _cell_text(r.why) or "no summary.json"] for r in sweep.missing])


def _cell_text(text: str) -> str:
    """`text` (an error message, say) on one line of a markdown table cell."""
    return " ".join(text.split()).replace("|", "\\|")


def report_markdown(sweep: Sweep) -> str:
    cells = table1(sweep)
    lines = [f"# SEIL report: {sweep.name}", "",
             f"{len(sweep.runs)} runs listed, {len(sweep.finished)} finished, {len(sweep.missing)} missing. "
             "Cells: mean ± std (n seeds) in percent; std is the sample standard deviation (n - 1 in the "
             "denominator), left out for n = 1; `-`: no finished run. The CSV files hold the same numbers "
             "in percent to 2 decimals.", ""]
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
    _write_csv(out / "table1.csv", ["suite", "method", "shots", "view", "model", "mean", "std", "n", "values"],
               [[*key, *s.csv()] for key, s in table1(sweep).items()])
    _write_csv(out / "ablation.csv", ["suite", "shots", "row", "round", "view", "model", "mean", "std", "n"],
               [[*setting, *key, *s.csv()[:3]] for setting, runs in groups(sweep).items()
                for key, s in by_round(runs).items()])
    _write_csv(out / "rounds.csv", ["run", "suite", "shots", "row", "seed", "round", "view", "model", "sr"],
               [[r.name, r.suite, r.shots, r.row, r.seed, rec["round"], view, model, _pct(rec[VIEWS[view]][model])]
                for r in sweep.finished for rec in r.summary["rounds"] for view in VIEWS if rec.get(VIEWS[view])
                for model in MODELS])
    _write_csv(out / "orderings.csv", ["claim", "suite", "shots", "seeds", "better_mean", "worse_mean",
                                       "higher", "equal", "lower", "verdict"],
               [[o["claim"], o["suite"], o["shots"], " ".join(map(str, o["seeds"])), _pct(o["better"].mean),
                 _pct(o["worse"].mean), o["higher"], o["equal"], o["lower"], o["verdict"]] for o in orderings(sweep)])
    _write_csv(out / "stages.csv", ["run", "round", "stage", "seconds", "cached", "reused"],
               [[r.name, s["round"], s["stage"], f"{s['seconds']:.2f}", s["cached"], s.get("reused_from") or ""]
                for r in sweep.finished for s in stage_rows(r.summary)])


def write_plots(sweep: Sweep, out: Path) -> None:
    for (suite, shots, row), runs in groups(sweep).items():
        summaries = [r.summary for r in runs if r.summary is not None]
        if summaries:
            n = len(summaries)
            plot_sr(summaries, f"{suite}, {shots}-shot, {row} ({n} seed{'s' if n > 1 else ''})",
                    out / plot_name(suite, shots, row))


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
