"""Open a Zarr ReplayBuffer the way diffusion_policy's ReplayBuffer does, with zarr 2, and dump it.

diffusion_policy is not on PyPI, so its class cannot be installed; this follows its
`ReplayBuffer.create_from_path` / `copy_from_path` / `get_episode` on the same library (zarr 2,
as diffusion_policy pins): `zarr.open(path, 'r')`, the checks its constructor asserts (data/,
meta/, meta/episode_ends, every data array episode_ends[-1] long), a copy of the whole store into
a `zarr.MemoryStore` with `zarr.copy_store`, and episode i as data[key][ends[i-1]:ends[i]].

Run in the reader venv: python read_replay.py STORE.zarr OUT.npz"""

import json
import sys

import numpy as np
import zarr

path, out = sys.argv[1:]
src = zarr.open(path, "r")
assert int(zarr.__version__.split(".")[0]) == 2, zarr.__version__
assert "data" in src and "meta" in src and "episode_ends" in src["meta"]
ends = src["meta"]["episode_ends"][:]
for key, value in src["data"].items():
    assert value.shape[0] == ends[-1], (key, value.shape, ends[-1])
mem = zarr.MemoryStore()
zarr.copy_store(source=src.store, dest=mem, source_path="/meta", dest_path="/meta")
zarr.copy_store(source=src.store, dest=mem, source_path="/data", dest_path="/data")
root = zarr.group(store=mem)
ends = root["meta"]["episode_ends"][:]
arrays = {}
for i in range(len(ends)):
    start = 0 if i == 0 else int(ends[i - 1])
    for key, value in root["data"].items():
        arrays[f"{i}/{key}"] = value[start : int(ends[i])]
np.savez(out, **arrays)
with open(out + ".json", "w") as f:
    json.dump({"episode_ends": ends.tolist(), "keys": sorted(root["data"]), "zarr": zarr.__version__}, f)
