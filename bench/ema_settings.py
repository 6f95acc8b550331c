"""M_aug's EMA settings for the cpu preset: how different from the base model is each EMA?

Trains the cpu preset once on a pool (the cosine lr of `seil_core.train`, the same batches) and
tracks several EMA copies of the same run side by side, then reports for each: the mean action
distance to the base model over the pool (`seil_core.ema.action_distance`, raw action units) and
its L1 loss on the pool's normalised actions (every window, eval mode), beside the base model's.

    .venv/bin/python bench/ema_settings.py POOL.zarr [--steps 3000] [--seed 0]

A setting is NAME=TAU[:WARMUP] (seil_core/ema.py: none, timm, debias; default none), e.g.
`paper=0.999` (the paper's), `timm=0.999:timm`. `--reference-seed N` also trains a second base model
with seed N on the same pool: the distance between two training seeds' base models, for scale.
The numbers measured for the cpu preset's choice are in policy_config.py's docstring.
"""

from __future__ import annotations

import argparse  # noqa: E402
import time  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)
import torch  # noqa: E402

from seil_core.dataset import PoolData  # noqa: E402
from seil_core.ema import EMA, action_distance  # noqa: E402
from seil_core.policy import BakuPolicy  # noqa: E402
from seil_core.policy_config import PolicyConfig  # noqa: E402
from seil_core.store import open_finished  # noqa: E402
from seil_core.train import _loss, lr_at  # noqa: E402

DEFAULT = ["timm=0.999:timm", "paper=0.999", "d999=0.999:debias", "d9993=0.9993:debias", "d998=0.998:debias"]


@torch.no_grad()
def pool_loss(model: BakuPolicy, data: PoolData) -> float:
    model.eval()
    losses = [float(_loss(model, batch, model.config.loss)) for batch in data.every_window()]
    model.train()
    return sum(losses) / len(losses)


def train_with_emas(config: PolicyConfig, data: PoolData, seed: int, settings: list[str]):
    """The base model after `config.steps` steps (seil_core.train's loop) and an EMA per setting."""
    torch.manual_seed(seed)
    model = BakuPolicy(config, len(data.tasks.indices), data.lowdim_dims)
    emas = {}
    for spec in settings:
        name, _, rest = spec.partition("=")
        tau, _, warm = rest.partition(":")
        emas[name] = EMA(model, float(tau), warmup=warm or "none")
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    generator = torch.Generator().manual_seed(seed)
    model.train()
    for step in range(config.steps):
        loss = _loss(model, data.sample(config.batch_size, generator), config.loss)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        for group in optimizer.param_groups:
            group["lr"] = lr_at(config, step)
        optimizer.step()
        for ema in emas.values():
            ema.update(model)
    return model, emas


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pool", help="a finished trajectory store (e.g. `seil demos` output)")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reference-seed", type=int, default=None, help="train a second base model with this seed")
    ap.add_argument("settings", nargs="*", default=DEFAULT, help="NAME=TAU[:WARMUP] (default: %(default)s)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    config = PolicyConfig.preset("cpu", obs_mode="state", steps=args.steps, lang_encoder="learned")
    data = PoolData(open_finished(args.pool), config)
    t0 = time.perf_counter()
    model, emas = train_with_emas(config, data, args.seed, args.settings)
    reference = None if args.reference_seed is None else train_with_emas(config, data, args.reference_seed, [])[0]
    print(
        f"pool {args.pool}: {data.n_episodes} episodes, {data.n_steps} steps; {config.steps} steps in "
        f"{time.perf_counter() - t0:.0f} s"
    )
    print(f"{'model':>8} {'final decay':>11} {'distance to base':>16} {'pool L1':>8}")
    print(f"{'base':>8} {'-':>11} {0.0:16.4f} {pool_loss(model, data):8.4f}")
    if reference is not None:
        d = action_distance(model, reference, data)
        print(f"{f'seed {args.reference_seed}':>8} {'-':>11} {d:16.4f} {pool_loss(reference, data):8.4f}")
    for name, ema in emas.items():
        d = action_distance(model, ema.model, data)
        print(f"{name:>8} {ema.decay():11.4f} {d:16.4f} {pool_loss(ema.model, data):8.4f}", flush=True)


if __name__ == "__main__":
    main()
