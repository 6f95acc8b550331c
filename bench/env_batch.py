"""Episodes side by side against one at a time, on committed evaluations: a committed run's
checkpoint is evaluated again with its own settings (suite, tasks, episodes, horizon, seed, E_aug of
each view) at `env_batch` 1 and at `env_batch` 8 (seil_core.rollout.policy_episodes), and each
episode's outcome and length are compared with the committed evaluation JSON, made one episode at a
time by the code before batches. At `env_batch` 1 today's code should repeat the committed episodes
exactly (the same computations); at 8 the batched forward pass rounds differently (float precision),
which can flip the outcome of an episode on a knife edge: how often, is what this measures. Also
the wall time of each evaluation (2 workers), a real workload's speed at each batch size.

    python bench/env_batch.py [--runs cpu-evolve-libero_object-1shot-seil-seed3 ...] [--round 0]
                              [--model base] [--batches 1 8] [--out bench/out/env_batch.json]
    python bench/env_batch.py --share [--tasks 0 1 2 3] [--batches 1 4 8 16]

`--share`: where a real evaluation's step goes at each batch size: the first run's checkpoint on
`--tasks` x its episodes per task (official states, its horizon), 2 workers, the policy's share of
each step from the episodes' own `act_seconds` and `loop_seconds` (what `policy_episodes` counts).

The checkpoints are the runs' own, under the artifact root (`--root`, default artifacts/): a
fresh clone has none until `results/run.sh` has made the runs there; the committed evaluation JSONs
are under results/runs/.
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)

RUNS = [f"cpu-evolve-libero_object-1shot-seil-seed{s}" for s in (3, 4, 5)]


def compare(committed: list[dict], now: list[dict]) -> dict:
    """Episode-by-episode agreement of two evaluations of the same episodes."""
    a = {(e["task_index"], e["episode"]): e for e in committed}
    b = {(e["task_index"], e["episode"]): e for e in now}
    if a.keys() != b.keys():
        raise SystemExit(f"the evaluations do not hold the same episodes: {sorted(a.keys() ^ b.keys())[:5]} ...")
    same_outcome = sum(a[k]["success"] == b[k]["success"] for k in a)
    same_steps = sum(a[k]["success"] == b[k]["success"] and a[k]["steps"] == b[k]["steps"] for k in a)
    return {
        "episodes": len(a),
        "same_outcome": same_outcome,
        "same_outcome_and_length": same_steps,
        "successes_committed": sum(e["success"] for e in committed),
        "successes_now": sum(e["success"] for e in now),
        "flipped_to_success": sum(b[k]["success"] and not a[k]["success"] for k in a),
        "flipped_to_failure": sum(a[k]["success"] and not b[k]["success"] for k in a),
    }


def main(argv=None) -> dict:
    from envs.eaug import EAug
    from seil_core.config import RunConfig
    from seil_core.evaluate import evaluate

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", nargs="+", default=RUNS, help="committed runs (results/runs/NAME)")
    ap.add_argument("--round", type=int, default=0)
    ap.add_argument("--model", choices=("base", "ema"), default="base")
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 8])
    ap.add_argument("--views", nargs="+", default=["official", "perturbed"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--root", default="artifacts", help="artifact root holding the runs' checkpoints")
    ap.add_argument("--results", default="results")
    ap.add_argument("--out", help="write the figures as JSON here")
    ap.add_argument("--share", action="store_true", help="the policy's share of a step by batch size (docstring)")
    ap.add_argument("--tasks", nargs="+", type=int, default=[0, 1, 2, 3], help="tasks of --share")
    args = ap.parse_args(argv)
    if args.share:
        return share(args)

    rows = []
    for run in args.runs:
        cfg = RunConfig.from_yaml(Path(args.results) / "runs" / run / "config.yaml")
        rnd = f"round-{args.round:03d}"
        ckpt, committed = checkpoint_of(args, run)
        for view in args.views:
            done = committed[view]
            eaug = EAug(**done["eaug"]) if done["eaug"] else None
            for batch in args.batches:
                t0 = time.perf_counter()
                r = evaluate(
                    str(ckpt),
                    cfg.suite,
                    ema=args.model == "ema",
                    tasks=cfg.tasks,
                    episodes=done["episodes_per_task"],
                    eaug=eaug,
                    workers=args.workers,
                    seed=done["seed"],
                    horizon=cfg.horizon,
                    sim=done["sim"],
                    env_batch=batch,
                )
                wall = time.perf_counter() - t0
                row = {"run": run, "round": args.round, "model": args.model, "view": view, "env_batch": batch}
                row |= compare(done["episodes"], r["episodes"])
                row |= {"env_steps": r["env_steps"], "wall_seconds": round(wall, 1)}
                row["steps_per_s"] = round(r["env_steps"] / wall, 1)
                rows.append(row)
                print(
                    f"{run} {rnd} {args.model} {view} env_batch {batch}: same outcome {row['same_outcome']}/"
                    f"{row['episodes']} (same length too {row['same_outcome_and_length']}), successes "
                    f"{row['successes_committed']} -> {row['successes_now']}, {wall:.0f} s "
                    f"({row['steps_per_s']:.0f} steps/s)",
                    flush=True,
                )
    print("\n| run | view | env_batch | same outcome | same outcome and length | successes committed -> now | wall s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['run']} | {r['view']} | {r['env_batch']} | {r['same_outcome']}/{r['episodes']} "
            f"| {r['same_outcome_and_length']}/{r['episodes']} | {r['successes_committed']} -> {r['successes_now']} "
            f"| {r['wall_seconds']:.0f} |"
        )
    for batch in args.batches:
        mine = [r for r in rows if r["env_batch"] == batch]
        n, same = sum(r["episodes"] for r in mine), sum(r["same_outcome"] for r in mine)
        wall, steps = sum(r["wall_seconds"] for r in mine), sum(r["env_steps"] for r in mine)
        print(f"env_batch {batch}: same outcome {same}/{n}; {steps} steps in {wall:.0f} s ({steps / wall:.0f} steps/s)")
    result = {"rows": rows, "runs": args.runs, "round": args.round, "model": args.model}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1))
    return result


def checkpoint_of(args, run: str) -> tuple[Path, dict]:
    rnd = f"round-{args.round:03d}"
    committed = json.loads((Path(args.results) / "runs" / run / rnd / f"eval-{args.model}.json").read_text())
    ckpt = Path(args.root) / "runs" / run / rnd / "policy" / Path(committed["official"]["policy"]).name
    if not ckpt.exists():
        raise SystemExit(f"{ckpt}: no checkpoint (make the run under --root first)")
    return ckpt, committed


def share(args) -> dict:
    """`--share` (module docstring)."""
    from envs.workers import NO_GL, Job
    from seil_core.actors import resolve_policy
    from seil_core.config import RunConfig
    from seil_core.rollout import EpisodeSpec, batch_key, policy_pool

    run = args.runs[0]
    cfg = RunConfig.from_yaml(Path(args.results) / "runs" / run / "config.yaml")
    ckpt, committed = checkpoint_of(args, run)
    res = resolve_policy(str(ckpt), cfg.suite, ema=args.model == "ema")
    spec = EpisodeSpec(res.spec, horizon=cfg.horizon, record=False)
    episodes = committed["official"]["episodes_per_task"]
    rows = []
    for batch in args.batches:
        jobs = [
            Job(cfg.suite, t, init_state=j, payload=spec, textures=False, batch_key=batch_key(res.spec), job_id=(t, j))
            for t in args.tasks
            for j in range(episodes)
        ]
        with policy_pool(args.workers, batch, mujoco_gl=NO_GL) as pool:
            t0 = time.perf_counter()
            results = pool.run(jobs)
            wall = time.perf_counter() - t0
        values = [r.value for r in results]
        steps = sum(v["steps"] for v in values)
        act, loop = sum(v["act_seconds"] for v in values), sum(v["loop_seconds"] for v in values)
        row = {
            "env_batch": batch,
            "episodes": len(jobs),
            "env_steps": steps,
            "wall_seconds": round(wall, 1),
            "steps_per_s": round(steps / wall, 1),
            "act_ms_per_step": round(1000 * act / steps, 3),
            "rest_ms_per_step": round(1000 * (loop - act) / steps, 3),
            "policy_share": act / loop,
            "successes": sum(v["success"] for v in values),
        }
        rows.append(row)
        print(
            f"env_batch {batch}: {steps} steps in {wall:.1f} s ({row['steps_per_s']:.0f} steps/s); per step the "
            f"policy {row['act_ms_per_step']:.3f} ms, the rest {row['rest_ms_per_step']:.3f} ms (policy share "
            f"{row['policy_share']:.1%}); successes {row['successes']}",
            flush=True,
        )
    result = {"share": rows, "run": run, "tasks": args.tasks, "workers": args.workers}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
