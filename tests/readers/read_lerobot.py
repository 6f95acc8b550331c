"""Open a LeRobotDataset v3.0 folder with LeRobot's own LeRobotDataset and dump what it yields.

Run in the reader venv (scripts/setup-readers.sh): python read_lerobot.py DATASET OUT.npz EPISODE...
Writes, for each episode asked for, every feature of its frames as LeRobotDataset returns them
(indexing the dataset frame by frame), plus the metadata LeRobot parsed, to OUT.npz / OUT.json."""

import json
import sys

from _cpu_torchvision import allow_cpu_torch

allow_cpu_torch()

import numpy as np  # noqa: E402
from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset  # noqa: E402

root, out, *episodes = sys.argv[1:]
ds = LeRobotDataset("local/seil-export", root=root, video_backend="torchcodec")
arrays = {}
for e in map(int, episodes):
    lo, hi = int(ds.meta.episodes[e]["dataset_from_index"]), int(ds.meta.episodes[e]["dataset_to_index"])
    frames = [ds[i] for i in range(lo, hi)]
    for k, v in frames[0].items():
        if hasattr(v, "numpy"):
            arrays[f"{e}/{k}"] = np.stack([f[k].numpy() for f in frames])
    arrays[f"{e}/task"] = np.array([f["task"] for f in frames])
np.savez(out, **arrays)
info = {
    "codebase_version": CODEBASE_VERSION,
    "dataset_version": ds.meta.info["codebase_version"],
    "fps": ds.fps,
    "num_episodes": ds.num_episodes,
    "num_frames": ds.num_frames,
    "camera_keys": ds.meta.camera_keys,
    "features": sorted(ds.features),
    "tasks": list(ds.meta.tasks.index),
    "stats_keys": sorted(ds.meta.stats),
    "episode_lengths": [int(ds.meta.episodes[i]["length"]) for i in range(ds.num_episodes)],
}
with open(out + ".json", "w") as f:
    json.dump(info, f)
