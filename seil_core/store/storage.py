"""Where a store lives and how its arrays are laid out, written and read: local paths vs URLs, the
zarr store for a path, Blosc codecs and chunk lengths, concurrent appends (`_append_rows`) and
chunk-aligned block reads (`_BlockReader`)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import BloscCodec
from zarr.core.sync import sync as zarr_sync

from .schema import CHUNK_BYTES


def _blosc(dtype: np.dtype) -> BloscCodec:
    # uint8 frames: on robosuite renders (128 px) no shuffle compressed 7.0x / 3.9x (agentview / eye in
    # hand) against 5.7x / 3.2x with bit shuffle. Byte shuffle for multi-byte types.
    return BloscCodec(cname="zstd", clevel=3, shuffle="noshuffle" if dtype.itemsize == 1 else "shuffle")


def _chunk_len(step_shape: tuple[int, ...], dtype: np.dtype) -> int:
    return max(1, CHUNK_BYTES // (int(np.prod(step_shape)) * dtype.itemsize))


def _is_local(path: str | Path) -> bool:
    return isinstance(path, Path) or "://" not in path or str(path).startswith("file://")


def _local(path: str | Path) -> Path:
    return Path(str(path).removeprefix("file://"))


def _same_location(a: str | Path, b: str | Path) -> bool:
    if _is_local(a) and _is_local(b):
        return _local(a).resolve() == _local(b).resolve()
    return str(a).rstrip("/") == str(b).rstrip("/")


def _zarr_store(path: str | Path, read_only: bool, storage_options: dict | None):
    if _is_local(path):
        return zarr.storage.LocalStore(_local(path), read_only=read_only)
    return zarr.storage.FsspecStore.from_url(str(path), storage_options=storage_options, read_only=read_only)


def _append_rows(rows: list[tuple[zarr.Array, int, np.ndarray]]) -> None:
    """Grow each array to start + len(values) and write the values there, all arrays concurrently
    (one trip through zarr's event loop); returns once every write has finished."""

    async def one(arr: zarr.Array, start: int, values: np.ndarray) -> None:
        stop = start + len(values)
        await arr.async_array.resize((stop, *arr.shape[1:]), delete_outside_chunks=False)
        await arr.async_array.setitem(slice(start, stop), values)

    async def all_rows() -> list:
        return await asyncio.gather(*(one(*r) for r in rows), return_exceptions=True)

    errors = [e for e in zarr_sync(all_rows()) if isinstance(e, BaseException)]
    if errors:
        raise errors[0]


class _BlockReader:
    """Reads axis-0 ranges of an array, keeping the last chunk-aligned block so that consecutive
    episodes decode each chunk once."""

    def __init__(self, array: zarr.Array, limit: int):
        self.array, self.limit, self.lo, self.hi, self.block = array, limit, 0, 0, None

    def read(self, start: int, stop: int) -> np.ndarray:
        if self.block is None or start < self.lo or stop > self.hi:
            c = self.array.chunks[0]
            self.lo, self.hi = start - start % c, min(self.limit, -(-stop // c) * c)
            self.block = self.array[self.lo : self.hi]
        return self.block[start - self.lo : stop - self.lo].copy()
