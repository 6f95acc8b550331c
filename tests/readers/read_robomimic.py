"""Open a robomimic HDF5 file with robomimic's own SequenceDataset and dump what it yields.

Run in the reader venv: python read_robomimic.py FILE OUT.npz FILTER|- LOWDIM_KEYS RGB_KEYS
(keys comma-separated, '-' for none). Every sample of the dataset (seq_length 1) is fetched with
__getitem__, so OUT.npz holds per demo (in the order robomimic lists them) its obs/<key>,
actions, rewards and dones as robomimic returns them, plus the demos robomimic chose."""

import json
import sys

import numpy as np
import robomimic.utils.obs_utils as ObsUtils
from robomimic.utils.dataset import SequenceDataset

path, out, filt, low_dim, rgb = sys.argv[1:]
low_dim = [k for k in low_dim.split(",") if k and k != "-"]
rgb = [k for k in rgb.split(",") if k and k != "-"]
ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": low_dim, "rgb": rgb}})
ds = SequenceDataset(
    hdf5_path=path,
    obs_keys=low_dim + rgb,
    dataset_keys=["actions", "rewards", "dones"],
    seq_length=1,
    filter_by_attribute=None if filt == "-" else filt,
    hdf5_cache_mode="low_dim",
)
arrays = {}
for d in ds.demos:
    start, n = ds._demo_id_to_start_indices[d], ds._demo_id_to_demo_length[d]
    items = [ds[i] for i in range(start, start + n)]
    for k in low_dim + rgb:
        arrays[f"{d}/obs/{k}"] = np.stack([it["obs"][k][0] for it in items])
        arrays[f"{d}/next_obs/{k}"] = np.stack([it["next_obs"][k][0] for it in items])
    for k in ("actions", "rewards", "dones"):
        arrays[f"{d}/{k}"] = np.stack([it[k][0] for it in items])
np.savez(out, **arrays)
with open(out + ".json", "w") as f:
    env_args = json.loads(ds.hdf5_file["data"].attrs["env_args"])
    json.dump({"demos": list(ds.demos), "n_samples": len(ds), "env_args": env_args}, f)
ds.close_and_delete_hdf5_handle()
