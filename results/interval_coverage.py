"""How often a nominal 95% interval of seil_core/stats.py covers the true difference, by simulation.

The committed comparisons rest on 1-5 run seeds. A percentile bootstrap over so few seeds can only
reshuffle the seeds it has, so it is too narrow; since 2026-12-25 `paired_difference` and
`paired_difference_nested` widen it to Student's t over the seeds' means where that is wider. This
script measures both: S seeds, each with a true difference delta + N(0, seed_sd), J training draws
per seed, each adding N(0, draw_sd), and n paired episodes per draw (arm b succeeds with p_b, arm a
with p_b + the draw's difference); `--shared` of the episodes are equally hard for both arms (one
uniform draw decides both), so the pairs discord less, as arms on the same initial states do; the
target is delta, the mean over the population of seeds. Reports the share of `--reps` simulated
experiments whose interval covers delta, for the bootstrap's own interval (`boot`) and the interval
the statistics report (`reported`).

    .venv/bin/python results/interval_coverage.py [--reps 300] [--n-boot 400] [--seeds 2,3,5]
        [--draws 1,4] [--shared 0.6]

About 10 s on one core at the defaults. Deterministic given --rng.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from seil_core.stats import paired_difference, paired_difference_nested  # noqa: E402


def simulate(
    rng, seeds: int, draws: int, n: int, delta: float, seed_sd: float, draw_sd: float, p_b: float, shared: float
):
    data = {}
    for s in range(seeds):
        d_s = delta + rng.normal(0, seed_sd)
        data[s] = {}
        for j in range(draws):
            d = float(np.clip(d_s + rng.normal(0, draw_sd), -p_b, 1 - p_b))
            u_b = rng.random(n)
            # a `shared` share of episodes is as hard for both arms (the same uniform): paired arms
            # on the same initial states discord less than independent ones
            u_a = np.where(rng.random(n) < shared, u_b, rng.random(n))
            data[s][j] = (u_a < p_b + d, u_b < p_b)
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=300, help="simulated experiments per cell")
    ap.add_argument("--n-boot", type=int, default=400, help="bootstrap resamples per interval")
    ap.add_argument("--seeds", default="2,3,5", help="run seeds per experiment (comma-separated)")
    ap.add_argument("--draws", default="1,4", help="training draws per seed (1: the report's case)")
    ap.add_argument("--pairs", type=int, default=100, help="paired episodes per draw")
    ap.add_argument("--delta", type=float, default=0.10, help="the true mean difference")
    ap.add_argument("--seed-sd", type=float, default=0.06, help="spread of the true difference between seeds")
    ap.add_argument("--draw-sd", type=float, default=0.05, help="spread added by a training draw")
    ap.add_argument("--p-b", type=float, default=0.4, help="arm b's success rate")
    ap.add_argument(
        "--shared", type=float, default=0.0, help="share of episodes equally hard for both arms (0: independent)"
    )
    ap.add_argument("--rng", type=int, default=0)
    args = ap.parse_args()
    if args.reps < 1 or args.n_boot < 10:
        sys.exit(f"--reps {args.reps} --n-boot {args.n_boot}: expected at least 1 and 10")
    rng = np.random.default_rng(args.rng)
    print(
        f"delta {args.delta}, seed_sd {args.seed_sd}, draw_sd {args.draw_sd}, p_b {args.p_b}, shared {args.shared}, "
        f"{args.pairs} pairs per draw, {args.reps} experiments per cell, {args.n_boot} resamples"
    )
    print("| seeds | draws | boot coverage | reported coverage | reported mean width, points |")
    print("|---|---|---|---|---|")
    for S in (int(x) for x in args.seeds.split(",")):
        for J in (int(x) for x in args.draws.split(",")):
            boot = rep = 0
            width = 0.0
            for r in range(args.reps):
                data = simulate(rng, S, J, args.pairs, args.delta, args.seed_sd, args.draw_sd, args.p_b, args.shared)
                if J == 1:
                    d = paired_difference({s: v[0] for s, v in data.items()}, n_boot=args.n_boot, rng_seed=r)
                else:
                    d = paired_difference_nested(data, n_boot=args.n_boot, rng_seed=r)
                boot += d.boot[0] <= args.delta <= d.boot[1]
                rep += d.lo <= args.delta <= d.hi
                width += d.hi - d.lo
            print(f"| {S} | {J} | {boot / args.reps:.2f} | {rep / args.reps:.2f} | {100 * width / args.reps:.1f} |")


if __name__ == "__main__":
    main()
