"""Fidelity of the fast simulation: the scripted experts' success on every task of the four suites
from the same official initial states, `fast` (envs/fast_sim.py) vs `exact` (robosuite's step),
closed loop (each mode runs its own expert episode), with the number of episodes whose verdicts
differ. Runs `bench/experts.py --sim both` per suite and writes the tables, headed by what was
measured, the command and the date, to a markdown file.

    python bench/fidelity.py [--suites libero_spatial ...] [--init-states 5] [--workers 2]
                             [--all-tasks] [--out-dir bench/out] [--doc docs/fidelity.md] [--resume]
                             [--note TEXT]

Tasks without a reliable expert (bench/experts.py NO_RELIABLE_EXPERT: libero_goal 3, 5, libero_10
3, 9) are listed as such and not run, unless `--all-tasks` (then they are run, marked, and left
out of the summary's figures of tasks with an expert). Each suite's JSON is
`OUT_DIR/fidelity_<suite>.json` (bench/experts.py's format); `--resume` reuses a suite's JSON made
by the same bench/experts.py command instead of running it again.
"""

from __future__ import annotations

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402
import time  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)
import experts  # noqa: E402  (bench/experts.py)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def pct(k: int, n: int) -> str:
    return f"{k}/{n} ({100 * k / max(n, 1):.1f}%)"


def summary_line(result: dict) -> str:
    """One suite: expert success fast vs exact, verdict differences, over the tasks with an
    expert (and over all tasks where some have none)."""
    s, w = result["summary"], result["summary_with_expert"]
    no_expert = [t["index"] for t in result["tasks"] if t["no_reliable_expert"]]
    if result.get("not_run"):
        note = f"tasks {', '.join(map(str, result['not_run']))}: no reliable expert, not run"
        return (
            f"| {result['suite']} | {w['tasks']} | {pct(w['fast_successes'], w['episodes'])} | "
            f"{pct(w['exact_successes'], w['episodes'])} | {w['verdicts_differ']} / {w['episodes']} | {note} |"
        )
    line = (
        f"| {result['suite']} | {w['tasks']} | {pct(w['fast_successes'], w['episodes'])} | "
        f"{pct(w['exact_successes'], w['episodes'])} | {w['verdicts_differ']} / {w['episodes']} |"
    )
    if no_expert:
        line += (
            f" tasks {', '.join(map(str, no_expert))}: no reliable expert; all {s['tasks']} tasks: fast "
            f"{s['fast_successes']}/{s['episodes']}, exact {s['exact_successes']}/{s['episodes']}, "
            f"verdicts differ {s['verdicts_differ']} |"
        )
    else:
        line += " |"
    return line


def commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "envs"], cwd=ROOT, capture_output=True, text=True)
        return out.stdout.strip() + (" (envs/ modified)" if dirty.stdout.strip() else "")
    except OSError:
        return "unknown"


def measured_at(results: list[dict]) -> str:
    """The commit(s) the suites ran at: each suite's at its start and its end."""
    seen = []
    for r in results:
        for c in (r.get("commit_start", "unknown"), r.get("commit_end", "unknown")):
            if c not in seen:
                seen.append(c)
    if len(seen) == 1:
        return "commit " + seen[0]
    return "commits " + " -> ".join(seen) + " (the tree changed during the run)"


def document(command: str, results: list[dict], wall_s: float, init_states: int, workers: int, note: str = "") -> str:
    from envs.suites import list_tasks

    date = datetime.date.today().isoformat()
    states = "official initial state 0" if init_states == 1 else f"official initial states 0..{init_states - 1}"
    lines = [
        "# Fidelity of the fast simulation",
        "",
        f"The scripted experts (`envs/experts/`) run closed loop from the same {states}",
        "of every task in both sim modes of `envs/libero_env.py`: `fast` (the default,",
        "`envs/fast_sim.py`: one MuJoCo pass per physics substep) and `exact` (robosuite's own step).",
        "Each mode runs its own episode (the expert reads the simulator every step, so its actions follow",
        "each mode's states); success is LIBERO's check, ever true within the 600-step horizon (an",
        "episode ends at its first success, so mean steps is the step of the first success).",
        '"Verdicts differ" counts the episodes (task, initial state) that one mode solved and the other',
        "did not. Tasks without a reliable expert (docs/libero.md) are not run (listed under their",
        "suite's table; with `--all-tasks` they are run, marked, and left out of the summary's figures).",
        "The short fixed-action and replayed-expert checks are `tests/test_fast_sim.py`.",
        "",
        f"`{command}`",
        "",
        f"Measured {date} at {measured_at(results)}: {sum(r['summary']['episodes'] for r in results)}",
        f"episodes per mode in {wall_s / 60:.0f} min of wall time, {workers} worker processes on a 2-core",
        "machine shared with other jobs.",
        "",
        *([*textwrap.wrap(note, 100), ""] if note else []),
        "| suite | tasks run | expert success fast | expert success exact | verdicts differ | |",
        "|---|---|---|---|---|---|",
        *[summary_line(r) for r in results],
        "",
    ]
    several = len({(r.get("commit_start"), r.get("commit_end")) for r in results}) > 1
    for r in results:
        lines += [f"## {r['suite']}", "", r["markdown"], ""]
        if several:
            at = r.get("commit_start", "unknown")
            if r.get("commit_end", at) != at:
                at += " -> " + r["commit_end"]
            lines += [f"Run at commit {at}.", ""]
        if r.get("not_run"):
            names = {t.index: t.name for t in list_tasks(r["suite"])}
            lines += [
                "Not run, no reliable scripted expert (docs/libero.md): "
                + "; ".join(f"{i}: {names[i]}" for i in r["not_run"])
                + ".",
                "",
            ]
    return "\n".join(lines)


def strip_options(argv: list[str]) -> list[str]:
    """The arguments less --resume and --note (they change how the document is made, not what it
    measures)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--note":
            skip = True
        elif a != "--resume" and not a.startswith("--note="):
            out.append(a)
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    from envs.suites import SUITES

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suites", nargs="+", default=list(SUITES), choices=SUITES)
    p.add_argument("--init-states", type=int, default=5, help="the first N official initial states of every task")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--all-tasks", action="store_true", help="also run the tasks without a reliable expert")
    p.add_argument("--out-dir", default="bench/out")
    p.add_argument("--doc", default="docs/fidelity.md", help="markdown output ('' for none)")
    p.add_argument("--resume", action="store_true", help="reuse a suite's JSON made by the same command")
    p.add_argument("--note", default="", help="a paragraph for the markdown, after the measurement line")
    args = p.parse_args(argv)
    # --resume gives what the same command without it gives: the table shows that command
    command = "python bench/fidelity.py " + " ".join(
        shlex.quote(a) for a in strip_options(argv if argv is not None else sys.argv[1:])
    )
    t0 = time.time()
    results = []
    for suite in args.suites:
        out = os.path.join(args.out_dir, f"fidelity_{suite}.json")
        sub = [
            "--suite", suite, "--init-states", str(args.init_states), "--workers", str(args.workers),
            "--sim", "both", "--out", out,
        ]  # fmt: skip
        skipped = () if args.all_tasks else experts.NO_RELIABLE_EXPERT.get(suite, ())
        if skipped:
            sub += ["--tasks", *(str(t) for t in range(10) if t not in skipped)]
        sub_command = "python bench/experts.py " + " ".join(shlex.quote(a) for a in sub)
        if args.resume and os.path.exists(out):
            with open(out) as f:
                result = json.load(f)
            if result.get("command") == sub_command:
                print(f"{suite}: reusing {out}", file=sys.stderr, flush=True)
                results.append({"not_run": list(skipped), **result})
                continue
        print(f"{suite}: {sub_command}", file=sys.stderr, flush=True)
        start = commit()
        result = {**experts.main(sub), "not_run": list(skipped), "commit_start": start, "commit_end": commit()}
        with open(out, "w") as f:  # bench/experts.py's JSON, with the commits and the tasks not run
            json.dump(result, f, indent=1)
        results.append(result)
    wall_s = sum(r["wall_s"] for r in results)  # each suite's own run (also those reused)
    print(f"{time.time() - t0:.0f} s in this run", file=sys.stderr)
    text = document(command, results, wall_s, args.init_states, args.workers, args.note)
    print(text)
    if args.doc:
        os.makedirs(os.path.dirname(os.path.abspath(args.doc)), exist_ok=True)
        with open(args.doc, "w") as f:
            f.write(text)
    return results


if __name__ == "__main__":
    errors = [e for r in main() for e in experts.episode_details(r) if e["outcome"] == "error"]
    if errors:
        sys.exit(f"error: {len(errors)} episodes raised instead of running (counted as failures above)")
