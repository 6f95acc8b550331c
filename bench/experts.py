"""Scripted-expert success rates per task, LIBERO's own success check ("ever succeeded within the
horizon"), over the official initial states (optionally E_aug-perturbed).

    python bench/experts.py --suite libero_object [--tasks 0 3 ...] [--init-states 50]
                            [--workers 2] [--eaug-magnitude 0.03 --seed 0] [--sim fast|exact|both]
                            --out bench/out/experts_libero_object.json

Prints a markdown table (task, successes / episodes, rate, mean episode length of the successes,
failed initial states) headed by the command that produced it; the JSON holds the same plus every
episode's outcome.

`--sim` picks the env's physics stepping (envs/fast_sim.py; default fast). With `both`, every
episode runs twice from the same initial state (and the same E_aug seed), once with each mode (the
two jobs of an episode queued one after the other); the table then has the fast and the exact
success per task, the number of episodes whose verdicts differ and their initial states, and the
mean episode length of each mode's successes; tasks in NO_RELIABLE_EXPERT are marked there and
left out of its summary line of tasks with an expert (they are run like the others).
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

SIM_CHOICES = ("fast", "exact", "both")
# Tasks whose scripted expert is known not to solve them (docs/libero.md, "Scripted experts"):
# libero_goal 3 (open the top drawer and put the bowl inside), 5 (push the plate to the front of
# the stove); libero_10 3 and 9 (put something in a drawer / the microwave, then close it).
NO_RELIABLE_EXPERT = {"libero_goal": (3, 5), "libero_10": (3, 9)}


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


def markdown_both(command: str, suite: str, rows: list[dict]) -> str:
    """The fast-vs-exact table: per task, each mode's successes, the episodes whose verdicts
    differ (and their initial states), each mode's mean episode length over its successes."""
    lines = [
        f"`{command}`",
        "",
        f"| {suite} task | fast success | exact success | verdicts differ | mean steps fast / exact |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        f, e = r["modes"]["fast"], r["modes"]["exact"]
        differ = f"{len(r['verdict_differs'])}" + (
            f" (init {', '.join(map(str, r['verdict_differs']))})" if r["verdict_differs"] else ""
        )
        note = " (no reliable expert)" if r["no_reliable_expert"] else ""
        lines.append(
            f"| {r['index']}: {r['name']}{note} | {f['successes']}/{f['episodes']} | "
            f"{e['successes']}/{e['episodes']} | {differ} | {f['mean_steps']:.0f} / {e['mean_steps']:.0f} |"
        )
    lines.append(summary_row("**all**", rows))
    if any(r["no_reliable_expert"] for r in rows):
        lines.append(summary_row("**tasks with an expert**", [r for r in rows if not r["no_reliable_expert"]]))
    return "\n".join(lines)


def summary(rows: list[dict]) -> dict:
    """Totals of a --sim both table: episodes, each mode's successes, verdicts that differ."""
    out = {"tasks": len(rows), "episodes": sum(r["episodes"] for r in rows)}
    for mode in ("fast", "exact"):
        out[f"{mode}_successes"] = sum(r["modes"][mode]["successes"] for r in rows)
    out["verdicts_differ"] = sum(len(r["verdict_differs"]) for r in rows)
    return out


def summary_row(label: str, rows: list[dict]) -> str:
    t = summary(rows)
    n = max(t["episodes"], 1)
    return (
        f"| {label} | {t['fast_successes']}/{t['episodes']} ({100 * t['fast_successes'] / n:.1f}%) | "
        f"{t['exact_successes']}/{t['episodes']} ({100 * t['exact_successes'] / n:.1f}%) | "
        f"{t['verdicts_differ']} | |"
    )


def task_row(t, eps: list[tuple[int, dict]]) -> dict:
    """One task's figures over its episodes [(init state, episode), ...] in one sim mode."""
    wins = [e["steps"] for _, e in eps if e["success"]]
    return {
        "episodes": len(eps),
        "successes": len(wins),
        "rate": len(wins) / max(len(eps), 1),
        "mean_steps": float(np.mean(wins)) if wins else 0.0,
        "failed_init_states": [i for i, e in eps if not e["success"]],
        "episodes_detail": [{"init_state": i, **e} for i, e in eps],
    }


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
    p.add_argument(
        "--sim",
        choices=SIM_CHOICES,
        default="fast",
        help="physics stepping: fast (envs/fast_sim.py), exact (robosuite's step) or both (every episode in each)",
    )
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
    modes = ("fast", "exact") if args.sim == "both" else (args.sim,)
    # An episode's two modes are queued one after the other (same initial state, same E_aug seed).
    jobs = [
        Job(
            suite=args.suite,
            task=t.index,
            init_state=i,
            eaug=eaug,
            seed=None if eaug is None else args.seed + i,
            sim=mode,
            job_id=(t.index, i, mode),
        )
        for t in tasks
        for i in range(min(args.init_states, t.n_init_states))
        for mode in modes
    ]
    t0 = time.time()
    episodes: dict[tuple[int, int, str], dict] = {}

    def progress(done, total, r):
        v = r.value if r.ok else {"success": False, "steps": 0, "outcome": "error", "failure_reason": r.error}
        v = {**v, "seconds": round(r.seconds, 2)}
        episodes[r.job_id] = v
        task, init, mode = r.job_id
        where = f"[{done}/{total}] task {task} init {init}" + (f" {mode}" if len(modes) > 1 else "")
        if not r.ok:
            print(f"{where}: ERROR {r.error.splitlines()[-1:]}", file=sys.stderr, flush=True)
        elif not v["success"]:
            print(f"{where}: failed ({v['outcome']}, {v['steps']} steps)", file=sys.stderr, flush=True)

    with WorkerPool(args.workers, expert_bench_episode, timeout_s=900) as pool:
        for _ in pool.map(jobs, progress):
            pass
    rows = []
    for t in tasks:
        inits = range(min(args.init_states, t.n_init_states))
        per_mode = {mode: task_row(t, [(i, episodes[(t.index, i, mode)]) for i in inits]) for mode in modes}
        row = {"index": t.index, "name": t.name}
        if len(modes) == 1:
            row.update(per_mode[modes[0]])
        else:
            row["episodes"] = len(inits)
            row["modes"] = per_mode
            verdict = {mode: [episodes[(t.index, i, mode)]["success"] for i in inits] for mode in modes}
            row["verdict_differs"] = [i for i, f, e in zip(inits, verdict["fast"], verdict["exact"]) if f != e]
            row["no_reliable_expert"] = t.index in NO_RELIABLE_EXPERT.get(args.suite, ())
        rows.append(row)
    table = markdown(command, args.suite, rows) if len(modes) == 1 else markdown_both(command, args.suite, rows)
    result = {
        "command": command,
        "suite": args.suite,
        "init_states": args.init_states,
        "eaug": args.eaug,
        "seed": args.seed if eaug else None,
        "workers": args.workers,
        "sim": args.sim,
        "wall_s": round(time.time() - t0, 1),
        "tasks": rows,
        "markdown": table,
    }
    if len(modes) > 1:
        result["summary"] = summary(rows)
        result["summary_with_expert"] = summary([r for r in rows if not r["no_reliable_expert"]])
        result["episode_seconds"] = {
            mode: round(sum(e["seconds"] for k, e in episodes.items() if k[2] == mode), 1) for mode in modes
        }
    print(table)
    print(f"\n{len(jobs)} episodes in {result['wall_s']} s", file=sys.stderr)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


def episode_details(result: dict) -> list[dict]:
    """Every episode of a result, whichever --sim made it."""
    return [
        e
        for t in result["tasks"]
        for row in (t["modes"].values() if "modes" in t else [t])
        for e in row["episodes_detail"]
    ]


if __name__ == "__main__":
    errors = [e for e in episode_details(main()) if e["outcome"] == "error"]
    if errors:  # not the expert failing: the episode never ran (its traceback is above)
        sys.exit(f"error: {len(errors)} episodes raised instead of running (counted as failures above)")
