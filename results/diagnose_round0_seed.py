"""Issue 19: is round 0's policy special? The from-scratch control (the 10 demos retrained with the
training seed `seed + round`) fell below its round 0 in all 8 rounds recorded on libero_object
at 1 shot (before the arm fix 75 -> 54 -> 50 and 60 -> 57 -> 51; after it 64 -> 52 -> 46 and
44 -> 41 -> 43). Round 0 trains the same demos with the training seed equal to the run seed, which
also drew the demos' placements and seeds the evaluation. If round 0's seed were an ordinary draw,
other training seeds on the same demos would score about as often above it as below.

For each run seed S (cpu-evolve libero_object 1 shot, after the arm fix): retrain the run's demos
(`demos.zarr`, round 0's pool) from scratch with the run's policy section, one thread, and the
training seeds below; evaluate the base model on the run's 100 official-view episodes (states 0-9
of each task), paired episode by episode with round 0 (seil_core.stats.paired_difference).

    .venv/bin/python results/diagnose_round0_seed.py [--seeds 0,1] [--train-seeds 1000,2000,3000]

Arm `reproduce` (training seed S) must give round 0's committed weights bit for bit: it checks that
this script trains what the run's stage trained. Writes results/diagnose/round0_seed/seedS/tT/
eval-base.json and table.md; an arm whose evaluation exists is not re-run. Checkpoints go under
artifacts/diagnose/round0_seed/ (not committed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ART = ROOT / "artifacts"
OUT = ROOT / "results" / "diagnose" / "round0_seed"


def run_name(row: str, seed: int) -> str:
    return f"cpu-evolve-libero_object-1shot-{row}-seed{seed}"


def committed_eval(row: str, seed: int, round_: int) -> list[dict]:
    path = ROOT / "results" / "runs" / run_name(row, seed) / f"round-{round_:03d}" / "eval-base.json"
    return json.loads(path.read_text())["official"]["episodes"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1", help="run seeds (cpu-evolve runs committed under results/runs)")
    ap.add_argument("--train-seeds", default="1000,2000,3000", help="training seeds, added to the run seed")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    import torch
    from diagnose_common import diff_text, evaluate_like_run, rate_text, train_like_run

    from seil_core.config import RunConfig
    from seil_core.policy import read_checkpoint
    from seil_core.store import open_finished

    seeds = [int(s) for s in args.seeds.split(",") if s]
    offsets = [int(s) for s in args.train_seeds.split(",") if s]
    lines = []
    draws: dict[int, dict[int, list[dict]]] = {}
    for seed in seeds:
        run = run_name("control", seed)
        cfg = RunConfig.from_yaml(ROOT / "results" / "runs" / run / "config.yaml")
        demos = ART / "runs" / run / "demos.zarr"
        committed_ckpt = ART / "runs" / run / "round-000" / "policy" / "checkpoint-2000.pt"
        if not demos.exists() or not committed_ckpt.exists():
            sys.exit(f"{demos} or {committed_ckpt}: missing; `bash results/run.sh` (cpu-evolve seed {seed}) makes them")
        for offset in [0, *offsets]:
            tseed = seed + offset
            out = OUT / f"seed{seed}" / f"t{tseed}"
            out.mkdir(parents=True, exist_ok=True)
            ckpt = train_like_run(
                cfg,
                demos,
                ART / "diagnose" / "round0_seed" / f"seed{seed}" / f"t{tseed}",
                seed=tseed,
                steps=cfg.policy.steps_for(len(open_finished(str(demos)))),
            )
            if offset == 0:
                mine, theirs = read_checkpoint(ckpt)["model"], read_checkpoint(committed_ckpt)["model"]
                same = all(torch.equal(mine[k], theirs[k]) for k in theirs)
                print(
                    f"seed {seed} reproduce: weights {'identical to' if same else 'DIFFER from'} round 0's", flush=True
                )
                (out / "weights.txt").write_text(f"identical: {same}\n")
                continue
            path = out / "eval-base.json"
            if not path.exists():
                r = evaluate_like_run(cfg, ckpt, workers=args.workers)
                took = f"{r['mean_success_rate']:.1%} in {r['wall_seconds']:.0f} s"
                print(f"seed {seed} training seed {tseed}: {took}", flush=True)
                path.write_text(json.dumps({"official": r}, indent=1))
            draws.setdefault(seed, {})[tseed] = json.loads(path.read_text())["official"]["episodes"]

    rate, diff = rate_text, diff_text

    lines += [
        "Base model, official view, the run's 100 episodes; the 10 demos retrained from scratch, 2000 steps;",
        "differences paired by episode against round 0 (training seed = run seed), 95% bootstrap interval.",
        "",
        "| run seed | training seed | what | success [95% Wilson] | minus round 0 |",
        "|---|---|---|---|---|",
    ]
    for seed in seeds:
        r0 = committed_eval("control", seed, 0)
        lines.append(f"| {seed} | {seed} | round 0 (committed) | {rate(r0)} | - |")
        for round_ in (1, 2):
            eps = committed_eval("control", seed, round_)
            lines.append(
                f"| {seed} | {seed + round_} | control round {round_} (committed) | {rate(eps)} | {diff(eps, r0)} |"
            )
        for tseed, eps in sorted(draws.get(seed, {}).items()):
            lines.append(f"| {seed} | {tseed} | this script | {rate(eps)} | {diff(eps, r0)} |")
    text = "\n".join(lines) + "\n"
    print(text)
    (OUT / "table.md").write_text(text)


if __name__ == "__main__":
    main()
