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
