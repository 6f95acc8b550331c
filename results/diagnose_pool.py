"""Issue 19: is the grown pool worth more than the demos, once the training seed is averaged out?

A row minus another row at one run seed carries two draws of the training seed, each about 6 points
of spread beyond the binomial noise (Diagnosis 3), as large as the 10 points the issue asks for. This
script measures the pool itself: SEIL's round-R pool (the `seil` row's `round-(R-1)/pool.zarr`: the
demos plus what rounds 0..R-1 harvested) and the run's demos (`demos.zarr`, what the control trains
on every round) are each trained from scratch K times, with the same K training seeds for both
arms, and every policy's base model is evaluated on the run's official-view episodes. The pool's
value is the mean over the K draws of (pool - demos), paired by episode, with a bootstrap over draws
then episodes (`seil_core.stats.paired_difference`, the draws in the place of seeds; widened to
Student's t over the draws where that is wider; conditional on the seed's demos and pool); over several
run seeds, a bootstrap over seeds, then draws, then episodes (`paired_difference_nested`: a seed's
demo set and harvest are shared by its draws, so its draws are not counted as independent seeds).

Draw 0 uses the run's own training seed for round R (`cfg.seed + R`, flows/stages.py train_body): its
pool arm is the `seil` row's round R and its demos arm the `control` row's (from scratch), so where
those runs are under artifacts/ (made on this machine: training repeats bit for bit on one machine,
not across machines), their checkpoints and evaluations are used as they are. Draws j >= 1 use
training seed cfg.seed + R + 1000 j. Steps: the run's (`PolicySection.steps_for` of each arm's pool).

    .venv/bin/python results/diagnose_pool.py --suite libero_spatial --shots 2 --seeds 0 [--round 2] [--draws 4]

Needs the `seil` row of each seed under artifacts/runs/ (`bash results/run.sh` makes it; a run only
committed under results/ has no pool on this machine: `--make-runs` re-makes it from its committed
config, `seil evolve --config results/runs/<run>/config.yaml --name <run>`, a new draw of the row on
this machine; re-running the command resumes both the row and the draws). Once every arm of a seed
is evaluated, its table is re-made from the committed records alone (the evaluations, sizes.json and
the committed run config): no store is read. Writes
results/diagnose/pool/<suite>-<shots>shot-round<R>/seedS/{pool,demos}-drawJ/eval-base.json and
table.md there; an arm whose evaluation exists is not re-run. Checkpoints go under
artifacts/diagnose/pool/ (not committed).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from fractions import Fraction
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ART = ROOT / "artifacts"


def run_name(sweep: str, suite: str, shots: int, row: str, seed: int) -> str:
    return f"{sweep}-{suite}-{shots}shot-{row}-seed{seed}"


def _finished(path: Path) -> bool:
    from seil_core.store import open_finished

    try:
        open_finished(str(path))
    except Exception:  # absent, unfinished or damaged
        return False
    return True


def make_run(name: str) -> None:
    """`seil evolve` on the committed config of run `name` (resumes a run cut off before)."""
    import subprocess

    config = ROOT / "results" / "runs" / name / "config.yaml"
    if not config.exists():
        sys.exit(f"--make-runs: {config} does not exist; expected a committed run of that name")
    cmd = [str(ROOT / ".venv" / "bin" / "seil"), "evolve", "--config", str(config), "--name", name]
    print("making", name, ":", " ".join(cmd), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sweep", default="cpu-evolve")
    ap.add_argument("--suite", default="libero_object")
    ap.add_argument("--shots", type=int, default=1)
    ap.add_argument("--seeds", default="0", help="run seeds whose `seil` row is under artifacts/runs/")
    ap.add_argument("--round", type=int, default=2, help="R: the pool round R trains on (R >= 1)")
    ap.add_argument("--draws", type=int, default=4, help="K: training seeds per arm")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--make-runs",
        action="store_true",
        help="make (or resume) a seed's `seil` row under artifacts/runs/ from its committed config first",
    )
    ap.add_argument(
        "--check",
        action="store_true",
        help="re-make the table from the committed records and fail if it differs from table.md (writes nothing)",
    )
    args = ap.parse_args()
    if args.round < 1 or args.draws < 1:
        sys.exit(f"--round {args.round} --draws {args.draws}: expected a round >= 1 and at least one draw")

    from diagnose_common import evaluate_like_run, rate_text, train_like_run, write_table

    from seil_core.config import RunConfig
    from seil_core.stats import (
        pair_outcomes,
        paired_difference,
        paired_difference_nested,
        rate_summary_from_counts,
        verdict,
    )
    from seil_core.store import open_finished

    R, K = args.round, args.draws
    cell = f"{args.suite}-{args.shots}shot-round{R}"
    out_root = ROOT / "results" / "diagnose" / "pool" / cell
    seeds = [int(s) for s in args.seeds.split(",") if s]
    arms: dict[int, dict[str, dict[int, list[dict]]]] = {}
    sources: dict[tuple[int, str, int], str] = {}
    sizes: dict[tuple[int, str], int] = {}
    cfgs: dict[int, RunConfig] = {}
    for seed in seeds:
        seil = ART / "runs" / run_name(args.sweep, args.suite, args.shots, "seil", seed)
        control = ART / "runs" / run_name(args.sweep, args.suite, args.shots, "control", seed)
        pools = {"pool": seil / f"round-{R - 1:03d}" / "pool.zarr", "demos": seil / "demos.zarr"}
        seed_dir = out_root / f"seed{seed}"
        outs = {(arm, j): seed_dir / f"{arm}-draw{j}" / "eval-base.json" for arm in pools for j in range(K)}
        sizes_file = seed_dir / "sizes.json"  # each arm's pool size, so that the table needs no store
        if sizes_file.exists() and all(out.exists() for out in outs.values()):
            # every arm is evaluated: the table is re-made from the committed records alone
            sizes.update({(seed, arm): n for arm, n in json.loads(sizes_file.read_text()).items()})
            committed = ROOT / "results" / "runs" / seil.name
            cfgs[seed] = RunConfig.from_yaml((committed if committed.exists() else seil) / "config.yaml")
        elif args.check:
            missing = [str(out.relative_to(ROOT)) for out in [sizes_file, *outs.values()] if not out.exists()]
            sys.exit(f"--check: seed {seed} is not finished (missing {', '.join(missing)}); nothing to check")
        else:
            if args.make_runs and not (seil / "summary.json").exists():
                make_run(seil.name)
            for arm, path in pools.items():
                if not _finished(path):
                    sys.exit(
                        f"{path}: missing or unfinished; the {arm} arm of seed {seed} needs the `seil` row's "
                        f"run under artifacts/runs/ up to round {R - 1} (--make-runs, bash results/run.sh, or "
                        "seil evolve --config results/runs/<run>/config.yaml --name <run>)"
                    )
                sizes[seed, arm] = len(open_finished(str(path)))
            seed_dir.mkdir(parents=True, exist_ok=True)
            sizes_file.write_text(json.dumps({arm: sizes[seed, arm] for arm in pools}) + "\n")
            cfgs[seed] = cfg = RunConfig.from_yaml(seil / "config.yaml")
            made = {"pool": seil, "demos": control}  # draw 0 of each arm is this row's round R
            for arm, path in pools.items():
                for j in [*range(1, K), 0]:  # draw 0 last: the runs may still be making it
                    out = outs[arm, j]
                    run_eval = made[arm] / f"round-{R:03d}" / "eval-base.json"
                    if not out.exists() and j == 0 and run_eval.exists():
                        out.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copy2(run_eval, out)
                        (out.parent / "source.txt").write_text(f"{run_eval.relative_to(ROOT)}\n")
                    if not out.exists():
                        steps = cfg.policy.steps_for(sizes[seed, arm])
                        ckpt = train_like_run(
                            cfg,
                            path,
                            ART / "diagnose" / "pool" / cell / f"seed{seed}" / f"{arm}-draw{j}",
                            seed=cfg.seed + R + 1000 * j,
                            steps=steps,
                        )
                        r = evaluate_like_run(cfg, ckpt, workers=args.workers)
                        print(f"seed {seed} {arm} draw {j}: {r['mean_success_rate']:.1%}", flush=True)
                        out.parent.mkdir(parents=True, exist_ok=True)
                        out.write_text(json.dumps({"official": r}, indent=1))
        for (arm, j), out in outs.items():
            src = out.parent / "source.txt"
            sources[seed, arm, j] = src.read_text().strip() if src.exists() else "this script"
            arms.setdefault(seed, {}).setdefault(arm, {})[j] = json.loads(out.read_text())["official"]["episodes"]

    def interval(pairs) -> str:
        d = paired_difference(pairs)
        return f"{100 * d.mean:+.1f} [{100 * d.lo:+.1f}, {100 * d.hi:+.1f}], {verdict(d.lo, d.hi)}"

    lines = [
        f"{args.sweep} {args.suite} {args.shots} shot(s), the pool round {R} trains on: SEIL's (`seil` row,",
        f"round-{R - 1:03d}/pool.zarr) against the demos, each trained from scratch with {K} training seeds",
        "(draw j: the run's round seed + 1000 j; draw 0 is the runs' own round, where made here); base model,",
        "official view, the run's episodes. Differences pool - demos paired by episode; 95% bootstrap",
        "interval over draws, then episodes, widened to Student's t over the draws where that is wider;",
        "a seed's interval is conditional on that seed's demos and pool.",
        "",
        "| run seed | draw | training seed | pool (episodes) | demos (episodes) | pool [95% Wilson] "
        "| demos [95% Wilson] | pool - demos | source |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for seed in seeds:
        cfg = cfgs[seed]
        for j in range(K):
            p, d = arms[seed]["pool"][j], arms[seed]["demos"][j]
            src = "; ".join(dict.fromkeys(sources[seed, a, j] for a in ("pool", "demos")))
            lines.append(
                f"| {seed} | {j} | {cfg.seed + R + 1000 * j} | {sizes[seed, 'pool']} | {sizes[seed, 'demos']} | "
                f"{rate_text(p)} | {rate_text(d)} | {interval({0: pair_outcomes(p, d)})} | {src} |"
            )
    lines += ["", f"Over the {K} draws (mean of the draws' differences):", ""]
    for seed in seeds:
        pairs = {j: pair_outcomes(arms[seed]["pool"][j], arms[seed]["demos"][j]) for j in range(K)}
        n = sum(len(p[0]) for p in pairs.values())
        # over the paired episodes (a lost episode is in neither arm's rate, as in the difference), exact
        # (Fraction), so the printed mean does not hang on the order of a float sum
        mean = {
            a: float(sum(Fraction(int(p[i].sum()), len(p[i])) for p in pairs.values()) / K)
            for i, a in enumerate(("pool", "demos"))
        }

        def arm_rate(a: str, pairs=pairs, mean=mean) -> str:
            """The arm's mean over its draws, with its 95% interval over the draws (then episodes)."""
            i = ("pool", "demos").index(a)
            r = rate_summary_from_counts({j: (int(p[i].sum()), len(p[i])) for j, p in pairs.items()})
            lo, hi = (r.lo, r.hi) if r.seed_lo is None else (r.seed_lo, r.seed_hi)
            return f"{100 * mean[a]:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"

        lines.append(
            f"- seed {seed}: pool {arm_rate('pool')}, demos {arm_rate('demos')} (mean of {K} draws, "
            f"{n} episodes each); "
            f"pool - demos {interval(pairs)} ({n} pairs, {K} draws)"
        )
    if len(seeds) > 1:
        nested = {s: {j: pair_outcomes(arms[s]["pool"][j], arms[s]["demos"][j]) for j in range(K)} for s in seeds}
        d = paired_difference_nested(nested)
        lines.append(
            f"- all seeds: pool - demos {100 * d.mean:+.1f} [{100 * d.lo:+.1f}, {100 * d.hi:+.1f}], "
            f"{verdict(d.lo, d.hi)} ({d.n_pairs} pairs, {len(seeds)} seeds x {K} draws; the bootstrap draws "
            "seeds, then draws within a seed, then episodes, widened to Student's t over the seeds' means "
            "where that is wider)"
        )
    write_table(out_root, lines, check=args.check)


if __name__ == "__main__":
    main()
