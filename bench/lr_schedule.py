"""Constant vs cosine lr for a SEIL round's retraining: does the round-1 base model still drop?

Takes a finished run (round 0 + round 1), retrains its round-1 policy on the same pool
(round-000/pool.zarr) with the same seed and steps but the other lr schedule, and evaluates both
checkpoints on the official initial states with more episodes per task than a CPU sweep uses.

    .venv/bin/python bench/lr_schedule.py RUN_DIR [--episodes 5] [--models base] [--workers 1]

Measured (issue 7; run made at a constant 1e-3, libero_object 2 shots seed 1, whose round-1 base
model fell 85% -> 50% on 20 episodes while its EMA copy held 85%): 50 official episodes, base model,
constant 44.0%, cosine 66-68%. Prints one line per checkpoint and model; --out keeps the JSON.
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)
import yaml  # noqa: E402

from seil_core.config import RunConfig  # noqa: E402
from seil_core.evaluate import evaluate  # noqa: E402
from seil_core.policy import read_checkpoint  # noqa: E402
from seil_core.train import train  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path, help="a run folder with config.yaml, round-000/pool.zarr, round-001/policy/")
    ap.add_argument("--episodes", type=int, default=5, help="official initial states per task (default 5)")
    ap.add_argument("--models", nargs="+", default=["base"], choices=["base", "ema"])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench/out/lr_schedule"))
    args = ap.parse_args()
    cfg = RunConfig.model_validate(yaml.safe_load((args.run_dir / "config.yaml").read_text()))
    steps = cfg.policy.train_steps
    own = args.run_dir / "round-001" / "policy" / f"checkpoint-{steps}.pt"
    if not own.exists():
        sys.exit(f"error: {own} missing: {args.run_dir} has no finished round 1")
    schedule = read_checkpoint(own)["config"].get("lr_schedule", "constant")
    other = "cosine" if schedule == "constant" else "constant"
    out = args.out / args.run_dir.name
    t0 = time.time()
    retrained = train(
        args.run_dir / "round-000" / "pool.zarr",
        out / other,
        preset=cfg.policy.preset,
        steps=steps,
        seed=cfg.seed + 1,
        resume=True,
        progress=True,
        threads=1,
        overrides={"obs_mode": cfg.obs, **cfg.policy.overrides(), "lr_schedule": other},
    )
    print(f"retrained with {other} lr in {time.time() - t0:.0f} s: {retrained}", flush=True)
    results = {}
    for name, ckpt in [(schedule, own), (other, retrained)]:
        for model in args.models:
            t0 = time.time()
            r = evaluate(
                ckpt,
                cfg.suite,
                ema=model == "ema",
                tasks=cfg.tasks,
                episodes=args.episodes,
                workers=args.workers,
                seed=cfg.seed,
                horizon=cfg.horizon,
            )
            results[f"{name} {model}"] = {
                "success_rate": r["mean_success_rate"],
                "per_task": [t["success_rate"] for t in r["tasks"]],
                "checkpoint": str(ckpt),
            }
            print(
                f"{name:>8} lr, {model}: SR {100 * r['mean_success_rate']:.1f}% over "
                f"{sum(t['episodes'] for t in r['tasks'])} episodes "
                f"({time.time() - t0:.0f} s)",
                flush=True,
            )
            out.mkdir(parents=True, exist_ok=True)
            (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
