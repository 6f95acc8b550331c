"""Selector validation accuracy on libero_object at 1 / 2 / 4 / 8 shots, image and sequence
variants, beside the paper's table (seil-method.md, "Trajectory selector").

Training demos: the first N scripted-expert demos of each task (official initial states, in order:
the same N a `seil demos --shots N` run would give). Validation: 2 further demos per task (20 in
all, as in the paper) from E_aug-perturbed initial states drawn with another seed. Both stores are
generated once (if missing) and reused. Prints a markdown table; every run also goes to --json.

    .venv/bin/python bench/selector.py --work /tmp/seil_bench/selector > selector.md
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

PAPER = {"image": {1: 57.0, 2: 61.0, 4: 63.5, 8: 85.0}, "sequence": {1: 53.0, 2: 56.0, 4: 54.5, 8: 74.5}}


def _demos(path: Path, shots: int, eaug: float, seed: int, workers: int) -> None:
    if path.exists():
        return
    from envs.demos import generate_demos
    from envs.eaug import EAug

    t0 = time.perf_counter()
    generate_demos("libero_object", shots, path, eaug=EAug(magnitude=eaug) if eaug else None, seed=seed,
                   workers=workers, progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"generated {path} in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/seil_bench/selector"), help="demos, selectors, results")
    ap.add_argument("--train", type=Path, help="store with >= max(shots) demos per task (default: WORK/train8.zarr)")
    ap.add_argument("--val", type=Path, help="held-out demos (default: WORK/val2.zarr, 2 per task, E_aug)")
    ap.add_argument("--shots", default="1,2,4,8")
    ap.add_argument("--variants", default="image,sequence")
    ap.add_argument("--epochs", type=int, default=80)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--seeds", default="0", help="comma-separated training seeds (mean reported)")
    ap.add_argument("--eaug", type=float, default=0.03, help="E_aug magnitude of the validation demos (m)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on a shared 2-core box)")
    ap.add_argument("--workers", type=int, default=1, help="simulator workers for demo generation")
    ap.add_argument("--json", type=Path, help="results file (default: WORK/results.json)")
    args = ap.parse_args()

    import torch

    from seil_core.selector import SelectorConfig, describe, train_selector
    from seil_core.store import TrajectoryStore, write_subset

    torch.set_num_threads(args.threads)
    shots = [int(s) for s in args.shots.split(",")]
    variants = args.variants.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    train_path = args.train or work / f"train{max(shots)}.zarr"
    val_path = args.val or work / "val2.zarr"
    if args.train is None:
        _demos(train_path, max(shots), 0.0, 0, args.workers)
    if args.val is None:
        _demos(val_path, 2, args.eaug, 7, args.workers)
    train = TrajectoryStore.open(train_path)
    lengths = [m.length for m in train.metas()]
    out_json = args.json or work / "results.json"
    results = json.loads(out_json.read_text()) if out_json.exists() else []
    done = {(r["variant"], r["shots"], r["seed"], r["epochs"], r["image_size"]) for r in results}

    for variant in variants:
        for n in shots:
            subset = work / f"train_{n}shot.zarr"
            if not subset.exists():
                per_task = {}
                for i, m in enumerate(train.metas()):
                    per_task.setdefault(m.task_index, []).append(i)
                short = {t: len(ix) for t, ix in per_task.items() if len(ix) < n}
                if short:
                    raise SystemExit(f"{train_path}: fewer than {n} demos for tasks {short}")
                write_subset(train, sorted(i for ix in per_task.values() for i in ix[:n]), subset)
            for seed in seeds:
                key = (variant, n, seed, args.epochs, args.image_size)
                if key in done:
                    continue
                config = SelectorConfig(variant=variant, epochs=args.epochs, image_size=args.image_size, seed=seed)
                d = describe(train_selector(subset, work / f"sel_{variant}_{n}shot_s{seed}", config, val_path=val_path))
                results.append({"variant": variant, "shots": n, "seed": seed, "epochs": args.epochs,
                                "image_size": args.image_size, "train_seconds": d["train_seconds"],
                                "train_accuracy": d["train_accuracy"], "val_accuracy": d["val_accuracy"],
                                "val_episodes": d["val_episodes"], "threads": args.threads})
                out_json.write_text(json.dumps(results, indent=2))
                print(f"{variant} {n}-shot seed {seed}: val {100 * d['val_accuracy']:.1f}% "
                      f"train {100 * d['train_accuracy']:.1f}% in {d['train_seconds']:.0f} s", file=sys.stderr, flush=True)

    def cell(variant: str, n: int, what: str) -> list[float]:
        return [r[what] for r in results if (r["variant"], r["shots"], r["epochs"], r["image_size"]) ==
                (variant, n, args.epochs, args.image_size) and r["seed"] in seeds]

    print(f"Selector validation accuracy, libero_object, {len(TrajectoryStore.open(val_path))} held-out demos "
          f"(E_aug {args.eaug} m), {args.epochs} epochs, {args.image_size} px, seeds {seeds}, "
          f"{args.threads} CPU thread(s); train demos {min(lengths)}-{max(lengths)} steps\n")
    print("| variant | shots | val acc % (ours) | paper % | train acc % | train time s |")
    print("|---|---|---|---|---|---|")
    for variant in variants:
        for n in shots:
            val, tr, sec = cell(variant, n, "val_accuracy"), cell(variant, n, "train_accuracy"), cell(variant, n, "train_seconds")
            if not val:
                continue
            spread = f" ({', '.join(f'{100 * v:.0f}' for v in val)})" if len(val) > 1 else ""
            print(f"| {variant} | {n} | {100 * sum(val) / len(val):.1f}{spread} | {PAPER[variant][n]} | "
                  f"{100 * sum(tr) / len(tr):.1f} | {sum(sec) / len(sec):.0f} |")


if __name__ == "__main__":
    main()
