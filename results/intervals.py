"""Success rates with their intervals and episode counts, and paired round-over-round differences,
from the committed per-episode evaluation records (results/runs/*/round-*/eval-<model>.json).

    .venv/bin/python results/intervals.py [--runs 'cpu-table1-*-seil-seed*'] [--dir results/runs]
        [--model base] [--view official] [--rounds 0,last]

A thin command line over seil_core/stats.py (the statistics `seil report` prints). Runs whose names
differ only in the seed are pooled. Each arm's rate comes with a 95% Wilson interval over its
episodes (lost episodes left out). Round 0 (the baseline) against the last round (SEIL) is paired
per seed by episode (the same initial state and E_aug offsets in both rounds; `--rounds A,B` pairs
round B with round A instead); the difference is the
mean over seeds of each seed's difference, with its 95% interval by a hierarchical bootstrap (seeds,
then episodes within them), widened to Student's t over the seeds where that is wider. Verdict on
"the last round is higher": agrees when the interval lies above 0, disagrees when below 0,
inconclusive otherwise. MDE: the smallest difference a two-sided 5% test detects with 80% power from
that many pairs at the worst-case discordance 0.5.
A seed whose rounds are not the same episodes is left out, with a line on stderr.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from seil_core.stats import minimum_detectable_difference, pair_outcomes, paired_difference, verdict, wilson  # noqa: E402

RUNS = Path(__file__).resolve().parent / "runs"


def episodes(run: Path, rnd: int, model: str, view: str) -> list[dict]:
    rec = json.loads((run / f"round-{rnd:03d}" / f"eval-{model}.json").read_text())
    return rec[view]["episodes"]


def rate(records: list[list[dict]]) -> str:
    kept = [e for rs in records for e in rs if not e.get("lost")]
    k, n = sum(bool(e["success"]) for e in kept), len(kept)
    if not n:
        return "- (0 ep.)"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] ({n} ep.)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="cpu-table1-*-seil-seed*", help="glob of run folders under results/runs")
    ap.add_argument("--dir", type=Path, default=RUNS, help="folder holding the run folders (default: results/runs)")
    ap.add_argument("--model", default="base", choices=["base", "ema"])
    ap.add_argument("--view", default="official", choices=["official", "perturbed"])
    ap.add_argument(
        "--rounds",
        default="0,last",
        help="the two rounds compared, earlier first: A,B (B may be 'last'; default 0,last: the baseline "
        "against the last round); a run without round B is left out, with a line on stderr",
    )
    args = ap.parse_args()
    first, _, second = args.rounds.partition(",")
    try:
        r_a, r_b = int(first), (None if second == "last" else int(second))
    except ValueError:
        ap.error(
            f"--rounds {args.rounds!r}: expected two rounds A,B (integers; B may be 'last'), such as 0,last or 1,2"
        )
    label_a, label_b = f"round {r_a}", ("last round" if r_b is None else f"round {r_b}")
    groups: dict[str, list[Path]] = {}
    for run in sorted(args.dir.glob(args.runs)):
        groups.setdefault(re.sub(r"-seed\d+$", "", run.name), []).append(run)
    print(f"{args.model} model, {args.view} view; rates in %, 95% intervals")
    print(f"| runs | seeds | {label_a} | {label_b} | paired difference (pairs) | MDE | verdict |")
    print("|---|---|---|---|---|---|---|")
    for name, runs in groups.items():
        before, after, pairs = [], [], {}
        for run in runs:
            match = re.search(r"-seed(\d+)$", run.name)
            seed = int(match.group(1)) if match else run.name
            last = max(int(p.name[6:]) for p in run.glob("round-*"))
            later = last if r_b is None else r_b
            if not (run / f"round-{later:03d}").is_dir() or not (run / f"round-{r_a:03d}").is_dir():
                print(f"{run.name}: has no round {r_a} or {later}, left out", file=sys.stderr)
                continue
            r0, rl = episodes(run, r_a, args.model, args.view), episodes(run, later, args.model, args.view)
            before.append(r0)
            after.append(rl)
            try:
                a, b = pair_outcomes(rl, r0)  # round B minus round A
            except ValueError as e:
                print(f"{run.name}: not paired: {e}", file=sys.stderr)
                continue
            if len(a):
                pairs[seed] = (a, b)
        if pairs:
            d = paired_difference(pairs)
            diff = f"{100 * d.mean:+.1f} [{100 * d.lo:+.1f}, {100 * d.hi:+.1f}] ({d.n_pairs})"
            mde = f"{100 * minimum_detectable_difference(d.n_pairs, d.n_seeds):.1f}"
            said = verdict(d.lo, d.hi)
        else:
            diff, mde, said = "- (0)", "-", "not paired"
        print(f"| {name} | {len(runs)} | {rate(before)} | {rate(after)} | {diff} | {mde} | {said} |")


if __name__ == "__main__":
    main()
