"""The scripted expert on LIBERO-PRO's perturbed suites (envs/variants.py): success per variant, so
that a policy's low number on a variant is the policy's, not a broken scene's.

    python bench/variants.py --suite libero_object [--variants scored|all|NAME ...] [--episodes 1]
                             [--tasks 0 3 ...] [--workers 1] --out bench/out/variants_libero_object.json

Episode j of a task starts from the variant's official initial state j, through the same worker path
as `seil eval --variant` (seil_core.robustness.variant_episode, the expert as the actor: it composes
its program from the variant's goal predicates and reads the variant's scene); success is LIBERO's
check, ever within the horizon (600). `--variants scored` (the default): the variants a state policy
is scored on; `all`: every variant of the suite, with the others marked. Prints a markdown table
(variant, scored for a state policy or why not and which of its tasks not, expert successes /
episodes with the 95% Wilson interval over every task and over the tasks a state policy is scored
on, mean steps of the successes, the failed (task, initial state) pairs) headed by the command;
the JSON holds the same and every episode. `--table FILE [--out FILE]` re-makes the table of such a
JSON from its episodes with today's applicability (no episode runs).
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)


def main(argv: list[str] | None = None) -> dict:
    from envs.variants import skip_reason, variant_names, variant_tasks
    from envs.workers import Job
    from seil_core.actors import ActorSpec
    from seil_core.robustness import VariantEpisode, variant_pool
    from seil_core.rollout import EpisodeSpec

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", required=True)
    p.add_argument("--variants", nargs="*", default=["scored"], help="'scored' (default), 'all' or names")
    p.add_argument("--tasks", nargs="*", type=int, default=None, help="task indices (default: all)")
    p.add_argument("--episodes", type=int, default=1, help="episodes per task: initial states 0..N-1")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default=None)
    p.add_argument(
        "--table",
        default=None,
        help="re-make the table of a JSON this script wrote (its episodes, today's applicability); no episode runs",
    )
    args = p.parse_args(argv)
    if args.table:
        with open(args.table) as f:
            result = json.load(f)
        result["variants"] = summarise(
            result["suite"], {r["variant"]: r["episodes_detail"] for r in result["variants"]}
        )
        result["markdown"] = markdown(result["command"], result["suite"], result["variants"])
        print(result["markdown"])
        if args.out:
            with open(args.out, "w") as f:
                json.dump(result, f, indent=1)
        return result
    command = "python bench/variants.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    known = variant_names(args.suite)
    if args.variants == ["scored"]:
        names = [v for v in known if skip_reason(args.suite, v, "state") is None]
    elif args.variants == ["all"]:
        names = list(known)
    else:
        names = args.variants
    jobs = []
    for v in names:
        vts = variant_tasks(args.suite, v)
        for vt in vts if args.tasks is None else [vts[t] for t in args.tasks]:
            for j in range(min(args.episodes, vt.spec.n_init_states)):
                jobs.append(
                    Job(
                        suite=None,
                        task=vt.spec.index,
                        init_state=j,
                        textures=False,
                        job_id=(v, vt.spec.index, j),
                        payload=VariantEpisode(args.suite, v, EpisodeSpec(ActorSpec("expert"), record=False)),
                    )
                )
    t0 = time.time()
    episodes: dict[tuple, dict] = {}

    def progress(done, total, r):
        v = r.value if r.ok else None
        episodes[r.job_id] = {
            "success": bool(v and v["success"]),
            "steps": v["steps"] if v else 0,
            "failure_reason": (v["failure_reason"] if v else "error: " + r.error.strip().splitlines()[-1]),
            "seconds": round(r.seconds, 2),
        }
        if not (v and v["success"]):
            print(f"[{done}/{total}] {r.job_id}: failed ({episodes[r.job_id]['failure_reason']})", file=sys.stderr)

    with variant_pool(args.workers) as pool:
        for _ in pool.map(jobs, progress):
            pass
    details = {
        v: [{"task": t, "init_state": j, **e} for (name, t, j), e in sorted(episodes.items()) if name == v]
        for v in names
    }
    rows = summarise(args.suite, details)
    table = markdown(command, args.suite, rows)
    result = {
        "command": command,
        "suite": args.suite,
        "episodes_per_task": args.episodes,
        "tasks": args.tasks,
        "workers": args.workers,
        "wall_s": round(time.time() - t0, 1),
        "variants": rows,
        "markdown": table,
    }
    print(table)
    print(f"\n{len(jobs)} episodes in {result['wall_s']} s", file=sys.stderr)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


def summarise(suite: str, details: dict[str, list[dict]]) -> list[dict]:
    """Per variant: whether a state policy is scored on it (and which tasks not, why), the expert's
    successes over every episode and over the tasks a state policy is scored on, with 95% Wilson
    intervals, the mean steps of its successes and the failed (task, initial state) pairs."""
    from envs.variants import applicability, skip_reason
    from seil_core.stats import wilson

    def rate(eps: list[dict]) -> dict:
        k, n = sum(e["success"] for e in eps), len(eps)
        return {
            "successes": k,
            "episodes": n,
            "rate": k / n if n else None,
            "wilson": list(wilson(k, n)) if n else None,
        }

    rows = []
    for v, eps in details.items():
        why = skip_reason(suite, v, "state")
        unscored = {t: {"kind": s.kind, "reason": s.reason} for t, s in applicability(suite, v, "state").items() if s}
        wins = [e["steps"] for e in eps if e["success"]]
        rows.append(
            {
                "variant": v,
                "state_policy": "scored" if why is None else f"skipped: {why}",
                "tasks_unscored": unscored,
                **rate(eps),
                "scored_tasks": rate([e for e in eps if e["task"] not in unscored]),
                "mean_steps": sum(wins) / len(wins) if wins else None,
                "failed": [[e["task"], e["init_state"]] for e in eps if not e["success"]],
                "episodes_detail": eps,
            }
        )
    return rows


def _rate_text(r: dict) -> str:
    if not r["episodes"]:
        return "-"
    lo, hi = r["wilson"]
    return f"{r['successes']}/{r['episodes']}: {100 * r['rate']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"


def markdown(command: str, suite: str, rows: list[dict]) -> str:
    lines = [
        f"`{command}`",
        "",
        f"| {suite} variant | state policy | expert, every task | expert, tasks a state policy is scored on | "
        "mean steps | failed (task/init) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["state_policy"] != "scored":
            scored = "skipped (" + r["state_policy"].rsplit("(", 1)[-1]
        elif r["tasks_unscored"]:
            kinds = sorted({why["kind"] for why in r["tasks_unscored"].values()})
            scored = f"scored; not tasks {', '.join(map(str, r['tasks_unscored']))} ({'; '.join(kinds)})"
        else:
            scored = "scored"
        steps = f"{r['mean_steps']:.0f}" if r["mean_steps"] is not None else "-"
        failed = ", ".join(f"{t}/{j}" for t, j in r["failed"]) or "-"
        lines.append(
            f"| {r['variant']} | {scored} | {_rate_text(r)} | {_rate_text(r['scored_tasks'])} | {steps} | {failed} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
