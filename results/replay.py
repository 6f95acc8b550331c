"""How much the old protocol scored replay: the cpu-baseline sweep's two rows split by evaluation state.

    .venv/bin/python results/replay.py [--dir results/runs] [--sweep cpu-baseline] [--model base]

Row `baseline-official` takes its scripted demos from official initial states (the old protocol),
row `baseline` from fresh placements; both evaluate on the same official states 0-9 of every task,
with the same seeds. Per suite and shot count, the evaluation episodes (official view) are split
into those that start from a demo's own scene (a state that `baseline-official`'s manifest,
init_states.json, lists as a demo start) and the rest, and the two rows are compared on each part,
paired by episode: the mean over seeds of each seed's difference (old protocol minus held-out), its
95% interval by the hierarchical bootstrap of seil_core/stats.py (seeds, then episodes; widened to
Student's t over the seeds where that is wider), and the
verdict on "the old protocol scores higher". Rates: the pooled episodes with their 95% Wilson
interval. A thin command line over seil_core/stats.py; a run without its manifest is left out, with
a line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from seil_core.stats import pair_outcomes, paired_difference, verdict, wilson  # noqa: E402

RUNS = Path(__file__).resolve().parent / "runs"
OLD, NEW = "baseline-official", "baseline"


def eval_rows(run: Path, model: str) -> list[dict]:
    return json.loads((run / "round-000" / f"eval-{model}.json").read_text())["official"]["episodes"]


def demo_states(run: Path) -> set[tuple[int, int]]:
    """(task_index, init_state_index) of every demo that started from an official state."""
    manifest = json.loads((run / "init_states.json").read_text())
    return {
        (int(d["task_index"]), int(d["init_state_index"]))
        for episodes in manifest["demos"].values()
        for d in episodes
        if d.get("init_source") == "official"
    }


def rate(outcomes: list) -> str:
    k, n = int(sum(sum(o) for o in outcomes)), sum(len(o) for o in outcomes)
    if not n:
        return "-"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] (n={n})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, default=RUNS, help="folder holding the run folders (default: results/runs)")
    ap.add_argument("--sweep", default="cpu-baseline", help="the sweep whose runs are compared")
    ap.add_argument("--model", default="base", choices=["base", "ema"])
    args = ap.parse_args()
    cells: dict[tuple[str, int], dict[int, tuple[Path, Path]]] = {}
    for old in sorted(args.dir.glob(f"{args.sweep}-*-{OLD}-seed*")):
        new = old.with_name(old.name.replace(f"-{OLD}-", f"-{NEW}-"))
        if not new.is_dir():
            continue
        if not (old / "init_states.json").is_file():
            print(f"{old.name}: no init_states.json, left out", file=sys.stderr)
            continue
        suite, shots = old.name[len(args.sweep) + 1 :].split("-")[:2]
        seed = int(old.name.rsplit("seed", 1)[1])
        cells.setdefault((suite, int(shots.removesuffix("shot"))), {})[seed] = (old, new)
    print(f"{args.model} model, official view; rates in %, 95% intervals; difference: demos from evaluation")
    print("states (old protocol) minus demos from fresh placements, paired by episode")
    print()
    header = ["suite", "shots", "evaluation states", "old protocol", "held-out demos", "per seed: old / held-out"]
    header += ["difference, points [95% interval] (pairs, seeds)", "verdict"]
    print("| " + " | ".join(header) + " |")
    print("|---|---|---|---|---|---|---|---|")
    for (suite, shots), seeds in sorted(cells.items()):
        # each seed's demo starts and both rows' episodes, read once for the three parts
        loaded = {
            seed: (demo_states(old), eval_rows(old, args.model), eval_rows(new, args.model))
            for seed, (old, new) in sorted(seeds.items())
        }
        for part, keep in (
            ("the demos' own scenes", lambda e, demos: (e["task_index"], e["init_state_index"]) in demos),
            ("the other states", lambda e, demos: (e["task_index"], e["init_state_index"]) not in demos),
            ("all", lambda e, demos: True),
        ):
            pairs, per_seed = {}, []
            for seed, (demos, old_rows, new_rows) in loaded.items():
                a = [e for e in old_rows if keep(e, demos)]
                b = [e for e in new_rows if keep(e, demos)]
                pa, pb = pair_outcomes(a, b)
                if len(pa):
                    pairs[seed] = (pa, pb)
                    per_seed.append(f"{seed}: {100 * pa.mean():.1f} / {100 * pb.mean():.1f}")
            if not pairs:
                continue
            d = paired_difference(pairs)
            diff = f"{100 * d.mean:+.1f} [{100 * d.lo:+.1f}, {100 * d.hi:+.1f}] ({d.n_pairs}, {d.n_seeds})"
            if d.mcnemar_p is not None:
                diff += f", McNemar p {d.mcnemar_p:.3g}"
            old_rate = rate([p[0] for p in pairs.values()])
            new_rate = rate([p[1] for p in pairs.values()])
            row = [suite, str(shots), part, old_rate, new_rate, "; ".join(per_seed), diff, verdict(d.lo, d.hi)]
            print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
