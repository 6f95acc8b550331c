"""A store as a robomimic HDF5 dataset (the layout of robomimic's and LIBERO's demo files)::

    out.hdf5
      data/              attrs: total (steps), env_args (JSON: env_name, type, env_kwargs, tasks),
      |                         seil_store, seil_fingerprint
      |-- demo_<i>/      attrs: num_samples, model_file absent; one per store episode, in order, with
      |   |                     its provenance (source, round, model, task, E_aug offsets, confidence, seed)
      |   |-- actions    (T, 7)
      |   |-- obs/<key>  every observation key under the store's (LIBERO's) name: joint_states,
      |   |              gripper_states, ee_states, object_states, agentview_rgb, eye_in_hand_rgb
      |   |-- next_obs/<key>  obs shifted by one step, the last repeated (robomimic loads it by default)
      |   |-- rewards    (T,) 1 at the last step of a successful episode, else 0 (sparse, as LIBERO's)
      |   |-- dones      (T,) 1 at the last step
      |   `-- states     (T, S) flattened MuJoCo states [time, qpos, qvel]: with `states=True`, re-simulated
      |                  from the episode's recorded start and actions, every step checked against the
      |                  recorded observation (resim.py); or a 'states' key the store holds
      `-- mask/<filter>  demo names: expert, base, ema, success, failure, round_<k>, task_<i>

robomimic's `SequenceDataset(hdf5_path, obs_keys, dataset_keys, filter_by_attribute=...)` reads it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from seil_core.store import atomic_output

from .common import ExportResult, open_source, provenance_row

ENV_TYPE_ROBOSUITE = 1  # robomimic's EnvType.ROBOSUITE_TYPE: LIBERO's envs are robosuite envs
STATES_KEY = "states"  # a store key holding per-step flattened MuJoCo states, exported as demo/states


def export_robomimic(store_path: str | Path, out: str | Path, *, states: bool = False, progress=None) -> ExportResult:
    """Write the finished store at `store_path` as a robomimic HDF5 file at `out` (replaced if it
    exists). `states`: re-simulate every episode for `demo/states` (the simulator, ~1 s per episode;
    `progress(done, total)` after each)."""
    import h5py

    store = open_source(store_path)
    metas = store.metas()
    simulated, worst = None, []
    if states and STATES_KEY not in store.keys:
        from .resim import simulate_states

        simulated, worst = simulate_states(store_path, store, progress)
    obs_keys = sorted(k for k in store.keys if k not in ("action", STATES_KEY))
    suites = sorted({m.extra.get("suite", "") for m in metas} - {""})
    tasks = {m.task_index: {"task_name": m.task_name, "instruction": m.instruction} for m in metas}
    env_args = {
        "env_name": metas[0].task_name if len(tasks) == 1 else "libero",
        "type": ENV_TYPE_ROBOSUITE,
        "env_kwargs": {
            "suite": suites[0] if len(suites) == 1 else suites,
            "obs_mode": metas[0].extra.get("obs_mode", "state"),
            "sim": metas[0].extra.get("sim", ""),
            "controller": "OSC_POSE",
            "control_freq": 20,
        },
        "tasks": {str(k): v for k, v in sorted(tasks.items())},
    }
    masks: dict[str, list[str]] = {}
    with atomic_output(out) as tmp, h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        data.attrs["total"] = store.n_steps
        data.attrs["env_args"] = json.dumps(env_args)
        data.attrs["seil_store"] = str(store_path)
        data.attrs["seil_fingerprint"] = store.fingerprint or ""
        for i, ep in enumerate(store.iter_episodes()):
            name = f"demo_{i}"
            g = data.create_group(name)
            T = len(ep)
            g.attrs["num_samples"] = T
            for k, v in provenance_row(ep.meta).items():
                g.attrs[k] = v
            g.create_dataset("actions", data=ep.data["action"])
            if STATES_KEY in ep.data:
                g.create_dataset("states", data=ep.data[STATES_KEY])
            elif simulated is not None:
                g.create_dataset("states", data=simulated[i])
                g.attrs["states_max_obs_deviation"] = worst[i]
            rewards = np.zeros(T, np.float64)
            rewards[-1] = float(ep.meta.success)
            dones = np.zeros(T, np.int64)
            dones[-1] = 1
            g.create_dataset("rewards", data=rewards)
            g.create_dataset("dones", data=dones)
            for k in obs_keys:
                x = ep.data[k]
                image = x.dtype == np.uint8 and x.ndim == 4
                opts = {"compression": "gzip", "compression_opts": 4, "chunks": (1, *x.shape[1:])} if image else {}
                g.create_dataset(f"obs/{k}", data=x, **opts)
                g.create_dataset(f"next_obs/{k}", data=np.concatenate([x[1:], x[-1:]]), **opts)
            m = ep.meta
            for mask in (
                m.source,
                "success" if m.success else "failure",
                f"round_{m.round}",
                f"task_{m.task_index}",
            ):
                masks.setdefault(mask, []).append(name)
        for mask, names in sorted(masks.items()):
            f.create_dataset(f"mask/{mask}", data=np.array(names, dtype="S"))
    notes = []
    if simulated is not None:
        notes.append(
            "demo/states re-simulated from each episode's recorded start and actions: not bit for bit the "
            f"recording; its observations within {max(worst):.2g} of the recorded ones (each demo's attrs: "
            "states_max_obs_deviation)"
        )
    elif STATES_KEY not in store.keys:
        notes.append(
            "demo/states is absent: the store holds no per-step MuJoCo states (it records each episode's "
            "start); `seil export --format robomimic --states` re-simulates them (needs the simulator)"
        )
    if len(tasks) > 1:
        notes.append(
            f"robomimic's env_args name one env; this file holds {len(tasks)} tasks: env_args['tasks'] "
            "lists them and each demo's attrs name its own (task_index, task_name, instruction); filter "
            "with mask/task_<i>"
        )
    if store.first_frame_shape is not None:
        notes.append("first frames (the selector's input) are not written; obs/ holds the episodes' own observations")
    notes.append("per-episode provenance is in each demo's attrs (eaug_offsets, provenance, extra as JSON strings)")
    return ExportResult(str(out), len(store), store.n_steps, notes)
