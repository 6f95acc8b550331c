"""The record of finished runs.

`publish` (called by flows/evolve.py when a run ends) writes the run's summary.json, a short
report.md, sr.png and Prefect artifacts. `report` (`seil report FOLDER`) reads finished runs back,
one run folder or a whole sweep (sweep.json), and writes the paper's views of them: Table I
(baseline = round 0 against SEIL = the last round, per suite and shot), the ablation table (the
sweep's rows round by round), the paper's orderings checked against them, a per-round table, time
per stage, the same numbers as CSV, and SR per round plots like the paper's Figure 3. It reads
nothing but the JSON files and orders everything by name, suite, shots, row and seed, so
re-running it on committed results reproduces the same markdown and CSVs.

Every success rate carries its 95% Wilson interval and its episode count (pooled over a cell's
seeds, each seed's rate beside it), from the per-episode evaluation records (`episodes`); every
ordering is checked on episodes paired by (initial state, E_aug offsets), per seed, with a
hierarchical bootstrap interval of the difference (widened to Student's t over the seeds where
that is wider) and a three-way verdict: agrees / inconclusive /
disagrees (seil_core/stats.py holds the statistics).

Modules: `summary` (one run's summary.json: views, rounds, stages), `publish` (a run's own record),
`runs` (reading runs and sweeps back), `episodes` (a run's per-episode evaluation records),
`tables` (the cells), `orderings` (the paper's orderings checked), `robustness` (the LIBERO-PRO
variants' tables), `render` (report.md and the CSVs), `plots` (Figure 3's SR per round). Every name
is re-exported here.
"""

from .episodes import Episodes, episodes
from .orderings import NOT_CHECKED, ORDERINGS, check, orderings
from .plots import plot, plot_name, plot_sr, write_plots
from .publish import markdown, publish
from .render import (
    _cell_text,
    _md_table,
    _round_label,
    _write_csv,
    ablation_markdown,
    missing_markdown,
    orderings_markdown,
    per_round_markdown,
    report,
    report_markdown,
    stages_markdown,
    table1_markdown,
    write_csvs,
)
from .robustness import robustness_markdown, variants_measured
from .runs import ReportError, Run, Sweep, _load_run, _load_sweep, _read_json, _run_folder, _sweep_run, load
from .summary import (
    LAST,
    METHODS,
    MODEL_TITLES,
    MODELS,
    VIEW_TITLES,
    VIEWS,
    busy_seconds,
    prefect_share,
    run_sr,
    slug,
    stage_rows,
    success_table,
)
from .tables import (
    CSV_COLUMNS,
    Stat,
    _pct,
    _unique,
    by_round,
    groups,
    settings,
    stage_stats,
    stat,
    table1,
    table1_row,
    views_measured,
)

__all__ = ["ReportError", "Run", "Stat", "Sweep", "load", "orderings", "publish", "report", "table1", "table1_row"]
