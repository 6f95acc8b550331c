"""Per-step MuJoCo states of a store's episodes, re-simulated: what robomimic's `demo/states` holds.

A store records each episode's start (official state index or fresh placement seed, E_aug offsets
and the seed that drew them, the start state's digest) and its actions, not the simulator state at
every step. Resetting the task's env as the episode was reset (the start's digest is checked) and
stepping its recorded actions gives a trajectory of states. It is not bit for bit the recorded one:
replays of a demo agree with each other exactly, but not with the recording made in a worker whose
env had run other episodes first (measured on libero_spatial scripted demos: observations apart by
1.5e-5 to 0.016 at the end; libero_object task 0 within 1e-6), so the recording depends on history
the flattened state does not hold. Every replayed step's observation is therefore compared with the
recorded one; the largest deviation is written beside the states (`states_max_obs_deviation`) and
in the export's note, and a replay beyond ATOL (a wrong start, another sim mode) is refused.

What a reset needs that an episode's metadata may not hold is read from the store that recorded it
(a rollout store's `rollout` attributes: its E_aug settings and sim mode), found through the
episode's provenance; an expert demo records its sim mode itself.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from seil_core.store import EpisodeMeta, StoreError

ATOL = 0.05  # largest |replayed - recorded| observation value (m, rad) accepted; beyond it: another episode


def _recording_attrs(meta: EpisodeMeta, store_path: Path, attrs: dict) -> dict:
    """The `rollout` attributes of the store that recorded the episode: this store's, or the one its
    provenance names (a pool's episodes were copied from rollout stores); {} when there is none."""
    if "rollout" in attrs:
        return attrs["rollout"]
    src = (meta.provenance or {}).get("store")
    if not src:
        return {}
    path = Path(src) if Path(src).is_absolute() else store_path.parent / src
    try:
        import zarr

        return dict(zarr.open_group(store=str(path), mode="r").attrs).get("rollout") or {}
    except Exception:  # the source store is gone: the episode's own metadata must do
        return {}


def reset_args(meta: EpisodeMeta, recording: dict) -> dict[str, Any]:
    """How the episode's env was reset (`LiberoEnv.reset` keyword arguments), or a StoreError saying
    what is missing."""
    from envs.eaug import EAug

    extra = meta.extra
    where = f"episode of {meta.task_name} ({meta.source}, round {meta.round})"
    placement = extra.get("placement_seed")
    index = meta.init_state_index if meta.init_state_index >= 0 else None
    if placement is None and index is None:
        raise StoreError(f"{where}: records neither an official state index nor a placement seed; cannot replay it")
    eaug = None
    if meta.eaug_offsets:
        settings = recording.get("eaug")
        if not settings:
            raise StoreError(
                f"{where}: has E_aug offsets but its recording store's E_aug settings are not found "
                f"(provenance {meta.provenance or 'none'}); cannot replay its start"
            )
        eaug = EAug(**settings)
    return {"init_state": index, "placement": placement, "eaug": eaug, "seed": meta.seed}


def simulate_states(
    store_path: str | Path,
    store,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[np.ndarray], list[float]]:
    """(T, S) flattened MuJoCo states [time, qpos, qvel] of every episode of `store` (an open,
    finished TrajectoryStore in state or rgb mode), state t being the one observation t was read
    from; and per episode the largest deviation of a replayed observation value from the recorded one."""
    import zarr

    from envs.libero_env import make

    store_path = Path(store_path)
    attrs = dict(zarr.open_group(store=str(store_path), mode="r").attrs)
    envs: dict[tuple, Any] = {}
    out: list[np.ndarray] = []
    worst: list[float] = []
    metas = store.metas()
    try:
        for i, ep in enumerate(store.iter_episodes()):
            meta = metas[i]
            recording = _recording_attrs(meta, store_path, attrs)
            suite = meta.extra.get("suite") or recording.get("suite")
            sim = meta.extra.get("sim") or recording.get("sim") or "fast"
            if not suite:
                raise StoreError(f"{store_path}: episode {i} ({meta.task_name}) does not record its suite")
            key = (suite, meta.task_index, sim)
            if key not in envs:
                envs[key] = make(suite, meta.task_index, obs="state", sim=sim, textures=False)
            env = envs[key]
            obs = env.reset(**reset_args(meta, recording))
            digest = meta.extra.get("start_digest")
            if digest and env.last_reset_info.get("start_digest") != digest:
                raise StoreError(
                    f"{store_path}: episode {i} ({meta.task_name}): the reset's start state is not the "
                    f"recorded one (digest {env.last_reset_info.get('start_digest')} vs {digest})"
                )
            compared = [k for k in obs if k in ep.data and ep.data[k].dtype != np.uint8]
            states = np.empty((len(ep), len(env.get_state())), np.float64)
            dev_max = 0.0
            for t, action in enumerate(ep.data["action"]):
                for k in compared:
                    dev = float(np.abs(np.asarray(obs[k], np.float64) - ep.data[k][t]).max())
                    if not dev <= ATOL:
                        raise StoreError(
                            f"{store_path}: episode {i} ({meta.task_name}) does not replay: {k} at step {t} "
                            f"is {dev:.3g} from the recorded value (tolerance {ATOL}; sim {sim!r}): not the "
                            "recorded episode, so no states are written"
                        )
                    dev_max = max(dev_max, dev)
                states[t] = env.get_state()
                obs, _, _ = env.step(action)
            out.append(states)
            worst.append(dev_max)
            if progress is not None:
                progress(i + 1, len(metas))
    finally:
        for env in envs.values():
            env.close()
    return out, worst
