"""Bringing a diffusion_policy ReplayBuffer (Zarr v2 or v3) in as a finished trajectory store."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import fsspec
import numpy as np
import pydantic
import zarr

from .outputs import _write_batched, atomic_output
from .schema import Episode, EpisodeMeta, StoreError, _errors
from .storage import _BlockReader, _zarr_store
from .trajectories import TrajectoryStore


def import_replay_buffer(
    src_path: str | Path,
    out: str | Path,
    *,
    task_index: int = 0,
    task_name: str = "",
    instruction: str = "",
    source: Literal["expert", "base", "ema"] = "expert",
    action_key: str = "action",
    success: bool = True,
    first_frame_key: str | None = None,
    storage_options: dict | None = None,
) -> TrajectoryStore:
    """Read a diffusion_policy ReplayBuffer (Zarr v2 or v3: data/<key>, meta/episode_ends) into a new
    finalized store at `out`. `action_key` is stored as 'action'. The first frame comes from
    `first_frame_key`, by default the first (alphabetically) uint8 key shaped (T, H, W, 3), if any."""
    try:
        template = EpisodeMeta(
            task_index=task_index, task_name=task_name, instruction=instruction, source=source, success=success
        )
    except pydantic.ValidationError as e:
        raise StoreError(f"{src_path}: invalid metadata for the imported episodes: {_errors(e)}") from None
    fs, root = fsspec.core.url_to_fs(str(src_path), **(storage_options or {}))
    if not fs.exists(root):
        raise StoreError(f"{src_path}: no such store (nothing at this path)")
    try:
        g = zarr.open_group(store=_zarr_store(src_path, True, storage_options), mode="r")
        data = {k: a for k, a in g["data"].arrays()}
        ends = np.asarray(g["meta/episode_ends"][:], dtype=np.int64)
    except (KeyError, FileNotFoundError, zarr.errors.BaseZarrError) as e:
        raise StoreError(
            f"{src_path}: not a ReplayBuffer store (it needs data/<key> arrays and "
            f"meta/episode_ends; {'missing ' if isinstance(e, KeyError) else ''}{e})"
        ) from None
    if action_key not in data:
        raise StoreError(f"{src_path}: no data/{action_key} (keys: {sorted(data)}); pass action_key")
    if action_key != "action" and "action" in data:
        raise StoreError(f"{src_path}: has both data/{action_key} and data/action; cannot rename")
    images = sorted(k for k, a in data.items() if a.dtype == np.uint8 and a.ndim == 4 and a.shape[-1] == 3)
    frame_key = first_frame_key or (images[0] if images else None)
    if frame_key is not None and frame_key not in images:
        raise StoreError(f"{src_path}: first_frame_key {frame_key!r} is no uint8 (T, H, W, 3) key ({images})")
    n_steps = min(a.shape[0] for a in data.values()) if data else 0
    starts = np.concatenate([[0], ends[:-1]])
    bad = np.flatnonzero((ends <= starts) | (ends > n_steps))
    if len(bad):
        raise StoreError(
            f"{src_path}: meta/episode_ends is not increasing within the {n_steps} steps of data/ "
            f"at episode {int(bad[0])} (ends {ends[max(0, bad[0] - 1) : bad[0] + 1].tolist()})"
        )
    readers = {("action" if k == action_key else k): _BlockReader(a, n_steps) for k, a in data.items()}
    with atomic_output(out) as tmp:
        dst = TrajectoryStore.create(tmp, overwrite=True, storage_options=storage_options)

        def episodes() -> Iterator[tuple[Episode, str]]:
            for i, (s, e) in enumerate(zip(starts.tolist(), ends.tolist())):
                arrays = {k: r.read(s, e) for k, r in readers.items()}
                meta = template.model_copy(update={"provenance": {"store": str(src_path), "episode": i}})
                frame = arrays["action" if frame_key == action_key else frame_key][0] if frame_key else None
                yield Episode(data=arrays, meta=meta, first_frame=frame), f"{src_path}: episode {i}"

        _write_batched(dst, episodes())
    return TrajectoryStore.open(out, "r", storage_options)
