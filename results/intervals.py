"""Success rates with their intervals and episode counts, and paired round-over-round differences,
from the committed per-episode evaluation records (results/runs/*/round-*/eval-<model>.json).

    .venv/bin/python results/intervals.py [--runs 'cpu-table1-*-seil-seed*'] [--dir results/runs]
        [--model base] [--view official]

Runs whose names differ only in the seed are pooled. Each arm's rate comes with a 95% Wilson
interval over its episodes. Round 0 (the baseline) against the last round (SEIL) is paired per
(seed, task, episode): the same initial state in both rounds. The difference comes with a 95%
interval: normal approximation on the per-pair differences (-1, 0, +1). "inconclusive" is printed
when that interval contains 0.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

RUNS = Path(__file__).resolve().parent / "runs"
Z = 1.959964


def wilson(k: int, n: int) -> tuple[float, float]:
    """95% Wilson score interval of k successes in n episodes."""
    p = k / n
    centre = (p + Z * Z / (2 * n)) / (1 + Z * Z / n)
    half = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / (1 + Z * Z / n)
    return centre - half, centre + half


def outcomes(run: Path, rnd: int, model: str, view: str) -> dict[tuple[int, int], bool]:
    rec = json.loads((run / f"round-{rnd:03d}" / f"eval-{model}.json").read_text())
    return {(e["task_index"], e["episode"]): bool(e["success"]) for e in rec[view]["episodes"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="cpu-table1-*-seil-seed*", help="glob of run folders under results/runs")
    ap.add_argument("--dir", type=Path, default=RUNS, help="folder holding the run folders (default: results/runs)")
    ap.add_argument("--model", default="base", choices=["base", "ema"])
    ap.add_argument("--view", default="official", choices=["official", "perturbed"])
    args = ap.parse_args()
    groups: dict[str, list[Path]] = {}
    for run in sorted(args.dir.glob(args.runs)):
        groups.setdefault(re.sub(r"-seed\d+$", "", run.name), []).append(run)
    print(f"{args.model} model, {args.view} view; rates in %, 95% intervals")
    print("| runs | seeds | round 0 | last round | paired difference (pairs) | verdict |")
    print("|---|---|---|---|---|---|")
    for name, runs in groups.items():
        before, after = [], []
        for run in runs:
            last = max(int(p.name[6:]) for p in run.glob("round-*"))
            r0, rl = outcomes(run, 0, args.model, args.view), outcomes(run, last, args.model, args.view)
            for key in sorted(r0.keys() & rl.keys()):
                before.append(r0[key])
                after.append(rl[key])
        n = len(before)
        d = [int(a) - int(b) for b, a in zip(before, after)]  # last round minus round 0
        mean = sum(d) / n
        sd = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1)) if n > 1 else 0.0
        lo, hi = mean - Z * sd / math.sqrt(n), mean + Z * sd / math.sqrt(n)

        def rate(xs: list[bool]) -> str:
            w = wilson(sum(xs), len(xs))
            return f"{100 * sum(xs) / len(xs):.1f} [{100 * w[0]:.1f}, {100 * w[1]:.1f}] ({len(xs)} ep.)"

        verdict = "inconclusive" if lo <= 0 <= hi else ("higher" if lo > 0 else "lower")
        print(
            f"| {name} | {len(runs)} | {rate(before)} | {rate(after)} | "
            f"{100 * mean:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] ({n}) | {verdict} |"
        )


if __name__ == "__main__":
    main()
