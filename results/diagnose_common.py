"""What the diagnosis scripts (results/diagnose_*.py) share: training and evaluating a policy with a
committed run's own settings, as its train-policy and evaluate stages did (flows/stages.py), so an
arm pairs episode by episode with the run's committed rounds."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def train_like_run(cfg, pool: str | Path, out: str | Path, *, seed: int, steps: int, init_from: str | None = None):
    """seil_core.train.train on `pool` with the run's policy section, one thread; its checkpoint."""
    from seil_core.train import train

    return train(
        str(pool),
        str(out),
        preset=cfg.policy.preset,
        steps=steps,
        seed=seed,
        resume=True,
        progress=False,
        overrides={"obs_mode": cfg.obs, **cfg.policy.overrides()},
        threads=1,
        init_from=init_from,
    )


def evaluate_like_run(cfg, ckpt: str | Path, *, eaug=None, workers: int = 2) -> dict:
    """The base model of `ckpt` on the run's evaluation episodes (its seed, tasks, episodes per task,
    horizon, sim; `eaug` None: the official view); the record's policy path relative to the repo."""
    from seil_core.evaluate import evaluate

    r = evaluate(
        str(ckpt),
        cfg.suite,
        ema=False,
        tasks=cfg.tasks,
        episodes=cfg.eval.episodes,
        eaug=eaug,
        workers=workers,
        seed=cfg.seed,
        horizon=cfg.horizon,
        progress=None,
        sim=cfg.sim,
    )
    r["policy"] = str(Path(r["policy"]).resolve().relative_to(ROOT))  # records hold no absolute paths
    return r


def rate_text(eps: list[dict]) -> str:
    """A success rate of evaluation episodes: percent [95% Wilson interval] (n=...)."""
    from seil_core.stats import wilson

    k = sum(bool(e["success"]) for e in eps)
    lo, hi = wilson(k, len(eps))
    return f"{100 * k / len(eps):.1f} [{100 * lo:.1f}, {100 * hi:.1f}] (n={len(eps)})"


def diff_text(a: list[dict], b: list[dict]) -> str:
    """`a` minus `b`, paired by episode: points [95% bootstrap interval] (McNemar p), verdict."""
    from seil_core.stats import pair_outcomes, paired_difference, verdict

    d = paired_difference({0: pair_outcomes(a, b)})
    interval = f"{100 * d.mean:+.1f} [{100 * d.lo:+.1f}, {100 * d.hi:+.1f}]"
    return f"{interval} (McNemar p {d.mcnemar_p:.2g}), {verdict(d.lo, d.hi)}"


def write_table(folder: Path, lines: list[str], check: bool = False) -> None:
    """A diagnosis's table: printed, and written to `folder`/table.md (what results/README.md quotes).
    `check`: write nothing; exit non-zero when the committed table.md is not this one."""
    text = "\n".join(lines) + "\n"
    print(text)
    if check:
        committed = folder / "table.md"
        if not committed.exists() or committed.read_text() != text:
            raise SystemExit(f"{committed}: not the table the committed records make (above)")
        return
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "table.md").write_text(text)
