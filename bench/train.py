"""Training throughput on this machine's CPU: samples/s per preset and the share of step time spent
assembling batches (target: under 10%).

    .venv/bin/python bench/train.py [--pool STORE] [--cpu-steps 300] [--paper-steps 6] [--threads 1]

`cpu` preset: the `state` pool given with --pool (e.g. a `seil demos` pool), else a synthetic one.
`paper` preset: BAKU at full size on a synthetic pool of two 128 px cameras (the real thing needs a
GPU; a short run). Timings come from the training loop itself (`timing` in the checkpoint: batch
assembly vs the whole step, model init and checkpoint writes excluded). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from seil_core.policy import read_checkpoint  # noqa: E402
from seil_core.store import Episode, EpisodeMeta, TrajectoryStore  # noqa: E402
from seil_core.train import train  # noqa: E402


def synthetic_pool(path: Path, *, rgb: bool, tasks: int = 4, episodes: int = 2, T: int = 120) -> str:
    """LIBERO-shaped episodes: proprio + ee + object states, and in rgb two 128 px cameras."""
    rng = np.random.default_rng(0)
    store = TrajectoryStore.create(path)
    for k in range(tasks):
        for _ in range(episodes):
            data = {
                "joint_states": rng.normal(size=(T, 7)),
                "gripper_states": rng.normal(size=(T, 2)),
                "ee_states": rng.normal(size=(T, 6)),
                "action": rng.uniform(-1, 1, (T, 7)),
            }
            if rgb:
                for cam in ("agentview_rgb", "eye_in_hand_rgb"):
                    data[cam] = rng.integers(0, 256, (T, 128, 128, 3), dtype=np.uint8)
            else:
                data["object_states"] = rng.normal(size=(T, 16))
            data = {key: v.astype(np.float32) if v.dtype != np.uint8 else v for key, v in data.items()}
            store.append(
                Episode(
                    data=data,
                    meta=EpisodeMeta(
                        task_index=k, task_name=f"task_{k}", instruction=f"do task {k}", source="expert", success=True
                    ),
                )
            )
    store.finalize()
    return str(path)


def run(name: str, pool: str, out: Path, preset: str, steps: int, threads: int) -> dict:
    t0 = time.perf_counter()
    ckpt = read_checkpoint(
        train(
            pool,
            out,
            preset=preset,
            steps=steps,
            progress=False,
            resume=False,
            threads=threads,
            overrides={"checkpoint_every": steps},
        )
    )
    wall = time.perf_counter() - t0
    cfg, timing = ckpt["config"], ckpt["timing"]
    n_params = sum(v.numel() for v in ckpt["model"].values())
    step_s = timing["total_s"] / timing["steps"]
    return {
        "run": name,
        "obs": cfg["obs_mode"],
        "params": n_params,
        "batch": cfg["batch_size"],
        "steps": steps,
        "ms_step": 1e3 * step_s,
        "samples_s": cfg["batch_size"] / step_s,
        "data_share": timing["data_s"] / timing["total_s"],
        "wall_s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pool", help="state-mode store for the cpu preset (default: synthetic)")
    ap.add_argument("--cpu-steps", type=int, default=300)
    ap.add_argument("--paper-steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (train's default: 1)")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cpu_pool = args.pool or synthetic_pool(tmp / "state.zarr", rgb=False)
        rows.append(
            run(
                f"cpu ({'pool ' + Path(args.pool).name if args.pool else 'synthetic'})",
                cpu_pool,
                tmp / "cpu",
                "cpu",
                args.cpu_steps,
                args.threads,
            )
        )
        rgb_pool = synthetic_pool(tmp / "rgb.zarr", rgb=True)
        rows.append(run("paper (synthetic 2x128 px)", rgb_pool, tmp / "paper", "paper", args.paper_steps, args.threads))
    print(f"torch threads: {args.threads}\n")
    print("| preset | obs | params | batch | steps | ms/step | samples/s | data loading | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['run']} | {r['obs']} | {r['params'] / 1e6:.2f} M | {r['batch']} | {r['steps']} | "
            f"{r['ms_step']:.1f} | {r['samples_s']:.0f} | {100 * r['data_share']:.1f}% | {r['wall_s']:.0f} |"
        )


if __name__ == "__main__":
    main()
