"""The paper's orderings among sweep rows (and Table I's SEIL > baseline), checked per suite and
shots over the seeds both sides finished."""

from __future__ import annotations

from .runs import Run, Sweep
from .summary import LAST, run_sr
from .tables import Stat, settings, table1_row

# The paper's orderings among ablation rows (the paper: the 8-shot Long ablation and the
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


def _by_seed(runs: list[Run], round_: int | str) -> dict[int, float]:
    return {
        r.seed: v
        for r in runs
        if r.summary is not None and (v := run_sr(r.summary, "official", "base", round_)) is not None
    }


def orderings(sweep: Sweep) -> list[dict]:
    """The paper's orderings this sweep can check, per suite and shots: official initial states,
    base model, over the seeds both sides finished (paired). `verdict`: agrees (higher mean), tie,
    disagrees; `higher` / `equal` / `lower`: seeds where the claimed-better side was."""
    out = []
    for (suite, shots), rows in settings(sweep).items():
        claims = []
        t1 = table1_row(sweep)
        if t1 in rows:
            claims.append(
                (
                    "SEIL > baseline" + (f" (row `{t1}`)" if len(rows) > 1 else ""),
                    _by_seed(rows[t1], LAST),
                    _by_seed(rows[t1], 0),
                )
            )
        claims += [
            (claim, _by_seed(rows[better], LAST), _by_seed(rows[worse], LAST))
            for claim, better, worse in ORDERINGS
            if better in rows and worse in rows
        ]
        for claim, better, worse in claims:
            seeds = sorted(better.keys() & worse.keys())
            if not seeds:
                continue
            b = Stat(tuple(better[s] for s in seeds))
            w = Stat(tuple(worse[s] for s in seeds))
            diffs = [round(better[s] - worse[s], 6) for s in seeds]
            gap = round(b.mean - w.mean, 6)
            out.append(
                {
                    "claim": claim,
                    "suite": suite,
                    "shots": shots,
                    "seeds": seeds,
                    "better": b,
                    "worse": w,
                    "higher": sum(d > 0 for d in diffs),
                    "equal": sum(d == 0 for d in diffs),
                    "lower": sum(d < 0 for d in diffs),
                    "verdict": "agrees" if gap > 0 else "tie" if gap == 0 else "disagrees",
                }
            )
    return out
