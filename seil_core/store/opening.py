"""Opening an existing `TrajectoryStore` (package docstring, "Crash safety" and "Integrity"): the
root's format and version checks, the checksum manifest's check and the verified reads of a finished
store (integrity.py), the committed prefix of meta/episode_ends and, in mode "a", the trim of a torn
tail left by an interrupted append. `_Opening` is TrajectoryStore's base: `_load` sets up the state
the rest of the class reads (also after a failed append, back to the committed episodes)."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import fsspec
import numpy as np
import zarr

from .integrity import _check_manifest, _Namer, _VerifiedStore
from .schema import _COLUMNS, FORMAT, FORMAT_VERSION, EpisodeMeta, StoreError
from .storage import _is_local, _local, _zarr_store

if TYPE_CHECKING:
    from .trajectories import TrajectoryStore


class _Opening:
    """`open`, `_load` and `_trim` of TrajectoryStore (which defines `__init__`, calling `_load`)."""

    @classmethod
    def open(
        cls, path_or_url: str | Path, mode: Literal["r", "a"] = "r", storage_options: dict | None = None
    ) -> TrajectoryStore:
        """Open an existing store: "r" reads its complete episodes, "a" may also append (and trims a
        torn tail left by an interrupted append, with a warning)."""
        if mode not in ("r", "a"):
            raise StoreError(f"{path_or_url}: mode must be 'r' or 'a', got {mode!r}")
        fs, root = fsspec.core.url_to_fs(str(path_or_url), **(storage_options or {}))
        if not fs.exists(root):
            raise StoreError(f"{path_or_url}: no such store (nothing at this path)")
        if not fs.exists(f"{root}/zarr.json"):
            if fs.exists(f"{root}/.zgroup"):
                raise StoreError(
                    f"{path_or_url}: is a Zarr v2 group, not a {FORMAT} store; "
                    "bring a ReplayBuffer in with `seil import-replay`"
                )
            raise StoreError(f"{path_or_url}: not a Zarr store (no zarr.json)")
        try:
            root_meta = json.loads(fs.cat_file(f"{root}/zarr.json"))
        except ValueError as e:
            raise StoreError(f"{path_or_url}: unreadable zarr.json ({e})") from None
        attrs = root_meta.get("attributes", {})
        if root_meta.get("node_type") != "group" or attrs.get("format") != FORMAT:
            raise StoreError(
                f"{path_or_url}: not a {FORMAT} store (format attribute is "
                f"{attrs.get('format')!r}, expected {FORMAT!r})"
            )
        if attrs.get("format_version") == 1:
            raise StoreError(
                f"{path_or_url}: format_version 1, made before stores carried a checksum manifest "
                f"(version {FORMAT_VERSION}); its content cannot be verified. Re-make it (a run's "
                "stages re-make theirs on their own: their keys changed with the format)"
            )
        if attrs.get("format_version") != FORMAT_VERSION:
            raise StoreError(
                f"{path_or_url}: format_version {attrs.get('format_version')!r}; "
                f"this code reads version {FORMAT_VERSION}"
            )
        manifest = None
        if attrs.get("fingerprint") is not None:
            manifest = _check_manifest(str(path_or_url), fs, root, attrs)
        zstore = _zarr_store(path_or_url, mode == "r", storage_options)
        if manifest is not None and mode == "r":
            zstore = _VerifiedStore(zstore, manifest, _Namer(str(path_or_url), manifest))
        group = zarr.open_group(store=zstore, mode="r" if mode == "r" else "r+")
        store = cls(path_or_url, group, mode, storage_options)
        if manifest is not None:
            store._manifest = manifest
            if isinstance(zstore, _VerifiedStore):
                zstore.namer.ends = store._ends
        return store

    def _load(self) -> None:
        """Read the schema and find the committed episodes; in mode "a" trim what lies beyond them."""
        g, attrs = self._group, self._group.attrs.asdict()
        self._fingerprint: str | None = attrs.get("fingerprint")
        self._manifest: dict | None = getattr(self, "_manifest", None) if self._fingerprint else None
        try:
            self._meta = {name: g[f"meta/{name}"] for name in _COLUMNS}
            ends_array = g["meta/episode_ends"]
        except KeyError as e:
            raise StoreError(f"{self._path}: incomplete store, {e.args[0]} is missing") from None
        self._ends_array = ends_array
        self._frames = g["meta/first_frame"] if "first_frame" in g["meta"] else None
        self._schema: dict[str, tuple[tuple[int, ...], np.dtype]] | None = None
        self._data: dict[str, zarr.Array] = {}
        if "keys" in attrs:
            self._schema = {k: (tuple(v["shape"]), np.dtype(v["dtype"])) for k, v in attrs["keys"].items()}
            try:
                self._data = {k: g[f"data/{k}"] for k in self._schema}
            except KeyError as e:
                raise StoreError(f"{self._path}: key {e.args[0]} is in the schema but its array is missing") from None
        raw_ends = ends_array[:]
        covered = min((a.shape[0] for a in self._data.values()), default=0)
        ok = (np.diff(raw_ends, prepend=0) > 0) & (raw_ends <= covered)
        n = int(np.argmin(ok)) if not ok.all() else len(ok)
        for name, arr in [*self._meta.items(), *([("first_frame", self._frames)] if self._frames is not None else [])]:
            if arr.shape[0] < n:
                raise StoreError(
                    f"{self._path}: meta/{name} has {arr.shape[0]} entries but meta/episode_ends "
                    f"commits {n} episodes; the store is corrupt (written out of order?)"
                )
        self._ends = raw_ends[:n].copy()
        self._metas: list[EpisodeMeta] | None = None
        if n == 0:  # a first append that never completed: its keys and frames do not bind the store
            self._schema, self._data = None, {}
            if "first_frame_shape" not in attrs:
                self._frames = None
        if self._mode == "a":
            self._trim(raw_ends, attrs)

    def _trim(self, raw_ends: np.ndarray, attrs: dict) -> None:
        n, steps, g = len(self._ends), self.n_steps, self._group
        tails = [len(raw_ends) - n, *(a.shape[0] - n for a in self._meta.values())]
        step_tails = [a.shape[0] - steps for a in self._data.values()]
        if self._frames is not None:
            tails.append(self._frames.shape[0] - n)
        if n == 0:
            if "keys" in attrs:  # first, so that a kill while trimming leaves no schema without arrays
                del g.attrs["keys"]
            stray = list(g["data"].array_keys()) if "data" in g else []
            step_tails += [g[f"data/{k}"].shape[0] for k in stray]
            for k in stray:
                del g[f"data/{k}"]
            if self._frames is None and "first_frame" in g["meta"]:
                tails.append(g["meta/first_frame"].shape[0])
                del g["meta/first_frame"]
        if len(raw_ends) > n:
            self._ends_array.resize((n,))
        for arr in self._meta.values():
            if arr.shape[0] > n:
                arr.resize((n,))
        if self._frames is not None and self._frames.shape[0] > n:
            self._frames.resize((n, *self._frames.shape[1:]))
        for arr in self._data.values():
            if arr.shape[0] > steps:
                arr.resize((steps, *arr.shape[1:]))
        partials = 0
        if _is_local(self._path):  # temp files of zarr's atomic writes cut short by a kill
            for dirpath, _, files in os.walk(_local(self._path)):
                for f in files:
                    if f.endswith(".partial"):
                        os.unlink(os.path.join(dirpath, f))
                        partials += 1
        if max(tails, default=0) > 0 or max(step_tails, default=0) > 0:
            warnings.warn(
                f"{self._path}: trimmed the torn tail of an interrupted append: dropped "
                f"{max(tails, default=0)} uncommitted episode(s) and {max(step_tails, default=0)} "
                f"step(s), {partials} temporary file(s); {n} complete episode(s) remain",
                stacklevel=5,
            )  # the caller of TrajectoryStore.open
