"""The record of finished runs.

`publish` (called by flows/evolve.py when a run ends) writes the run's summary.json, a short
report.md, sr.png and Prefect artifacts. `report` (`seil report FOLDER`) reads finished runs back,
one run folder or a whole sweep (sweep.json), and writes the paper's views of them: Table I
(baseline = round 0 against SEIL = the last round, per suite and shot), the ablation table (the
sweep's rows round by round), the paper's orderings checked against them, a per-round table, time per stage, the same numbers as CSV, and SR
per round plots like the paper's Figure 3. It reads nothing but the JSON files and orders
everything by name, suite, shots, row and seed, so re-running it on committed results reproduces
the same markdown and CSVs.

Modules: `summary` (one run's summary.json: views, rounds, stages), `publish` (a run's own record),
`runs` (reading runs and sweeps back), `tables` (the cells), `orderings` (the paper's orderings
checked), `render` (report.md and the CSVs), `plots` (Figure 3's SR per round). Every name is
re-exported here.
"""
from .summary import (MODELS, VIEWS, VIEW_TITLES, MODEL_TITLES, LAST, METHODS, stage_rows, busy_seconds,
                      prefect_share, success_table, run_sr, slug)
from .runs import ReportError, Run, Sweep, _read_json, load, _load_run, _load_sweep, _sweep_run, _run_folder
from .tables import (Stat, _pct, stat, views_measured, _unique, groups, table1_row, table1, by_round, stage_stats,
                     settings)
from .orderings import ORDERINGS, _by_seed, orderings
from .plots import plot_sr, plot, plot_name, write_plots
from .publish import markdown, publish
from .render import (_md_table, _round_label, table1_markdown, ablation_markdown, orderings_markdown,
                     per_round_markdown, stages_markdown, missing_markdown, _cell_text, report_markdown, _write_csv,
                     write_csvs, report)

__all__ = ["ReportError", "Run", "Stat", "Sweep", "load", "orderings", "publish", "report", "table1", "table1_row"]
