"""`TrajectoryStore`: create, append, read, score, finalize, summary (opening an existing store, with
the trim of a torn tail and the check of a finished store's manifest, is its base `_Opening` in
opening.py); and `open_checked` / `open_finished` for consumers."""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import fsspec
import numpy as np
import zarr

from .integrity import MANIFEST, _damage, _fingerprint_of, _Namer, _scan_files
from .opening import _Opening
from .schema import (
    _COLUMNS,
    FORMAT,
    FORMAT_VERSION,
    META_CHUNK,
    Episode,
    EpisodeMeta,
    StoreError,
    _decode,
    _encode,
    _validate_episode,
)
from .storage import _append_rows, _BlockReader, _blosc, _chunk_len, _zarr_store


class TrajectoryStore(_Opening):
    """Episodes in a Zarr group (layout in the package docstring). Use `create` or `open` (opening.py)."""

    def __init__(self, path: str | Path, group: zarr.Group, mode: str, storage_options: dict | None):
        self._path, self._group, self._mode, self._so = str(path), group, mode, storage_options
        self._load()

    # ---------------------------------------------------------------- create
    @classmethod
    def create(
        cls,
        path_or_url: str | Path,
        *,
        overwrite: bool = False,
        storage_options: dict | None = None,
        first_frame_shape: tuple[int, int] | None = None,
    ) -> TrajectoryStore:
        """A new empty store. `first_frame_shape` (H, W) makes first frames required from the start;
        otherwise the first episode decides whether the store has them."""
        fs, root = fsspec.core.url_to_fs(str(path_or_url), **(storage_options or {}))
        if fs.exists(root) and not overwrite:
            raise StoreError(f"{path_or_url}: already exists (pass overwrite=True to replace it)")
        group = zarr.open_group(store=_zarr_store(path_or_url, False, storage_options), mode="w")
        for name, (dtype, _) in _COLUMNS.items():
            group.create_array(
                f"meta/{name}",
                shape=(0,),
                chunks=(META_CHUNK,),
                dtype=dtype,
                fill_value=math.nan if dtype == "float64" else None,
            )
        group.create_array("meta/episode_ends", shape=(0,), chunks=(META_CHUNK,), dtype="int64")
        attrs: dict[str, Any] = {"format": FORMAT, "format_version": FORMAT_VERSION}
        if first_frame_shape is not None:
            h, w = (int(x) for x in first_frame_shape)
            cls._create_frames(group, (h, w, 3))
            attrs["first_frame_shape"] = [h, w, 3]
        group.update_attributes(attrs)  # last: until then the path is no store of this format
        return cls(path_or_url, group, "a", storage_options)

    @staticmethod
    def _create_frames(group: zarr.Group, shape: tuple[int, int, int]) -> zarr.Array:
        dt = np.dtype("uint8")
        return group.create_array(
            "meta/first_frame",
            shape=(0, *shape),
            chunks=(_chunk_len(shape, dt), *shape),
            dtype=dt,
            compressors=_blosc(dt),
        )

    # ---------------------------------------------------------------- properties
    @property
    def path(self) -> str:
        return self._path

    def __len__(self) -> int:
        return len(self._ends)

    def __repr__(self) -> str:
        return f"TrajectoryStore({self._path!r}, mode={self._mode!r}, episodes={len(self)}, steps={self.n_steps})"

    @property
    def n_steps(self) -> int:
        return int(self._ends[-1]) if len(self._ends) else 0

    @property
    def episode_ends(self) -> np.ndarray:
        return self._ends.copy()

    @property
    def keys(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Per-step shape and dtype of each data key ({} until the first episode)."""
        return dict(self._schema or {})

    @property
    def first_frame_shape(self) -> tuple[int, int, int] | None:
        return tuple(self._frames.shape[1:]) if self._frames is not None else None

    @property
    def fingerprint(self) -> str | None:
        return self._fingerprint

    # ---------------------------------------------------------------- append
    def append(self, ep: Episode) -> int:
        """Add one episode; returns its index. Validates everything before writing anything."""
        return self.append_many([ep])[0]

    def append_many(self, episodes: Iterable[Episode]) -> list[int]:
        """Add several episodes in one write per array (faster for many short ones); all or none."""
        eps = list(episodes)
        return self._append_many(
            eps, [f"{self._path}: episode {len(self) + j} (being appended)" for j in range(len(eps))]
        )

    def _append_many(self, episodes: list[Episode], wheres: list[str]) -> list[int]:
        self._check_writable("append to")
        if self._fingerprint is not None:
            raise StoreError(
                f"{self._path}: is finalized (fingerprint {self._fingerprint}); it takes no more "
                "episodes, write a new store (concat) instead"
            )
        if not episodes:
            return []
        schema = self._schema
        frames: tuple | bool | None = self.first_frame_shape or (False if schema is not None else None)
        checked = []
        for ep, where in zip(episodes, wheres):
            data, meta, frame = self._validate(ep, where, schema, frames)
            checked.append((data, meta, frame))
            schema = schema or {k: (x.shape[1:], x.dtype) for k, x in data.items()}
            frames = frames if frames is not None else (frame.shape if frame is not None else False)
        n, start = len(self), self.n_steps
        ends = start + np.cumsum([m.length for _, m, _ in checked], dtype=np.int64)
        try:
            if self._schema is None:
                self._start_schema(checked[0][0], checked[0][2])
            _append_rows([(self._data[k], start, np.concatenate([d[k] for d, _, _ in checked])) for k in schema])
            columns = zip(*(_encode(m, w).values() for (_, m, _), w in zip(checked, wheres)))
            rows = [
                (self._meta[name], n, np.array(values, dtype=object if dtype == "str" else dtype))
                for (name, (dtype, _)), values in zip(_COLUMNS.items(), columns)
            ]
            if frames:
                rows.append((self._frames, n, np.stack([f for _, _, f in checked])))
            _append_rows(rows)
            _append_rows([(self._ends_array, n, ends)])  # the commit
        except BaseException:
            self._load()  # back to the committed episodes, trimming what this append left
            raise
        self._ends = np.concatenate([self._ends, ends])
        if self._metas is not None:
            self._metas.extend(m for _, m, _ in checked)
        return list(range(n, n + len(checked)))

    def _start_schema(self, data: dict[str, np.ndarray], frame: np.ndarray | None) -> None:
        g = self._group
        for k, x in data.items():
            self._data[k] = g.create_array(
                f"data/{k}",
                shape=(0, *x.shape[1:]),
                overwrite=True,
                chunks=(_chunk_len(x.shape[1:], x.dtype), *x.shape[1:]),
                dtype=x.dtype,
                compressors=_blosc(x.dtype),
            )
        if frame is not None and self._frames is None:
            self._frames = self._create_frames(g, frame.shape)
        self._schema = {k: (x.shape[1:], x.dtype) for k, x in data.items()}
        g.attrs["keys"] = {k: {"shape": list(s), "dtype": d.name} for k, (s, d) in self._schema.items()}

    _validate = staticmethod(_validate_episode)  # schema.py

    def _check_writable(self, what: str) -> None:
        if self._mode != "a":
            raise StoreError(f"{self._path}: opened read-only; cannot {what} it (open with mode='a')")

    # ---------------------------------------------------------------- read
    def _index(self, i: int) -> int:
        n = len(self)
        if not -n <= int(i) < n:
            raise StoreError(f"{self._path}: episode {i} out of range (the store holds {n})")
        return int(i) % n

    def episode(self, i: int) -> Episode:
        return next(self.iter_episodes([i]))

    def meta(self, i: int) -> EpisodeMeta:
        return self.metas()[self._index(i)]

    def metas(self) -> list[EpisodeMeta]:
        """Every episode's metadata, read column by column (no data read)."""
        if self._metas is None:
            n = len(self)
            self._metas = _decode({name: arr[:n].tolist() for name, arr in self._meta.items()}) if n else []
        return list(self._metas)

    def iter_episodes(self, indices: Iterable[int] | None = None) -> Iterator[Episode]:
        """Episodes in the given order (default: all); consecutive indices share chunk reads."""
        idx = [self._index(i) for i in (range(len(self)) if indices is None else indices)]
        metas = self.metas()
        readers = {k: _BlockReader(a, self.n_steps) for k, a in self._data.items()}
        frames = _BlockReader(self._frames, len(self)) if self._frames is not None else None
        for i in idx:
            start, stop = (int(self._ends[i - 1]) if i else 0), int(self._ends[i])
            yield Episode(
                data={k: r.read(start, stop) for k, r in readers.items()},
                meta=metas[i].model_copy(),
                first_frame=frames.read(i, i + 1)[0] if frames is not None else None,
            )

    def read_key(self, key: str) -> np.ndarray:
        """All steps of one data key (e.g. to load a dataset into memory); split with episode_ends."""
        if key not in self._data:
            raise StoreError(f"{self._path}: no data key {key!r} (keys: {sorted(self._data)})")
        return self._data[key][: self.n_steps]

    def first_frames(self) -> np.ndarray | None:
        return self._frames[: len(self)] if self._frames is not None else None

    def select(
        self,
        *,
        task: int | str | None = None,
        source: str | None = None,
        success: bool | None = None,
        round: int | None = None,
    ) -> list[int]:
        """Indices of the episodes matching every given filter (task: index or name)."""
        out = []
        for i, m in enumerate(self.metas()):
            if task is not None and (m.task_name if isinstance(task, str) else m.task_index) != task:
                continue
            if (source is not None and m.source != source) or (success is not None and m.success != success):
                continue
            if round is not None and m.round != round:
                continue
            out.append(i)
        return out

    # ---------------------------------------------------------------- scoring, finishing
    def set_confidence(self, indices: Sequence[int], values: Sequence[float]) -> None:
        """Record selector confidences. On a finalized store the fingerprint is recomputed (it changes,
        so a stage holding the old one sees a different input); it is cleared while writing."""
        self._check_writable("score")
        idx = [self._index(i) for i in indices]
        vals = np.asarray(values, dtype=np.float64)
        if vals.shape != (len(idx),) or not np.isfinite(vals).all():
            raise StoreError(
                f"{self._path}: set_confidence needs one finite value per index; got "
                f"{len(idx)} indices and values of shape {vals.shape}"
            )
        was_final = self._fingerprint is not None
        if was_final:
            self.check()  # a damaged store is not re-finished (that would bless the damage)
            del self._group.attrs["fingerprint"]
            self._fingerprint, self._manifest = None, None
        column = self._meta["confidence"][: len(self)]
        column[idx] = vals
        self._meta["confidence"][: len(self)] = column
        if self._metas is not None:
            for i, v in zip(idx, vals.tolist()):
                self._metas[i] = self._metas[i].model_copy(update={"confidence": v})
        if was_final:
            self.finalize()

    def finalize(self) -> str:
        """Write the checksum manifest and then the fingerprint (module docstring); the store is
        then finished and refuses appends. Returns the fingerprint."""
        self._check_writable("finalize")
        if self._fingerprint is None:
            manifest = self._scan()
            self._group.create_group(MANIFEST, overwrite=True, attributes=manifest)
            fp = _fingerprint_of(self._group.attrs.asdict(), manifest)
            self._group.attrs["fingerprint"] = fp  # last: the store is finished from here on
            self._fingerprint, self._manifest = fp, manifest
        return self._fingerprint

    def _scan(self) -> dict:
        """The manifest of the store's files as they are now: each one's size and digest."""
        return _scan_files(self._path, self._so, len(self), self.n_steps, self._arrays())

    def damage(self) -> list[str]:
        """Every file of a finished store that is not what its manifest records (missing, truncated,
        altered or added), one line each naming the array, chunk and episodes; [] if none. Reads and
        hashes the whole store. StoreError if the store is not finished (nothing to check against)."""
        return _damage(self._path, self._so, self._fingerprint, self._manifest, self._ends)

    def verify(self) -> bool:
        """True if the store is finished and every byte of it is what its manifest records."""
        return self._fingerprint is not None and self._manifest is not None and not self.damage()

    def check(self) -> None:
        """`verify`, raising StoreDamage (naming what is damaged) or StoreError (not finished)."""
        problems = self.damage()
        if problems:
            raise _Namer(self._path, self._manifest or {}).error(problems)

    def _arrays(self) -> list[tuple[str, zarr.Array]]:
        arrays = [(f"data/{k}", a) for k, a in self._data.items()]
        arrays += [(f"meta/{k}", a) for k, a in self._meta.items()] + [("meta/episode_ends", self._ends_array)]
        if self._frames is not None:
            arrays.append(("meta/first_frame", self._frames))
        return sorted(arrays)

    def compute_fingerprint(self) -> str:
        """The fingerprint the store would have if it were finished now (what `finalize` records)."""
        if self._fingerprint is not None:
            self.check()
            return self._fingerprint
        return _fingerprint_of(self._group.attrs.asdict(), self._scan())

    def summary(self) -> dict[str, Any]:
        """Counts per task, source and round, keys and shapes, size on disk (for `seil inspect`)."""
        metas = self.metas()

        def tally(group_of) -> dict:
            out: dict = {}
            for m in metas:
                row = out.setdefault(group_of(m), {"episodes": 0, "steps": 0, "successes": 0})
                row["episodes"] += 1
                row["steps"] += m.length
                row["successes"] += int(m.success)
            return dict(sorted(out.items()))

        fs, root = fsspec.core.url_to_fs(self._path, **(self._so or {}))
        tasks = tally(lambda m: m.task_index)
        for t, row in tasks.items():
            row["name"] = next(m.task_name for m in metas if m.task_index == t)
        return {
            "path": self._path,
            "format_version": FORMAT_VERSION,
            "episodes": len(self),
            "steps": self.n_steps,
            "successes": sum(m.success for m in metas),
            "scored": sum(m.confidence is not None for m in metas),
            "per_task": {str(t): row for t, row in tasks.items()},
            "per_source": tally(lambda m: m.source),
            "per_round": {str(r): row for r, row in tally(lambda m: m.round).items()},
            "keys": {
                k: {"shape": list(s), "dtype": str(d), "chunk_steps": self._data[k].chunks[0]}
                for k, (s, d) in self.keys.items()
            },
            "first_frame_shape": list(self.first_frame_shape) if self.first_frame_shape else None,
            "bytes_on_disk": int(fs.du(root, total=True)),
            "fingerprint": self._fingerprint,
            "manifest_files": len(self._manifest["files"]) if self._manifest else None,
        }


def open_checked(path_or_url: str | Path, fingerprint: str, storage_options: dict | None = None) -> TrajectoryStore:
    """Open a finished store read-only and check it is exactly the one a fingerprint was taken of."""
    store = TrajectoryStore.open(path_or_url, "r", storage_options)
    if store.fingerprint != fingerprint:
        raise StoreError(
            f"{path_or_url}: fingerprint is {store.fingerprint}, expected {fingerprint} "
            "(deleted, overwritten or not finished)"
        )
    store.check()
    return store


def open_finished(path_or_url: str | Path, storage_options: dict | None = None) -> TrajectoryStore:
    """Open a store read-only for a command that consumes it (train, score, select, merge): it must
    be finished, so that every byte read is checked against its checksum manifest."""
    store = TrajectoryStore.open(path_or_url, "r", storage_options)
    if store.fingerprint is None:
        raise StoreError(
            f"{path_or_url}: not finished (no checksum manifest: its writer has not finalized it, "
            "or stopped before it did), so its content cannot be verified and it is not read. "
            "Let its writer finish, or finish it yourself: TrajectoryStore.open(path, 'a').finalize()"
        )
    return store
