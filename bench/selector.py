"""Selector validation accuracy on libero_object at 1 / 2 / 4 / 8 shots, image and sequence
variants, beside the paper's table (the paper, "Trajectory selector").

Demos: scripted-expert demos from the official initial states, in order (`seil demos --shots 10`):
the first N of each task train the N-shot selector (the same N demos `seil demos --shots N` would
give); the last 2 of each task (20 in all, as in the paper's validation set) come from initial
states no training set uses and are the validation set. `--val STORE` adds a second validation
set (e.g. E_aug-perturbed demos). Stores are generated once (if missing) and reused; finished runs
are kept in --json and skipped when the script is run again. Prints a markdown table.

    .venv/bin/python bench/selector.py --work /tmp/seil_bench/selector > selector.md
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

PAPER = {"image": {1: 57.0, 2: 61.0, 4: 63.5, 8: 85.0}, "sequence": {1: 53.0, 2: 56.0, 4: 54.5, 8: 74.5}}


def _generate(path: Path, shots: int, workers: int) -> None:
    from seil_core.demos import generate_demos

    t0 = time.perf_counter()
    generate_demos(
        "libero_object", shots, path, workers=workers, progress=lambda m: print(m, file=sys.stderr, flush=True)
    )
    print(f"generated {path} in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/seil_bench/selector"), help="demos, selectors, results")
    ap.add_argument("--demos", type=Path, help="expert demos, >= max(shots) + 2 per task (default: WORK/demos10.zarr)")
    ap.add_argument("--val", type=Path, help="a second validation store (e.g. E_aug demos)")
    ap.add_argument("--shots", default="1,2,4,8")
    ap.add_argument("--variants", default="image,sequence")
    ap.add_argument("--epochs", type=int, default=80)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--seeds", default="0", help="comma-separated training seeds (mean reported)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on a shared 2-core box)")
    ap.add_argument("--workers", type=int, default=1, help="simulator workers for demo generation")
    ap.add_argument("--json", type=Path, help="results file (default: WORK/results.json)")
    args = ap.parse_args()

    import torch

    from seil_core.selector import SelectorConfig, accuracy, describe, train_selector
    from seil_core.store import TrajectoryStore, write_subset

    torch.set_num_threads(args.threads)
    shots = [int(s) for s in args.shots.split(",")]
    variants = args.variants.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    demos_path = args.demos or work / f"demos{max(shots) + 2}.zarr"
    if not demos_path.exists():
        _generate(demos_path, max(shots) + 2, args.workers)
    demos = TrajectoryStore.open(demos_path)
    per_task: dict[int, list[int]] = {}
    for i, m in enumerate(demos.metas()):
        per_task.setdefault(m.task_index, []).append(i)
    short = {t: len(ix) for t, ix in per_task.items() if len(ix) < max(shots) + 2}
    if short:
        raise SystemExit(f"{demos_path}: fewer than {max(shots) + 2} demos for tasks {short}")
    val_path = work / "val_heldout.zarr"
    if not val_path.exists():
        write_subset(demos, sorted(i for ix in per_task.values() for i in ix[-2:]), val_path)
    val_states = sorted({m.init_state_index for m in TrajectoryStore.open(val_path).metas()})
    out_json = args.json or work / "results.json"
    results = json.loads(out_json.read_text()) if out_json.exists() else []
    done = {(r["variant"], r["shots"], r["seed"], r["epochs"], r["image_size"]) for r in results}

    if args.val:  # runs finished before this second validation set was given: score their saved selectors
        for r in results:
            if r.get("val2") != str(args.val):
                sel = work / f"sel_{r['variant']}_{r['shots']}shot_s{r['seed']}"
                config = describe(sel)["config"] if (sel / "selector.json").exists() else {}
                if (config.get("epochs"), config.get("image_size")) == (r["epochs"], r["image_size"]):
                    r["val2_accuracy"], r["val2"] = accuracy(sel, args.val), str(args.val)
        out_json.write_text(json.dumps(results, indent=2))

    for variant in variants:
        for n in shots:
            subset = work / f"train_{n}shot.zarr"
            if not subset.exists():
                write_subset(demos, sorted(i for ix in per_task.values() for i in ix[:n]), subset)
            for seed in seeds:
                key = (variant, n, seed, args.epochs, args.image_size)
                if key in done:
                    continue
                config = SelectorConfig(variant=variant, epochs=args.epochs, image_size=args.image_size, seed=seed)
                out = train_selector(subset, work / f"sel_{variant}_{n}shot_s{seed}", config, val_path=val_path)
                d = describe(out)
                results.append(
                    {
                        "variant": variant,
                        "shots": n,
                        "seed": seed,
                        "epochs": args.epochs,
                        "image_size": args.image_size,
                        "train_seconds": d["train_seconds"],
                        "train_accuracy": d["train_accuracy"],
                        "val_accuracy": d["val_accuracy"],
                        "val_episodes": d["val_episodes"],
                        "threads": args.threads,
                        "val2_accuracy": accuracy(out, args.val) if args.val else None,
                        "val2": str(args.val) if args.val else None,
                    }
                )
                out_json.write_text(json.dumps(results, indent=2))
                print(
                    f"{variant} {n}-shot seed {seed}: val {100 * d['val_accuracy']:.1f}% "
                    f"train {100 * d['train_accuracy']:.1f}% in {d['train_seconds']:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )

    def cell(variant: str, n: int, what: str) -> list[float]:
        return [
            r[what]
            for r in results
            if (r["variant"], r["shots"], r["epochs"], r["image_size"]) == (variant, n, args.epochs, args.image_size)
            and r["seed"] in seeds
            and r.get(what) is not None
        ]

    def pct(values: list[float]) -> str:
        if not values:
            return "-"
        spread = f" ({', '.join(f'{100 * v:.0f}' for v in values)})" if len(values) > 1 else ""
        return f"{100 * sum(values) / len(values):.1f}{spread}"

    lengths = [m.length for m in demos.metas()]
    print(
        f"Selector validation accuracy on libero_object: {len(TrajectoryStore.open(val_path))} held-out scripted "
        f"demos (official initial states {val_states}, unused in training); {args.epochs} epochs, "
        f"{args.image_size} px, seeds {seeds}, {args.threads} CPU thread(s); demos {min(lengths)}-{max(lengths)} "
        f"steps.{f' Second validation set: {args.val}.' if args.val else ''}\n"
    )
    extra = f"| {args.val.name} % " if args.val else ""
    print(f"| variant | shots | val acc % (ours) {extra}| paper % | train acc % | train time s |")
    print("|---|---|---|---|---|---|" + ("---|" if args.val else ""))
    for variant in variants:
        for n in shots:
            if not cell(variant, n, "val_accuracy"):
                continue
            sec = cell(variant, n, "train_seconds")
            second = f" | {pct(cell(variant, n, 'val2_accuracy'))}" if args.val else ""
            print(
                f"| {variant} | {n} | {pct(cell(variant, n, 'val_accuracy'))}{second} | {PAPER[variant][n]} | "
                f"{pct(cell(variant, n, 'train_accuracy'))} | {sum(sec) / len(sec):.0f} |"
            )


if __name__ == "__main__":
    main()
