"""Write-once outputs: `atomic_output` (built beside the target, moved into place) and the stores
copied from others on top of it (`write_subset`, `concat`)."""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from .schema import Episode, EpisodeMeta, StoreError
from .storage import _is_local, _local, _same_location
from .trajectories import TrajectoryStore


@contextmanager
def atomic_output(path: str | Path) -> Iterator[str]:
    """Yield a temporary path beside `path`; on success move what was written there into place
    (replacing an existing `path`), on error remove it: a reader, or a crash, never sees half a file
    or half a store. The one temp-then-rename write of the project (files and folders alike); the
    temporary name keeps `path`'s suffix, for writers that pick a format by it. Local paths only:
    for a remote URL (s3://...) the path itself is yielded and written in place, since object
    stores have no rename; a failed write there leaves an unfinished store, which has no fingerprint."""
    if not _is_local(path):
        yield str(path)
        return
    target = _local(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.parent / f".{target.stem}.tmp-{uuid.uuid4().hex[:8]}{target.suffix}"
    try:
        yield str(tmp)
        if not tmp.exists():
            raise StoreError(f"{path}: nothing was written to the temporary {tmp}")
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        raise
    old = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:8]}"
    if target.exists():
        os.replace(target, old)
    os.replace(tmp, target)
    if old.is_dir():
        shutil.rmtree(old)
    elif old.exists():
        old.unlink()


_COPY_FIELDS = set(EpisodeMeta.model_fields) - {"length"}


def _copy_stores(
    sources: list[tuple[TrajectoryStore, list[int]]],
    out: str | Path,
    storage_options: dict | None,
    meta_updates: dict[str, Any],
    frame_shape: tuple | None,
) -> TrajectoryStore:
    for src, _ in sources:
        if _same_location(src.path, out):
            raise StoreError(f"{out}: is also an input; write the result to a new path")
    unknown = set(meta_updates) - _COPY_FIELDS
    if unknown:
        raise StoreError(f"{out}: unknown metadata field(s) {sorted(unknown)} (known: {sorted(_COPY_FIELDS)})")
    total = sum(len(ix) for _, ix in sources)
    per_episode = {k: v for k, v in meta_updates.items() if isinstance(v, (list, tuple, np.ndarray))}
    for k, v in per_episode.items():
        if len(v) != total:
            raise StoreError(f"{out}: meta update {k!r} has {len(v)} values for {total} episodes")
    with atomic_output(out) as tmp:
        dst = TrajectoryStore.create(
            tmp,
            overwrite=True,
            storage_options=storage_options,
            first_frame_shape=frame_shape[:2] if frame_shape else None,
        )

        def copies() -> Iterator[tuple[Episode, str]]:
            j = 0
            for src, indices in sources:
                src_fp = src.fingerprint or src.compute_fingerprint()
                for i, ep in zip(indices, src.iter_episodes(indices)):
                    update = {k: (v[j] if k in per_episode else v) for k, v in meta_updates.items()}
                    if not ep.meta.provenance and "provenance" not in update:
                        update["provenance"] = {"store": src.path, "fingerprint": src_fp, "episode": int(i)}
                    ep.meta = ep.meta.model_copy(update=update)
                    yield ep, f"{out}: episode {j} (from {src.path} episode {i})"
                    j += 1

        _write_batched(dst, copies())
    return TrajectoryStore.open(out, "r", storage_options)


def _write_batched(dst: TrajectoryStore, episodes: Iterable[tuple[Episode, str]], batch_bytes: int = 32 << 20) -> None:
    """Append (episode, name for errors) pairs to dst in batches of about `batch_bytes`, then finalize."""
    batch: list[tuple[Episode, str]] = []
    size = 0
    for ep, where in episodes:
        batch.append((ep, where))
        size += sum(np.asarray(x).nbytes for x in ep.data.values())
        if size >= batch_bytes:
            dst._append_many(*map(list, zip(*batch)))
            batch, size = [], 0
    if batch:
        dst._append_many(*map(list, zip(*batch)))
    dst.finalize()


def write_subset(
    src: TrajectoryStore,
    indices: Iterable[int],
    out: str | Path,
    *,
    storage_options: dict | None = None,
    **meta_updates: Any,
) -> TrajectoryStore:
    """A new finalized store at `out` holding src's episodes `indices` in that order, built beside `out`
    and moved into place. `meta_updates` set metadata fields on every copied episode (a list, tuple or
    array gives one value per episode). Each episode keeps the provenance it has, or gets
    {store, fingerprint, episode} of `src`."""
    return _copy_stores([(src, list(indices))], out, storage_options, meta_updates, src.first_frame_shape)


def concat(stores: list[TrajectoryStore], out: str | Path, *, storage_options: dict | None = None) -> TrajectoryStore:
    """A new finalized store at `out` with every episode of `stores` in order (built beside `out`,
    moved into place). Refuses stores whose keys, shapes, dtypes or first frames differ."""
    filled = [s for s in stores if len(s)]
    for s in filled[1:]:
        if s.keys != filled[0].keys or s.first_frame_shape != filled[0].first_frame_shape:
            raise StoreError(
                f"{out}: cannot concatenate {s.path} (keys {_describe(s)}) with "
                f"{filled[0].path} (keys {_describe(filled[0])})"
            )
    frame_shape = filled[0].first_frame_shape if filled else None
    return _copy_stores([(s, list(range(len(s)))) for s in stores], out, storage_options, {}, frame_shape)


def _describe(s: TrajectoryStore) -> str:
    keys = ", ".join(f"{k} {shape} {dtype}" for k, (shape, dtype) in sorted(s.keys.items()))
    return f"{{{keys}}}, first frames {s.first_frame_shape}"
