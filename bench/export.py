"""Export and import time per 1,000 steps, for each format of `seil export`.

    .venv/bin/python bench/export.py [--repeats 3] [--rgb-episodes 6] [--dir DIR] [--out result.json]

Two pools: a state-mode pool the size of a libero_object 1-shot round-1 pool (14 episodes of
150-300 steps, the keys our rollouts record; tests/_pools.py's committed_size_pool), and an
rgb-mode pool (episodes of 200 steps with two 128x128 cameras that compress like renders,
bench/store.py's episodes). Each export (and the import back, where the format has one) runs
`--repeats` times into a fresh path; the median is reported, in seconds per 1,000 steps.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import _setup  # noqa: F401  (first: the repository before bench/ on sys.path)

sys.path.append(str(Path(__file__).resolve().parents[1] / "tests"))

from _pools import committed_size_pool  # noqa: E402
from store import make_episode  # noqa: E402  (bench/store.py: rendered-looking camera frames)

from seil_core.export import export_store, import_lerobot  # noqa: E402
from seil_core.store import TrajectoryStore, import_replay_buffer  # noqa: E402

IMPORTS = {"lerobot": import_lerobot, "replay": import_replay_buffer}


def timed(repeats: int, fn, *args) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--rgb-episodes", type=int, default=6)
    p.add_argument("--dir", default=None, help="scratch folder (default: a temporary one)")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        root = Path(tmp)
        pools = {"state": committed_size_pool(root / "state.zarr")}
        rgb = TrajectoryStore.create(root / "rgb.zarr")
        rgb.append_many([make_episode(i, 200) for i in range(args.rgb_episodes)])
        rgb.finalize()
        pools["rgb"] = str(root / "rgb.zarr")
        rows = []
        for mode, pool in pools.items():
            steps = TrajectoryStore.open(pool, "r").n_steps
            for fmt in ("lerobot", "robomimic", "replay"):
                ext = {"robomimic": ".hdf5", "replay": ".zarr"}.get(fmt, "")
                out = root / f"{mode}-{fmt}{ext}"
                row = {"pool": mode, "format": fmt, "steps": steps}
                row["export_s_per_1k"] = timed(args.repeats, export_store, pool, fmt, out) / steps * 1000
                files = [f for f in out.rglob("*") if f.is_file()] if out.is_dir() else [out]
                row["bytes"] = sum(f.stat().st_size for f in files)
                if fmt in IMPORTS:
                    back = root / f"{mode}-{fmt}-back.zarr"
                    row["import_s_per_1k"] = timed(args.repeats, IMPORTS[fmt], out, back) / steps * 1000
                rows.append(row)
                imp = f"  import {row['import_s_per_1k']:.3f} s" if "import_s_per_1k" in row else ""
                print(
                    f"{mode:5s} {fmt:9s} {steps:5d} steps  export {row['export_s_per_1k']:.3f} s / 1k steps{imp}"
                    f"  ({row['bytes'] / 1e6:.1f} MB)",
                    flush=True,
                )
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
