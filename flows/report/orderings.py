"""The paper's orderings among sweep rows (and Table I's SEIL > baseline), checked per suite, shots
and view on per-episode outcomes paired by episode, over the seeds both sides finished.

Each claim "X > Y" compares X's and Y's base-model evaluations episode by episode: per seed, the
episodes both evaluated from the identical (initial state, E_aug offsets) (`seil_core.stats.
pair_outcomes`), then the mean over seeds of each seed's difference X - Y with its 95% interval by
a hierarchical bootstrap (seeds, then the paired episodes within them), widened to Student's t
over the seeds' differences where that is wider (few seeds). The verdict is "agrees"
only when that interval lies above 0, "disagrees" when it lies below 0, "inconclusive" otherwise
(`seil_core.stats.verdict`). A seed without per-episode records on either side, or whose episodes
are not the same ones on both sides, is left out and named in the row's note; a claim with no
seed left is "not checked".
"""

from __future__ import annotations

from seil_core.stats import minimum_detectable_difference, pair_outcomes, paired_difference, verdict

from .episodes import episodes
from .runs import Run, Sweep
from .summary import LAST, VIEWS, run_sr
from .tables import settings, table1_row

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
    # the same with policy.retrain: finetune in both rows, and what fine-tuning does to SEIL itself
    ("SEIL > control, both fine-tuned", "seil-finetune", "control-finetune"),
    ("SEIL fine-tuned > SEIL from scratch", "seil-finetune", "seil"),
    ("ascending > descending", "ascending", "descending"),
    ("descending > uniform", "descending", "uniform"),
    ("ascending > uniform", "ascending", "uniform"),
    # not the paper's: how much demos started from evaluation states (the old protocol) inflate a
    # baseline, against demos from fresh placements (configs/sweeps/cpu-baseline.yaml)
    ("demos from evaluation states > from fresh placements", "baseline-official", "baseline"),
)
# Rows other than Table I's compared with their own round 0 (their last round against the baseline
# they started from, same runs): what a new training seed alone, more steps on the demos alone, and
# SEIL fine-tuned each do to round 0's policy (configs/sweeps/cpu-evolve.yaml).
ROUND0_CLAIMS = (
    ("control > baseline (new training seeds, same pool)", "control"),
    ("control fine-tuned > baseline (more steps, same pool)", "control-finetune"),
    ("SEIL fine-tuned > baseline", "seil-finetune"),
)
# Orderings between two rows at an intermediate round, checked where both rows went past it (their
# last round is later): SEIL's gain over the control is not only its last round's (issue 19: "at
# every round up to saturation"), and from scratch the two rounds have differed (seed 0: round 1
# 72, round 2 59). (claim, better row, worse row, round)
ROUND_CLAIMS = (
    ("SEIL > control at round 1", "seil", "control", 1),
    ("SEIL > control at round 1, both fine-tuned", "seil-finetune", "control-finetune", 1),
)
MODEL = "base"
NOT_CHECKED = "not checked"
# The MDE's reference discordance: two independent arms of equal rate discord in 2p(1-p) <= 1/2 of
# their pairs; arms on the same states discord less, arms that differ a lot more (p_d >= |difference|).
REFERENCE_DISCORDANCE = 0.5


def _finished(runs: list[Run]) -> dict[int, Run]:
    return {r.seed: r for r in runs if r.summary is not None}


def _measured(run: Run, view: str, round_: int | str) -> bool:
    return run_sr(run.summary, view, MODEL, round_) is not None


def check(
    claim: str, seeds: list[int], better: dict[int, Run], b_round, worse: dict[int, Run], w_round, view: str
) -> dict:
    """One claim in one view over `seeds` (finished on both sides): the paired difference better -
    worse (`seil_core.stats.PairedDifference` or None), its verdict, the MDE at the reference (0.5)
    and the observed discordance, and a note naming the seeds left out and why."""
    notes, records = [], {}
    for seed in seeds:
        sides = {
            "better": episodes(better[seed], view, MODEL, b_round),
            "worse": episodes(worse[seed], view, MODEL, w_round),
        }
        missing = [f"{side} side {e.why}" for side, e in sides.items() if e.records is None]
        if missing:
            notes.append(f"seed {seed}: " + "; ".join(missing))
            continue
        try:
            pair = pair_outcomes(sides["better"].records, sides["worse"].records)
        except ValueError as e:
            notes.append(f"seed {seed} not paired: {e}")
            continue
        if not len(pair[0]):
            notes.append(f"seed {seed}: no episode measured on both sides")
            continue
        records[seed] = pair
    out = {"claim": claim, "view": view, "seeds": sorted(records), "diff": None, "note": "; ".join(notes)}
    if not records:
        return {**out, "verdict": NOT_CHECKED, "mde_ref": None, "mde_observed": None}
    d = paired_difference(records)
    return {
        **out,
        "diff": d,
        "verdict": verdict(d.lo, d.hi, "higher"),
        "mde_ref": minimum_detectable_difference(d.n_pairs, d.n_seeds, REFERENCE_DISCORDANCE),
        # no discordant pair: no estimate of the discordance (an MDE of 0 would claim too much)
        "mde_observed": minimum_detectable_difference(d.n_pairs, d.n_seeds, d.discordance) if d.discordance else None,
    }


def orderings(sweep: Sweep) -> list[dict]:
    """The paper's orderings this sweep can check, per suite and shots, base model: the official
    view, and the perturbed view where both sides measured it. Each entry: claim, suite, shots,
    view, seeds (those paired), diff (`PairedDifference` of claimed-better minus claimed-worse, or
    None), verdict (agrees / inconclusive / disagrees, or "not checked"), mde_ref and
    mde_observed (`minimum_detectable_difference` at discordance 0.5 and at the observed one,
    None where no pair discords; no seed spread), note (seeds left out and why)."""
    out = []
    t1 = table1_row(sweep)
    for (suite, shots), rows in settings(sweep).items():
        claims = []
        # a row of round 0 only (a baseline sweep) has no SEIL round to compare with its round 0
        if t1 in rows and any(len(r.summary.get("rounds", [])) > 1 for r in _finished(rows[t1]).values()):
            runs = _finished(rows[t1])
            label = "SEIL > baseline" + (f" (row `{t1}`)" if len(rows) > 1 else "")
            claims.append((label, runs, LAST, runs, 0))
        for label, row in ROUND0_CLAIMS:
            runs = _finished(rows.get(row, []))
            if row != t1 and any(len(r.summary.get("rounds", [])) > 1 for r in runs.values()):
                claims.append((label, runs, LAST, runs, 0))
        claims += [
            (claim, _finished(rows[better]), LAST, _finished(rows[worse]), LAST)
            for claim, better, worse in ORDERINGS
            if better in rows and worse in rows
        ]
        for claim, better, worse, k in ROUND_CLAIMS:
            sides = [_finished(rows.get(better, [])), _finished(rows.get(worse, []))]
            past = [{s for s, r in side.items() if len(r.summary.get("rounds", [])) > k + 1} for side in sides]
            if past[0] & past[1]:
                claims.append((claim, {s: sides[0][s] for s in past[0]}, k, {s: sides[1][s] for s in past[1]}, k))
        for claim, better, b_round, worse, w_round in claims:
            seeds = sorted(better.keys() & worse.keys())
            if not seeds:
                continue
            for view in VIEWS:
                both = [s for s in seeds if _measured(better[s], view, b_round) and _measured(worse[s], view, w_round)]
                if view == "official" or both:
                    found = check(claim, seeds if view == "official" else both, better, b_round, worse, w_round, view)
                    out.append({"suite": suite, "shots": shots, **found})
    return out
