"""Scripted-expert success rates per task, LIBERO's own success check ("ever succeeded within the
horizon"), over the official initial states (optionally E_aug-perturbed).

    python bench/experts.py --suite libero_object [--tasks 0 3 ...] [--init-states 50]
                            [--workers 2] [--eaug-magnitude 0.03 --seed 0] --out bench/out/experts_libero_object.json

Prints a markdown table (task, successes / episodes, rate, mean episode length of the successes,
failed initial states) headed by the command that produced it; the JSON holds the same plus every
episode's outcome.
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)
import numpy as np  # noqa: E402


def expert_bench_episode(env, job) -> dict:
    """Worker episode: one expert episode, no recording."""
    from envs.experts import run_expert_episode

    _, actions, success, info = run_expert_episode(env, job.init_state, eaug=job.eaug, seed=job.seed, record=False)
    return {
        "success": bool(success),
        "steps": int(info["steps"]),
        "outcome": repr(info.get("expert_outcome")),
        "failure_reason": info.get("failure_reason", ""),
    }


def markdown(command: str, suite: str, rows: list[dict]) -> str:
    lines = [
        f"`{command}`",
        "",
        f"| {suite} task | success | rate | mean steps | failed init states |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        failed = ", ".join(map(str, r["failed_init_states"])) or "-"
        lines.append(
            f"| {r['index']}: {r['name']} | {r['successes']}/{r['episodes']} | "
            f"{100 * r['rate']:.0f}% | {r['mean_steps']:.0f} | {failed} |"
        )
    total = sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows)
    lines.append(f"| **all** | {total[0]}/{total[1]} | {100 * total[0] / max(total[1], 1):.1f}% | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    from envs.eaug import EAug
    from envs.suites import get_task, list_tasks
    from envs.workers import Job, WorkerPool

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", required=True)
    p.add_argument("--tasks", nargs="*", default=None, help="task indices or names (default: all)")
    p.add_argument("--init-states", type=int, default=50, help="the first N official initial states")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--eaug-magnitude", dest="eaug", type=float, default=None, help="E_aug magnitude in metres (default: off)"
    )
    p.add_argument("--seed", type=int, default=0, help="E_aug seed base (episode seed = base + init state)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    command = "python bench/experts.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )

    if args.tasks:
        tasks = [get_task(args.suite, int(t) if t.isdigit() else t) for t in args.tasks]
    else:
        tasks = list_tasks(args.suite)
    eaug = EAug(magnitude=args.eaug) if args.eaug is not None else None
    jobs = [
        Job(
            suite=args.suite,
            task=t.index,
            init_state=i,
            eaug=eaug,
            seed=None if eaug is None else args.seed + i,
            job_id=(t.index, i),
        )
        for t in tasks
        for i in range(min(args.init_states, t.n_init_states))
    ]
    t0 = time.time()
    episodes: dict[tuple[int, int], dict] = {}

    def progress(done, total, r):
        v = r.value if r.ok else {"success": False, "steps": 0, "outcome": "error", "failure_reason": r.error}
        episodes[r.job_id] = v
        if not r.ok:
            print(
                f"[{done}/{total}] task {r.job_id[0]} init {r.job_id[1]}: ERROR {r.error.splitlines()[-1:]}",
                file=sys.stderr,
                flush=True,
            )
        elif not v["success"]:
            print(
                f"[{done}/{total}] task {r.job_id[0]} init {r.job_id[1]}: failed ({v['outcome']}, {v['steps']} steps)",
                file=sys.stderr,
                flush=True,
            )

    with WorkerPool(args.workers, expert_bench_episode, timeout_s=900) as pool:
        for _ in pool.map(jobs, progress):
            pass
    rows = []
    for t in tasks:
        eps = [(i, episodes[(t.index, i)]) for i in range(min(args.init_states, t.n_init_states))]
        wins = [e["steps"] for _, e in eps if e["success"]]
        rows.append(
            {
                "index": t.index,
                "name": t.name,
                "episodes": len(eps),
                "successes": len(wins),
                "rate": len(wins) / max(len(eps), 1),
                "mean_steps": float(np.mean(wins)) if wins else 0.0,
                "failed_init_states": [i for i, e in eps if not e["success"]],
                "episodes_detail": [{"init_state": i, **e} for i, e in eps],
            }
        )
    table = markdown(command, args.suite, rows)
    result = {
        "command": command,
        "suite": args.suite,
        "init_states": args.init_states,
        "eaug": args.eaug,
        "seed": args.seed if eaug else None,
        "workers": args.workers,
        "wall_s": round(time.time() - t0, 1),
        "tasks": rows,
        "markdown": table,
    }
    print(table)
    print(f"\n{len(jobs)} episodes in {result['wall_s']} s", file=sys.stderr)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    errors = [e for t in main()["tasks"] for e in t["episodes_detail"] if e["outcome"] == "error"]
    if errors:  # not the expert failing: the episode never ran (its traceback is above)
        sys.exit(f"error: {len(errors)} episodes raised instead of running (counted as failures above)")
