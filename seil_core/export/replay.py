"""A store as a diffusion_policy ReplayBuffer: the inverse of `seil import-replay`.

The layout diffusion_policy's `ReplayBuffer.create_from_path` opens (Zarr v2, which its zarr 2 reads)::

    out.zarr/            attrs: seil = {store, fingerprint, episodes: [one provenance row each]}
      data/<key>         (n_steps, ...) every store key under its own name (action, joint_states, ...)
      meta/episode_ends  (n_episodes,) int64, cumulative
      meta/first_frame   (n_episodes, H, W, 3) uint8, if the store has first frames

Every data array has episode_ends[-1] rows, as ReplayBuffer asserts. Nothing is flattened; what
diffusion_policy does not read (the provenance, the first frames) is kept beside what it does.
"""

from __future__ import annotations

import math
from pathlib import Path

import numcodecs
import numpy as np
import zarr

from seil_core.store import atomic_output

from .common import ExportResult, open_source, provenance_row

CHUNK_BYTES = 1 << 20  # about 1 MiB of uncompressed rows per chunk, as the store's own arrays


def _chunks(shape: tuple[int, ...], dtype: np.dtype) -> tuple[int, ...]:
    row = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
    return (max(1, min(shape[0], CHUNK_BYTES // max(row, 1))), *shape[1:])


def _compressor(dtype: np.dtype) -> numcodecs.Blosc:
    shuffle = numcodecs.Blosc.NOSHUFFLE if dtype == np.uint8 else numcodecs.Blosc.SHUFFLE
    return numcodecs.Blosc(cname="zstd", clevel=3, shuffle=shuffle)


def export_replay(store_path: str | Path, out: str | Path) -> ExportResult:
    """Write the finished store at `store_path` as a Zarr v2 ReplayBuffer at `out` (replaced if it exists)."""
    store = open_source(store_path)
    ends = store.episode_ends
    rows = []
    for m in store.metas():
        row = provenance_row(m)
        if math.isnan(row["confidence"]):
            row["confidence"] = None  # JSON has no NaN
        rows.append(row)
    with atomic_output(out) as tmp:
        root = zarr.open_group(tmp, mode="w", zarr_format=2)
        for key in sorted(store.keys):
            x = store.read_key(key)
            a = root.create_array(
                f"data/{key}",
                shape=x.shape,
                dtype=x.dtype,
                chunks=_chunks(x.shape, x.dtype),
                compressors=_compressor(x.dtype),
            )
            a[:] = x
        root.create_array("meta/episode_ends", shape=ends.shape, dtype="int64", chunks=ends.shape, compressors=None)[
            :
        ] = ends
        frames = store.first_frames()
        if frames is not None:
            f = root.create_array(
                "meta/first_frame",
                shape=frames.shape,
                dtype=frames.dtype,
                chunks=(1, *frames.shape[1:]),
                compressors=_compressor(frames.dtype),
            )
            f[:] = frames
        root.attrs["seil"] = {"store": str(store_path), "fingerprint": store.fingerprint, "episodes": rows}
    notes = [
        "per-episode metadata (task, source, round, model, E_aug offsets, confidence, seed, success) is in "
        "the root attrs['seil']['episodes'], which diffusion_policy does not read; `seil import-replay` "
        "gives every episode the metadata its options name",
    ]
    if frames is not None:
        notes.append(
            "first frames are in meta/first_frame; `seil import-replay` takes an image key's frame 0 instead "
            "(none in a state-mode store)"
        )
    return ExportResult(str(out), len(store), store.n_steps, notes)
