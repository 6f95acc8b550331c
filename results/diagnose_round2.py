"""Issue 19's round-2 diagnosis on cpu-evolve libero_object 1 shot seed 0: why did SEIL's round 2
(pool 167 episodes, training seed 2, 2000 steps from scratch) score 48.0 where its round 1 (pool 89,
seed 1) scored 74.0? (The run made before the arm-noise fix, archived in results/archive/nominal-arm/.)

Each arm retrains the base and EMA models on a committed pool with the run's own stage functions'
settings (seil_core.train.train with the run's policy section, one thread) and evaluates the base
model on the run's 100 official-view episodes (states 0-9 of each task, horizon 300), so every arm
pairs episode by episode with the committed rounds (seil_core.stats.paired_difference).

    .venv/bin/python results/diagnose_round2.py [--arms A,B,...] [--perturbed]

Arms (pool: the run's round-r pool, the pool that round r+1 trains on):
  reproduce   pool 167, seed 2, 2000 steps, scratch: must give the committed round-2 weights
  seed1       pool 167, seed 1, 2000 steps, scratch: the round-2 pool with round 1's training seed
  steps6000   pool 167, seed 2, 6000 steps, scratch: 3x the steps (about 16 passes over the pool)
  finetune    pool 167, seed 2, 2000 steps, from round 1's weights (policy.retrain: finetune)
  demos-seed2 the 10 demos, seed 2: the control's round 2 (committed; listed for the table)

Writes results/diagnose/round2/<arm>/eval-base.json (+ eval-base-perturbed.json) and prints a table;
an arm whose evaluation exists is not re-run. Artifacts (checkpoints) go under
artifacts/diagnose/round2/ (not committed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RUN = "cpu-evolve-libero_object-1shot-seil-seed0"
CONTROL = "cpu-evolve-libero_object-1shot-control-seed0"
ART = ROOT / "artifacts"
OUT = ROOT / "results" / "diagnose" / "round2"

ARMS = {
    "reproduce": dict(pool=1, seed=2, steps=2000, init_from=None),
    "seed1": dict(pool=1, seed=1, steps=2000, init_from=None),
    "steps6000": dict(pool=1, seed=2, steps=6000, init_from=None),
    "finetune": dict(pool=1, seed=2, steps=2000, init_from=1),
}


def pool_path(round_: int) -> Path:
    return ART / "runs" / RUN / f"round-{round_:03d}" / "pool.zarr"


# the runs it diagnosed were made before the arm-noise fix (envs/placements.py ARM_NOISE) and are archived;
# results/runs/ holds their re-made successors, whose pools and evaluations are other ones
RUNS = ROOT / "results" / "archive" / "nominal-arm" / "runs"
POOL_EPISODES = {0: 89, 1: 167}  # the archived run's pools after rounds 0 and 1


def committed_eval(run: str, round_: int) -> dict:
    return json.loads((RUNS / run / f"round-{round_:03d}" / "eval-base.json").read_text())


def episodes(result: dict) -> list[dict]:
    return result["episodes"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated, of {', '.join(ARMS)}")
    ap.add_argument("--perturbed", action="store_true", help="also the perturbed view (offsets up to 3 cm)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    import torch
    from diagnose_common import evaluate_like_run, train_like_run

    from envs.eaug import EAug
    from seil_core.config import RunConfig
    from seil_core.policy import read_checkpoint
    from seil_core.stats import pair_outcomes, paired_difference, verdict, wilson
    from seil_core.store import open_finished

    cfg = RunConfig.from_yaml(RUNS / RUN / "config.yaml")
    arms = [a for a in args.arms.split(",") if a]
    for a in arms:
        if a not in ARMS:
            sys.exit(f"--arms: unknown arm {a!r}; known: {', '.join(ARMS)}")
    for a in arms:
        spec = ARMS[a]
        out = OUT / a
        out.mkdir(parents=True, exist_ok=True)
        ckdir = ART / "diagnose" / "round2" / a
        pool = pool_path(spec["pool"])
        if not pool.exists() or len(open_finished(str(pool))) != POOL_EPISODES[spec["pool"]]:
            sys.exit(
                f"{pool}: missing, or not the archived run's pool ({POOL_EPISODES[spec['pool']]} episodes): the "
                "run was re-made after the arm-noise fix; its committed arms are in results/diagnose/round2/"
            )
        init = None
        if spec["init_from"] is not None:
            init = str(ART / "runs" / RUN / f"round-{spec['init_from']:03d}" / "policy" / "checkpoint-2000.pt")
        ckpt = train_like_run(cfg, pool, ckdir, seed=spec["seed"], steps=spec["steps"], init_from=init)
        if a == "reproduce":
            mine = read_checkpoint(ckpt)["model"]
            theirs = read_checkpoint(ART / "runs" / RUN / "round-002" / "policy" / "checkpoint-2000.pt")["model"]
            same = all(torch.equal(mine[k], theirs[k]) for k in theirs)
            print(f"reproduce: weights {'identical to' if same else 'DIFFER from'} the committed round 2")
            (out / "weights.txt").write_text(f"identical: {same}\n")
            continue
        views = {"official": None} | ({"perturbed": EAug(magnitude=cfg.eval.eaug_magnitude)} if args.perturbed else {})
        for view, eaug in views.items():
            path = out / ("eval-base.json" if view == "official" else "eval-base-perturbed.json")
            if path.exists():
                continue
            r = evaluate_like_run(cfg, ckpt, eaug=eaug, workers=args.workers)
            print(f"{a} {view}: {r['mean_success_rate']:.1%} in {r['wall_seconds']:.0f} s", flush=True)
            path.write_text(json.dumps(r, indent=1))

    rows = [
        ("round 0 (pool 10, seed 0)", committed_eval(RUN, 0)),
        ("round 1 (pool 89, seed 1)", committed_eval(RUN, 1)),
        ("round 2 (pool 167, seed 2)", committed_eval(RUN, 2)),
        ("control round 1 (pool 10, seed 1)", committed_eval(CONTROL, 1)),
        ("control round 2 (pool 10, seed 2)", committed_eval(CONTROL, 2)),
    ]
    for a in ARMS:
        p = OUT / a / "eval-base.json"
        if p.exists():
            spec = ARMS[a]
            how = f"from round {spec['init_from']}'s weights" if spec["init_from"] is not None else "scratch"
            rows.append(
                (
                    f"`{a}`: pool {'89' if spec['pool'] == 0 else '167'}, seed {spec['seed']}, "
                    f"{spec['steps']} steps, {how}",
                    {"official": json.loads(p.read_text())},
                )
            )
    refs = [committed_eval(RUN, 2)["official"], committed_eval(RUN, 1)["official"]]

    def diff(r: dict, ref: dict) -> str:
        d = paired_difference({0: pair_outcomes(episodes(r["official"]), episodes(ref))})
        if d.mean == d.lo == d.hi == 0 and d.per_seed[0].a_only + d.per_seed[0].b_only == 0:
            return "-"
        interval = f"{100 * d.mean:+.1f} [{100 * d.lo:+.1f}, {100 * d.hi:+.1f}]"
        return f"{interval} (McNemar p {d.mcnemar_p:.2g}), {verdict(d.lo, d.hi)}"

    print("Base model, official view, the run's 100 episodes (states 0-9 of each task); differences paired by")
    print("episode, 95% bootstrap interval, verdict on 'higher'.")
    print()
    print("| arm | success [95% Wilson] (n) | minus round 2 | minus round 1 |")
    print("|---|---|---|---|")
    for name, r in rows:
        eps = episodes(r["official"])
        k = sum(bool(e["success"]) for e in eps)
        lo, hi = wilson(k, len(eps))
        print(
            f"| {name} | {100 * k / len(eps):.1f} [{100 * lo:.1f}, {100 * hi:.1f}] ({len(eps)}) | "
            f"{diff(r, refs[0])} | {diff(r, refs[1])} |"
        )


if __name__ == "__main__":
    main()
