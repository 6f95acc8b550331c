"""Issue 19: is round 0 under-trained? Fine-tuned, the control (round 0's weights trained on, on the
same 10 demos, 2000 more steps a round) rose from round 0 at both seeds (64 -> 66 -> 65, 44 -> 48 ->
60), as much as SEIL fine-tuned did. If round 0's 2000 steps leave the demos under-fitted, the
fine-tuned rows' gains are the steps', a longer-trained baseline is the fair one, and the pool's
effect must be read against it.

For each run seed S (cpu-evolve libero_object 1 shot, after the arm fix): the run's 10 demos trained
from scratch with the run's policy section, one thread, training seed S (round 0's), for each step
count below (the learning-rate schedule spans the whole count); the base model evaluated on the
run's 100 official-view episodes (states 0-9 of each task), paired episode by episode
(seil_core.stats.paired_difference) with the 2000-step arm (this machine's round 0) and with the
committed fine-tuned control's round 2 (6000 steps on the same demos, in three schedules).

    .venv/bin/python results/diagnose_steps.py [--seeds 0,1,2] [--steps 2000,4000,6000]

The demos are the run's `demos.zarr` under artifacts/ when a cpu-evolve run of that seed is there,
else re-made by the expert-demos stage's own code (flows.stages.demos_body) with the run's config.
Training repeats bit for bit on one machine, not across machines (results/README.md), so the
2000-step arm is this machine's round 0 and every arm is paired with it. Writes
results/diagnose/steps/seedS/stepsN/eval-base.json and table.md; an arm whose evaluation exists is
not re-run. Checkpoints and re-made demos go under artifacts/diagnose/steps/ (not committed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ART = ROOT / "artifacts"
OUT = ROOT / "results" / "diagnose" / "steps"
ROWS = ("control", "seil", "seil-finetune", "control-finetune")


def run_name(row: str, seed: int) -> str:
    return f"cpu-evolve-libero_object-1shot-{row}-seed{seed}"


def committed_eval(row: str, seed: int, round_: int) -> list[dict]:
    path = ROOT / "results" / "runs" / run_name(row, seed) / f"round-{round_:03d}" / "eval-base.json"
    return json.loads(path.read_text())["official"]["episodes"]


def demos_for(cfg, seed: int) -> Path:
    """The run's demos: a cpu-evolve run's demos.zarr of this seed under artifacts/, else re-made."""
    from seil_core.store import open_finished

    for row in ROWS:
        path = ART / "runs" / run_name(row, seed) / "demos.zarr"
        try:
            open_finished(str(path))
        except Exception:  # absent or unfinished: the next candidate
            continue
        return path
    from flows.stages import demos_body

    path = ART / "diagnose" / "steps" / f"seed{seed}" / "demos.zarr"
    try:
        open_finished(str(path))
    except Exception:
        print(f"seed {seed}: re-making the run's demos ({path})", flush=True)
        demos_body(cfg, str(path))
    return path


def checks(seed: int, ref: int) -> None:
    """What the arms stand on, written to results/diagnose/steps/seedS/checks.txt where this machine
    still holds the files: the demos' start digests against the committed run's manifest, and the
    reference arm's weights against the run's round 0 when that run was made here (its checkpoint
    under artifacts/)."""
    import torch

    from seil_core.policy import read_checkpoint
    from seil_core.store import open_finished

    lines = []
    path = OUT / f"seed{seed}" / "checks.txt"
    if path.exists():
        lines = path.read_text().splitlines()
    manifest = json.loads((ROOT / "results" / "runs" / run_name("control", seed) / "init_states.json").read_text())
    committed = [e["start_digest"] for e in manifest["demos"]["demos.zarr"]]
    for demos in [ART / "runs" / run_name(row, seed) / "demos.zarr" for row in ROWS] + [
        ART / "diagnose" / "steps" / f"seed{seed}" / "demos.zarr"
    ]:
        try:
            store = open_finished(str(demos))
        except Exception:
            continue
        mine = [m.extra.get("start_digest") for m in store.metas()]
        lines.append(
            f"demos {demos.relative_to(ROOT)}: {len(mine)} episodes, start digests "
            + ("identical to" if mine == committed else "DIFFER from")
            + f" the committed manifest of {run_name('control', seed)}"
        )
        break
    mine_ckpt = ART / "diagnose" / "steps" / f"seed{seed}" / f"steps{ref}" / f"checkpoint-{ref}.pt"
    for row in ROWS:
        theirs = ART / "runs" / run_name(row, seed) / "round-000" / "policy" / f"checkpoint-{ref}.pt"
        if mine_ckpt.exists() and theirs.exists():
            a, b = read_checkpoint(mine_ckpt)["model"], read_checkpoint(theirs)["model"]
            same = a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in b)
            lines.append(
                f"{ref}-step arm weights {'identical to' if same else 'DIFFER from'} round 0's of "
                f"{run_name(row, seed)} (made on this machine)"
            )
            break
    if lines:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(dict.fromkeys(lines)) + "\n")
        print("\n".join(dict.fromkeys(lines)), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="run seeds (cpu-evolve runs committed under results/runs)")
    ap.add_argument("--steps", default="2000,4000,6000", help="training steps per arm; the first is the reference")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    from diagnose_common import diff_text, evaluate_like_run, rate_text, train_like_run, write_table

    from seil_core.config import RunConfig
    from seil_core.stats import pair_outcomes, paired_difference, verdict

    seeds = [int(s) for s in args.seeds.split(",") if s]
    steps = [int(s) for s in args.steps.split(",") if s]
    if not steps or any(n <= 0 for n in steps):
        sys.exit(f"--steps {args.steps}: expected positive step counts, the first the reference")
    arms: dict[int, dict[int, list[dict]]] = {}
    for seed in seeds:
        run = run_name("control-finetune", seed)
        config = ROOT / "results" / "runs" / run / "config.yaml"
        if not config.exists():
            sys.exit(f"{config}: missing; `bash results/run.sh` (cpu-evolve seed {seed}) makes it")
        cfg = RunConfig.from_yaml(config)
        demos = None
        for n in steps:
            out = OUT / f"seed{seed}" / f"steps{n}"
            path = out / "eval-base.json"
            if not path.exists():
                demos = demos or demos_for(cfg, seed)
                ckpt = train_like_run(
                    cfg, demos, ART / "diagnose" / "steps" / f"seed{seed}" / f"steps{n}", seed=seed, steps=n
                )
                r = evaluate_like_run(cfg, ckpt, workers=args.workers)
                print(f"seed {seed}, {n} steps: {r['mean_success_rate']:.1%} in {r['wall_seconds']:.0f} s", flush=True)
                out.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps({"official": r}, indent=1))
            arms.setdefault(seed, {})[n] = json.loads(path.read_text())["official"]["episodes"]
        checks(seed, steps[0])

    rate, diff = rate_text, diff_text

    def pooled(pairs: dict[int, list]) -> str:
        d = paired_difference(pairs)
        n = sum(len(p[0]) for p in pairs.values())
        interval = f"{100 * d.mean:+.1f} [{100 * d.lo:+.1f}, {100 * d.hi:+.1f}]"
        return f"{interval}, {n} pairs ({len(pairs)} seeds), {verdict(d.lo, d.hi)}"

    ref = steps[0]
    lines = [
        "Base model, official view, the run's 100 episodes; the run's 10 demos trained from scratch with the",
        f"run's training seed for each step count; differences paired by episode with the {ref}-step arm",
        "(this machine's round 0) and with the committed fine-tuned control's round 2 (6000 steps in three",
        "schedules), 95% bootstrap interval.",
        "",
        f"| run seed | what | success [95% Wilson] | minus the {ref}-step arm | minus control fine-tuned, round 2 |",
        "|---|---|---|---|---|",
    ]
    for seed in seeds:
        base = arms[seed][ref]
        cft = committed_eval("control-finetune", seed, 2)
        r0 = committed_eval("control", seed, 0)
        lines.append(f"| {seed} | round 0 (committed) | {rate(r0)} | {diff(r0, base)} | {diff(r0, cft)} |")
        lines.append(f"| {seed} | control fine-tuned, round 2 (committed) | {rate(cft)} | {diff(cft, base)} | - |")
        for n, eps in sorted(arms[seed].items()):
            other = "-" if n == ref else diff(eps, base)
            lines.append(f"| {seed} | {n} steps, this script | {rate(eps)} | {other} | {diff(eps, cft)} |")
    lines += [
        "",
        "Pooled over the seeds (mean of the seeds' differences, bootstrap over seeds then pairs, widened to",
        "Student's t over the seeds where that is wider):",
        "",
    ]
    for n in steps[1:]:
        pairs = {s: pair_outcomes(arms[s][n], arms[s][ref]) for s in seeds}
        lines.append(f"- {n} steps minus {ref}: {pooled(pairs)}")
    for n in steps:
        pairs = {s: pair_outcomes(arms[s][n], committed_eval("control-finetune", s, 2)) for s in seeds}
        lines.append(f"- {n} steps minus control fine-tuned, round 2: {pooled(pairs)}")
    write_table(OUT, lines)


if __name__ == "__main__":
    main()
