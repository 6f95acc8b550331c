"""Trajectory store: every trajectory SEIL exchanges (expert demos, recorded rollouts, the pool).

One Zarr v3 group, laid out like diffusion_policy's ReplayBuffer plus per-episode metadata::

    trajectories.zarr/      attrs: format="seil-trajectories", format_version=2,
    |                              keys={key: {shape, dtype}} (per-step), fingerprint (once finished)
    |-- manifest/           (once finished) attrs: files={path: [bytes, sha256]}, chunk_len, episodes
    |-- data/               every episode concatenated along time; chunks along time only, ~1 MiB
    |   |-- action          (n_steps, 7)              float32   Blosc zstd-3, byte shuffle
    |   |-- joint_states    (n_steps, 7)              float32
    |   `-- agentview_rgb   (n_steps, 128, 128, 3)    uint8     Blosc zstd-3, no shuffle
    `-- meta/               one entry per episode
        |-- episode_ends    (n_episodes,) int64       cumulative: episode i is steps ends[i-1]:ends[i]
        |-- first_frame     (n_episodes, H, W, 3) uint8   the selector's input (all episodes or none)
        |-- task_index, round, init_state_index, seed, length     int64  (-1 = none)
        |-- success                                               bool
        |-- confidence                                            float64 (NaN until scored)
        |-- task_name, instruction, source, failure_reason        str
        `-- eaug_offsets, provenance, extra                       str, one JSON object each

Crash safety. An append writes data/*, then meta/first_frame and the metadata columns, and
meta/episode_ends LAST: an episode exists once its end is written. On open only the strictly
increasing positive prefix of episode_ends that the data arrays cover is trusted; mode "a" trims
everything beyond it (with a warning), mode "r" just exposes that prefix. zarr 3.1's LocalStore
writes every chunk and zarr.json to a temporary file and renames it into place, so rewriting the
partly filled chunk that an append starts in cannot tear the earlier episodes it holds (guarded by
a test). That covers a killed process, not power loss (nothing is fsync'd). One writer at a time.

Integrity. `finalize()` writes a checksum manifest (the group manifest/, in its attributes): for
every file of the store but the root zarr.json and the manifest itself (each array's zarr.json and
every chunk written, as its encoded bytes), its size and a sha256 digest, plus each array's chunk
length so that a chunk can be named by the episodes it holds. It then records the fingerprint
"sha256:<hex>" over the root attributes (except the fingerprint) and the manifest, LAST: a store is
finished once its fingerprint is written, and a finished store refuses appends. Opening a finished
store checks the fingerprint against its manifest and lists its files against it (sizes): a
missing, truncated, grown or unexpected file is an error at once. Read-only, every byte read
afterwards is checked against its digest on the way in (a `_VerifiedStore` between zarr and the
files): an altered chunk is an error before zarr decodes it. Each error (`StoreDamage`) names the
store, the array, the chunk and the episodes it holds; nothing is returned from a damaged chunk.
`verify()` / `damage()` hash the whole store (`seil inspect --verify`). Zarr itself would read a
missing chunk as its fill value, silently. A store that is not finished has no manifest: it can
be appended to (crash-safe, as above) and read, but not verified; the commands that consume stores
(train, selector, select, pool merge, the flows' stages) open them with `open_finished`, which
refuses one. The manifest is only ever written by `finalize`, on a store that takes no more
appends, so an interrupted append (before finalize) is trimmed as above and is never damage.
"""
from __future__ import annotations

import asyncio
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import uuid
import warnings
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import fsspec
import numpy as np
import pydantic
import zarr
from zarr.codecs import BloscCodec
from zarr.core.buffer import default_buffer_prototype
from zarr.core.sync import sync as zarr_sync
from zarr.storage import WrapperStore

FORMAT = "seil-trajectories"
FORMAT_VERSION = 2  # 2: the checksum manifest of a finished store (version 1 had only a fingerprint)
CHUNK_BYTES = 1 << 20  # target uncompressed chunk size for data/ and first frames
META_CHUNK = 1024  # episodes per chunk of a meta/ column
_KEY_RE = re.compile(r"[A-Za-z0-9_.-]+")


class StoreError(Exception):
    """A store or an episode is not what was expected; the message names the path, key or episode."""


class StoreDamage(StoreError):
    """A finished store's bytes are not those its checksum manifest records (a chunk missing,
    truncated, altered or added); the message names the store, the array and the episodes hit."""


MANIFEST = "manifest"  # the group whose attributes hold a finished store's checksum manifest
MANIFEST_VERSION = 1
_DIGEST_HEX = 32  # sha256, first 128 bits: an accidental collision is out of reach


def _digest(b) -> str:
    """sha256 (first 128 bits, hex) of bytes or a contiguous buffer."""
    return hashlib.sha256(b).hexdigest()[:_DIGEST_HEX]


class EpisodeMeta(pydantic.BaseModel):
    """What is known about one episode besides its arrays."""

    model_config = pydantic.ConfigDict(extra="forbid")

    task_index: int = pydantic.Field(ge=0)  # index of the task in its suite
    task_name: str  # the suite's task name
    instruction: str  # the language instruction given to the policy
    source: Literal["expert", "base", "ema"]  # expert demo, or a rollout of the base / EMA policy
    round: int = pydantic.Field(0, ge=0)  # evolution round that produced it (experts: 0)
    init_state_index: int = pydantic.Field(-1, ge=-1)  # benchmark initial state used; -1 = none
    eaug_offsets: dict[str, list[float]] = {}  # E_aug: object name -> [dx, dy] offset in metres
    seed: int | None = pydantic.Field(None, ge=0)  # rollout seed; None = not seeded
    success: bool  # the simulator's success flag at the end of the episode
    failure_reason: str = ""  # why it failed ('' if it succeeded or nobody said)
    length: int = 0  # number of steps; set by append
    confidence: float | None = None  # selector's probability of the episode's own task; None = unscored
    provenance: dict[str, Any] = {}  # {store, fingerprint, episode} it was first copied from
    extra: dict[str, Any] = {}  # anything else, JSON-serialisable

    @pydantic.field_validator("confidence")
    @classmethod
    def _nan_is_unscored(cls, v: float | None) -> float | None:
        return None if v is None or math.isnan(v) else v


@dataclass
class Episode:
    data: dict[str, np.ndarray]  # every key incl. 'action', same length T > 0 along axis 0
    meta: EpisodeMeta
    first_frame: np.ndarray | None = None  # (H, W, 3) uint8

    def __len__(self) -> int:
        return len(next(iter(self.data.values())))


# meta/ column -> (dtype, how a value is stored); -1 stands for None in int columns, NaN in floats.
_COLUMNS: dict[str, tuple[str, str]] = {
    "task_index": ("int64", "int"), "round": ("int64", "int"),
    "init_state_index": ("int64", "int"), "seed": ("int64", "int"), "length": ("int64", "int"),
    "success": ("bool", "bool"), "confidence": ("float64", "float"),
    "task_name": ("str", "str"), "instruction": ("str", "str"), "source": ("str", "str"),
    "failure_reason": ("str", "str"),
    "eaug_offsets": ("str", "json"), "provenance": ("str", "json"), "extra": ("str", "json"),
}


def _encode(meta: EpisodeMeta, where: str) -> dict[str, Any]:
    out = {}
    for name, (_, kind) in _COLUMNS.items():
        v = getattr(meta, name)
        if kind == "json":
            try:
                v = json.dumps(v, sort_keys=True)
            except (TypeError, ValueError) as e:
                raise StoreError(f"{where}: meta.{name} is not JSON-serialisable: {e}") from None
        elif name == "seed" and v is None:
            v = -1
        elif kind == "float" and v is None:
            v = math.nan
        out[name] = v
    return out


def _decode(columns: dict[str, list]) -> list[EpisodeMeta]:
    metas = []
    for row in zip(*columns.values()):
        d = dict(zip(columns, row))
        for name, (_, kind) in _COLUMNS.items():
            if kind == "json":
                d[name] = json.loads(d[name])
        d["seed"] = None if d["seed"] < 0 else d["seed"]
        d["confidence"] = None if math.isnan(d["confidence"]) else d["confidence"]
        metas.append(EpisodeMeta.model_construct(**d))  # validated when appended
    return metas


def _errors(e: pydantic.ValidationError) -> str:
    return "; ".join(f"{'.'.join(map(str, err['loc'])) or 'meta'}: {err['msg']} (got {err['input']!r})"
                     for err in e.errors())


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


# -------------------------------------------------------------------- the checksum manifest
_CHUNK_RE = re.compile(r"(?P<array>.+?)/c/(?P<chunk>\d+)(?:/\d+)*")


def _episode_span(lo: int, hi: int) -> str:
    return f"episode {lo}" if hi - lo == 1 else f"episodes {lo}-{hi - 1}"


class _Namer:
    """Names what a file of a finished store holds: its array, chunk and episodes (for errors)."""

    def __init__(self, path: str, manifest: dict, ends: np.ndarray | None = None):
        self.path, self.manifest, self.ends = path, manifest, ends

    def where(self, rel: str) -> str:
        n = int(self.manifest.get("episodes", 0))
        m = _CHUNK_RE.fullmatch(rel)
        if m is None:
            node = rel.rsplit("/", 1)[0] if "/" in rel else "(root)"
            return f"{node} metadata ({rel}; it describes every episode)"
        array, c = m["array"], int(m["chunk"])
        length = int(self.manifest.get("chunk_len", {}).get(array, 0))
        if not length:
            return f"{array} chunk {c} ({rel})"
        lo, hi = c * length, (c + 1) * length
        if not array.startswith("data/"):  # meta/ columns and first frames: one entry per episode
            lo, hi = min(lo, n), min(hi, n)
            return f"{array} chunk {c} ({_episode_span(lo, hi) if hi > lo else 'no committed episode'})"
        steps = int(self.manifest.get("steps", 0))
        hi = min(hi, steps)
        span = f"steps {lo}-{hi - 1}"
        if self.ends is not None and len(self.ends) and hi > lo:
            starts = np.concatenate([[0], self.ends[:-1]])
            hit = np.flatnonzero((starts < hi) & (self.ends > lo))
            if len(hit):
                span += f", {_episode_span(int(hit[0]), int(hit[-1]) + 1)}"
        return f"{array} chunk {c} ({span})"

    def problem(self, rel: str, expected: list | None, found: int | None, digest: str | None = None) -> str:
        """One line for a file that does not match the manifest: expected [size, digest] or None,
        found its size (None: missing) and, when read, its digest."""
        where = self.where(rel)
        if expected is None:
            return f"{where} is not in the manifest (written after the store was finished)"
        if found is None:
            return f"{where} is missing (the manifest records {expected[0]} bytes)"
        if found != expected[0]:
            how = "truncated" if found < expected[0] else "grown"
            return f"{where} is {how}: {found} bytes, the manifest records {expected[0]}"
        return f"{where} is altered: its checksum {digest} is not the manifest's {expected[1]}"

    def error(self, problems: list[str]) -> StoreDamage:
        shown = "; ".join(problems[:5]) + (f"; and {len(problems) - 5} more" if len(problems) > 5 else "")
        return StoreDamage(f"{self.path}: damaged store: {shown}. The store's bytes are not those recorded "
                           "when it was finished, so nothing is read from it: re-make it or restore a copy "
                           f"(`seil inspect --verify {self.path}` lists every damaged chunk)")


def _fingerprint_of(attrs: dict, manifest: dict) -> str:
    body = {"attrs": {k: v for k, v in attrs.items() if k != "fingerprint"}, "manifest": manifest}
    return "sha256:" + hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _list_files(fs, root: str) -> dict[str, int]:
    """Every file under the store's root (relative path -> size), except the root zarr.json and the
    manifest, which the fingerprint covers."""
    root = root.rstrip("/")
    out = {}
    for p, info in fs.find(root, detail=True, withdirs=False).items():
        p = p.rstrip("/")
        rel = p[len(root) + 1:] if p.startswith(root + "/") else p
        if rel not in ("zarr.json", f"{MANIFEST}/zarr.json"):
            out[rel] = int(info["size"])
    return out


def _hash_files(fs, root: str, rels: list[str]) -> dict[str, tuple[int, str] | None]:
    """rel -> (size, digest) of each file as it is now (None: missing), read in batches."""
    root = root.rstrip("/")
    out: dict[str, tuple[int, str] | None] = {}
    for batch in (rels[i : i + 64] for i in range(0, len(rels), 64)):
        paths = [f"{root}/{r}" for r in batch]
        blobs = fs.cat(paths, on_error="omit")
        for r, p in zip(batch, paths):
            b = blobs.get(p)
            out[r] = None if b is None else (len(b), _digest(b))
    return out


def _read_manifest(path: str, fs, root: str, attrs: dict) -> dict:
    try:
        meta = json.loads(fs.cat_file(f"{root.rstrip('/')}/{MANIFEST}/zarr.json"))
        manifest = meta["attributes"]
        files = manifest["files"]
    except FileNotFoundError:
        raise StoreDamage(f"{path}: damaged store: it is finished (fingerprint {attrs['fingerprint']}) but its "
                          f"checksum manifest ({MANIFEST}/zarr.json) is missing; re-make it") from None
    except (ValueError, KeyError, TypeError) as e:
        raise StoreDamage(f"{path}: damaged store: its checksum manifest ({MANIFEST}/zarr.json) is unreadable "
                          f"({e}); re-make it") from None
    if _fingerprint_of(attrs, manifest) != attrs["fingerprint"]:
        raise StoreDamage(f"{path}: damaged store: its root attributes or checksum manifest changed after it was "
                          f"finished (they no longer hash to its fingerprint {attrs['fingerprint']}); re-make it")
    if not isinstance(files, dict):
        raise StoreDamage(f"{path}: damaged store: its checksum manifest has no file table; re-make it")
    return manifest


def _check_manifest(path: str, fs, root: str, attrs: dict) -> dict:
    """The manifest of a finished store, once its fingerprint and the files' list and sizes agree
    with it (cheap: one listing, nothing read); StoreDamage naming every mismatch otherwise."""
    manifest = _read_manifest(path, fs, root, attrs)
    files, present = manifest["files"], _list_files(fs, root)
    bad = sorted(set(files) ^ set(present)) + sorted(r for r in files if r in present and present[r] != files[r][0])
    if bad:
        namer = _Namer(path, manifest, _ends_if_intact(path, fs, root, manifest, set(bad)))
        raise namer.error([namer.problem(r, files.get(r), present.get(r)) for r in bad])
    return manifest


def _ends_if_intact(path: str, fs, root: str, manifest: dict, bad: set[str]) -> np.ndarray | None:
    """meta/episode_ends, read past the damage elsewhere, to name the episodes a data chunk holds."""
    if any(r.startswith("meta/episode_ends/") for r in bad):
        return None
    try:
        g = zarr.open_group(store=zarr.storage.LocalStore(_local(path), read_only=True) if _is_local(path)
                            else zarr.storage.FsspecStore(fs, path=root, read_only=True), mode="r")
        return np.asarray(g["meta/episode_ends"][: int(manifest.get("episodes", 0))])
    except Exception:  # only for the message; the damage is reported either way
        return None


class _VerifiedStore(WrapperStore):
    """A read-only zarr store that checks every file it hands zarr against the checksum manifest:
    a file the manifest records must be there with the same size and digest, and a file it does not
    record must be absent (zarr reads it as fill). Anything else raises StoreDamage, before zarr
    decodes a byte of it."""

    def __init__(self, store, manifest: dict, namer: _Namer):
        super().__init__(store)
        self.files, self.namer = manifest["files"], namer

    async def get(self, key: str, prototype=None, byte_range=None):
        if prototype is None:
            prototype = default_buffer_prototype()
        whole = await self._store.get(key, prototype)
        if key not in ("zarr.json", f"{MANIFEST}/zarr.json"):
            expected = self.files.get(key)
            if whole is not None or expected is not None:
                found = digest = None
                if whole is not None:
                    view = whole.as_numpy_array()  # no copy; hashed off the event loop (sha256 drops the GIL)
                    found = view.nbytes
                    digest = await asyncio.to_thread(_digest, view) if found > 65536 else _digest(view)
                if expected is None or found != expected[0] or digest != expected[1]:
                    raise self.namer.error([self.namer.problem(key, expected, found, digest)])
        if whole is None or byte_range is None:
            return whole
        return await self._store.get(key, prototype, byte_range)

    async def get_partial_values(self, prototype, key_ranges):
        return [await self.get(key, prototype, byte_range) for key, byte_range in key_ranges]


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


class TrajectoryStore:
    """Episodes in a Zarr group (layout in the module docstring). Use `create` or `open`."""

    def __init__(self, path: str | Path, group: zarr.Group, mode: str, storage_options: dict | None):
        self._path, self._group, self._mode, self._so = str(path), group, mode, storage_options
        self._load()

    # ---------------------------------------------------------------- create / open
    @classmethod
    def create(cls, path_or_url: str | Path, *, overwrite: bool = False, storage_options: dict | None = None,
               first_frame_shape: tuple[int, int] | None = None) -> TrajectoryStore:
        """A new empty store. `first_frame_shape` (H, W) makes first frames required from the start;
        otherwise the first episode decides whether the store has them."""
        fs, root = fsspec.core.url_to_fs(str(path_or_url), **(storage_options or {}))
        if fs.exists(root) and not overwrite:
            raise StoreError(f"{path_or_url}: already exists (pass overwrite=True to replace it)")
        group = zarr.open_group(store=_zarr_store(path_or_url, False, storage_options), mode="w")
        for name, (dtype, _) in _COLUMNS.items():
            group.create_array(f"meta/{name}", shape=(0,), chunks=(META_CHUNK,), dtype=dtype,
                               fill_value=math.nan if dtype == "float64" else None)
        group.create_array("meta/episode_ends", shape=(0,), chunks=(META_CHUNK,), dtype="int64")
        attrs: dict[str, Any] = {"format": FORMAT, "format_version": FORMAT_VERSION}
        if first_frame_shape is not None:
            h, w = (int(x) for x in first_frame_shape)
            cls._create_frames(group, (h, w, 3))
            attrs["first_frame_shape"] = [h, w, 3]
        group.update_attributes(attrs)  # last: until then the path is no store of this format
        return cls(path_or_url, group, "a", storage_options)

    @classmethod
    def open(cls, path_or_url: str | Path, mode: Literal["r", "a"] = "r",
             storage_options: dict | None = None) -> TrajectoryStore:
        """Open an existing store: "r" reads its complete episodes, "a" may also append (and trims a
        torn tail left by an interrupted append, with a warning)."""
        if mode not in ("r", "a"):
            raise StoreError(f"{path_or_url}: mode must be 'r' or 'a', got {mode!r}")
        fs, root = fsspec.core.url_to_fs(str(path_or_url), **(storage_options or {}))
        if not fs.exists(root):
            raise StoreError(f"{path_or_url}: no such store (nothing at this path)")
        if not fs.exists(f"{root}/zarr.json"):
            if fs.exists(f"{root}/.zgroup"):
                raise StoreError(f"{path_or_url}: is a Zarr v2 group, not a {FORMAT} store; "
                                 "bring a ReplayBuffer in with `seil import-replay`")
            raise StoreError(f"{path_or_url}: not a Zarr store (no zarr.json)")
        try:
            root_meta = json.loads(fs.cat_file(f"{root}/zarr.json"))
        except ValueError as e:
            raise StoreError(f"{path_or_url}: unreadable zarr.json ({e})") from None
        attrs = root_meta.get("attributes", {})
        if root_meta.get("node_type") != "group" or attrs.get("format") != FORMAT:
            raise StoreError(f"{path_or_url}: not a {FORMAT} store (format attribute is "
                             f"{attrs.get('format')!r}, expected {FORMAT!r})")
        if attrs.get("format_version") == 1:
            raise StoreError(f"{path_or_url}: format_version 1, made before stores carried a checksum manifest "
                             f"(version {FORMAT_VERSION}); its content cannot be verified. Re-make it (a run's "
                             "stages re-make theirs on their own: their keys changed with the format)")
        if attrs.get("format_version") != FORMAT_VERSION:
            raise StoreError(f"{path_or_url}: format_version {attrs.get('format_version')!r}; "
                             f"this code reads version {FORMAT_VERSION}")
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

    @staticmethod
    def _create_frames(group: zarr.Group, shape: tuple[int, int, int]) -> zarr.Array:
        dt = np.dtype("uint8")
        return group.create_array("meta/first_frame", shape=(0, *shape), chunks=(_chunk_len(shape, dt), *shape),
                                  dtype=dt, compressors=_blosc(dt))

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
                raise StoreError(f"{self._path}: meta/{name} has {arr.shape[0]} entries but meta/episode_ends "
                                 f"commits {n} episodes; the store is corrupt (written out of order?)")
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
            warnings.warn(f"{self._path}: trimmed the torn tail of an interrupted append: dropped "
                          f"{max(tails, default=0)} uncommitted episode(s) and {max(step_tails, default=0)} "
                          f"step(s), {partials} temporary file(s); {n} complete episode(s) remain",
                          stacklevel=5)  # the caller of TrajectoryStore.open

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
        return self._append_many(eps, [f"{self._path}: episode {len(self) + j} (being appended)" for j in range(len(eps))])

    def _append_many(self, episodes: list[Episode], wheres: list[str]) -> list[int]:
        self._check_writable("append to")
        if self._fingerprint is not None:
            raise StoreError(f"{self._path}: is finalized (fingerprint {self._fingerprint}); it takes no more "
                             "episodes, write a new store (concat) instead")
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
            rows = [(self._meta[name], n, np.array(values, dtype=object if dtype == "str" else dtype))
                    for (name, (dtype, _)), values in zip(_COLUMNS.items(), columns)]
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
            self._data[k] = g.create_array(f"data/{k}", shape=(0, *x.shape[1:]), overwrite=True,
                                           chunks=(_chunk_len(x.shape[1:], x.dtype), *x.shape[1:]),
                                           dtype=x.dtype, compressors=_blosc(x.dtype))
        if frame is not None and self._frames is None:
            self._frames = self._create_frames(g, frame.shape)
        self._schema = {k: (x.shape[1:], x.dtype) for k, x in data.items()}
        g.attrs["keys"] = {k: {"shape": list(s), "dtype": d.name} for k, (s, d) in self._schema.items()}

    @staticmethod
    def _validate(ep: Episode, where: str, schema: dict | None,
                  frames: tuple | bool | None) -> tuple[dict[str, np.ndarray], EpisodeMeta, np.ndarray | None]:
        """Check one episode against the store's keys and first frames (`frames`: the required shape,
        False for none, None if not yet decided)."""
        if not isinstance(ep, Episode):
            raise StoreError(f"{where}: expected an Episode, got {type(ep).__name__}")
        if not isinstance(ep.data, dict) or "action" not in ep.data:
            raise StoreError(f"{where}: data must be a dict of arrays including 'action'")
        data, lengths = {}, {}
        for k in sorted(ep.data):
            if not isinstance(k, str) or not _KEY_RE.fullmatch(k):
                raise StoreError(f"{where}: key {k!r} is not a valid name (letters, digits, _ . -)")
            x = np.asarray(ep.data[k])
            if not x.dtype.isnative:
                x = x.astype(x.dtype.newbyteorder("="))
            if x.ndim < 1 or x.dtype.kind not in "biuf":
                raise StoreError(f"{where}: key {k!r} must be a numeric array with time on axis 0, "
                                 f"got dtype {x.dtype} and shape {x.shape}")
            data[k], lengths[k] = x, x.shape[0]
        if len(set(lengths.values())) > 1:
            raise StoreError(f"{where}: keys have different lengths along time: {lengths}")
        T = lengths["action"]
        if T == 0:
            raise StoreError(f"{where}: empty episode (T=0)")
        if schema is not None:
            if set(data) != set(schema):
                raise StoreError(f"{where}: keys differ from the store's: missing {sorted(set(schema) - set(data))}, "
                                 f"unexpected {sorted(set(data) - set(schema))}")
            for k, x in data.items():
                shape, dtype = schema[k]
                if x.shape[1:] != shape or x.dtype != dtype:
                    raise StoreError(f"{where}: key {k!r} has per-step shape {x.shape[1:]} dtype {x.dtype}; "
                                     f"the store holds shape {shape} dtype {dtype}")
        for k, x in data.items():
            if x.dtype.kind == "f":
                bad = ~np.isfinite(x.reshape(T, -1)).all(axis=1)
                if bad.any():
                    raise StoreError(f"{where}: key {k!r} has non-finite values (NaN or inf) at step "
                                     f"{int(np.argmax(bad))}; actions and float observations must be finite")
        try:
            meta = EpisodeMeta.model_validate(ep.meta.model_dump() if isinstance(ep.meta, EpisodeMeta) else ep.meta)
        except pydantic.ValidationError as e:
            raise StoreError(f"{where}: invalid metadata: {_errors(e)}") from None
        meta = meta.model_copy(update={"length": T})
        _encode(meta, where)
        frame = ep.first_frame
        if frame is None:
            if frames:
                raise StoreError(f"{where}: the store has a first frame for every episode; this one has none")
        else:
            frame = np.asarray(frame)
            if frames is False:
                raise StoreError(f"{where}: the store has no first frames (its first episode had none); "
                                 "this one brings one")
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3 or (frames and frame.shape != frames):
                raise StoreError(f"{where}: first_frame has shape {frame.shape} dtype {frame.dtype}; expected "
                                 f"{frames or '(H, W, 3)'} uint8")
        return data, meta, frame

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
            yield Episode(data={k: r.read(start, stop) for k, r in readers.items()}, meta=metas[i].model_copy(),
                          first_frame=frames.read(i, i + 1)[0] if frames is not None else None)

    def read_key(self, key: str) -> np.ndarray:
        """All steps of one data key (e.g. to load a dataset into memory); split with episode_ends."""
        if key not in self._data:
            raise StoreError(f"{self._path}: no data key {key!r} (keys: {sorted(self._data)})")
        return self._data[key][: self.n_steps]

    def first_frames(self) -> np.ndarray | None:
        return self._frames[: len(self)] if self._frames is not None else None

    def select(self, *, task: int | str | None = None, source: str | None = None,
               success: bool | None = None, round: int | None = None) -> list[int]:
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
            raise StoreError(f"{self._path}: set_confidence needs one finite value per index; got "
                             f"{len(idx)} indices and values of shape {vals.shape}")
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
        fs, root = fsspec.core.url_to_fs(self._path, **(self._so or {}))
        present = _list_files(fs, root)
        stale = sorted(r for r in present if r.startswith(f"{MANIFEST}/"))
        if stale:
            raise StoreError(f"{self._path}: unexpected files under {MANIFEST}/ ({stale[:3]}); cannot finish it")
        hashed = _hash_files(fs, root, sorted(present))
        missing = sorted(r for r, v in hashed.items() if v is None)
        if missing:
            raise StoreError(f"{self._path}: files vanished while it was being finished ({missing[:3]})")
        return {"version": MANIFEST_VERSION, "digest": f"sha256/{_DIGEST_HEX * 4}",
                "episodes": len(self), "steps": self.n_steps,
                "chunk_len": {name: int(arr.chunks[0]) for name, arr in self._arrays()},
                "files": {r: [v[0], v[1]] for r, v in sorted(hashed.items())}}

    def damage(self) -> list[str]:
        """Every file of a finished store that is not what its manifest records (missing, truncated,
        altered or added), one line each naming the array, chunk and episodes; [] if none. Reads and
        hashes the whole store. StoreError if the store is not finished (nothing to check against)."""
        if self._fingerprint is None or self._manifest is None:
            raise StoreError(f"{self._path}: not finished: it has no checksum manifest to verify against")
        fs, root = fsspec.core.url_to_fs(self._path, **(self._so or {}))
        try:
            attrs = json.loads(fs.cat_file(f"{root.rstrip('/')}/zarr.json")).get("attributes", {})
        except (OSError, ValueError) as e:
            return [f"its root zarr.json is missing or unreadable ({e})"]
        if attrs.get("fingerprint") != self._fingerprint:
            return [f"it changed since it was opened (fingerprint {self._fingerprint}, now "
                    f"{attrs.get('fingerprint')})"]
        try:
            manifest = _read_manifest(self._path, fs, root, attrs)
        except StoreDamage as e:
            return [str(e).split(": damaged store: ", 1)[-1]]
        files = manifest["files"]
        present = _list_files(fs, root)
        hashed = _hash_files(fs, root, sorted(present))
        namer = _Namer(self._path, self._manifest, self._ends)
        out = []
        for r in sorted(set(files) | set(hashed)):
            got = hashed.get(r)
            if got is None or r not in files or tuple(files[r]) != got:
                out.append(namer.problem(r, files.get(r), None if got is None else got[0],
                                         None if got is None else got[1]))
        return out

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
            "path": self._path, "format_version": FORMAT_VERSION, "episodes": len(self), "steps": self.n_steps,
            "successes": sum(m.success for m in metas),
            "scored": sum(m.confidence is not None for m in metas),
            "per_task": {str(t): row for t, row in tasks.items()},
            "per_source": tally(lambda m: m.source),
            "per_round": {str(r): row for r, row in tally(lambda m: m.round).items()},
            "keys": {k: {"shape": list(s), "dtype": str(d), "chunk_steps": self._data[k].chunks[0]}
                     for k, (s, d) in self.keys.items()},
            "first_frame_shape": list(self.first_frame_shape) if self.first_frame_shape else None,
            "bytes_on_disk": int(fs.du(root, total=True)),
            "fingerprint": self._fingerprint,
            "manifest_files": len(self._manifest["files"]) if self._manifest else None,
        }


def open_checked(path_or_url: str | Path, fingerprint: str, storage_options: dict | None = None) -> TrajectoryStore:
    """Open a finished store read-only and check it is exactly the one a fingerprint was taken of."""
    store = TrajectoryStore.open(path_or_url, "r", storage_options)
    if store.fingerprint != fingerprint:
        raise StoreError(f"{path_or_url}: fingerprint is {store.fingerprint}, expected {fingerprint} "
                         "(deleted, overwritten or not finished)")
    store.check()
    return store


def open_finished(path_or_url: str | Path, storage_options: dict | None = None) -> TrajectoryStore:
    """Open a store read-only for a command that consumes it (train, score, select, merge): it must
    be finished, so that every byte read is checked against its checksum manifest."""
    store = TrajectoryStore.open(path_or_url, "r", storage_options)
    if store.fingerprint is None:
        raise StoreError(f"{path_or_url}: not finished (no checksum manifest: its writer has not finalized it, "
                         "or stopped before it did), so its content cannot be verified and it is not read. "
                         "Let its writer finish, or finish it yourself: TrajectoryStore.open(path, 'a').finalize()")
    return store


# -------------------------------------------------------------------- write-once outputs
@contextmanager
def atomic_output(path: str | Path) -> Iterator[str]:
    """Yield a temporary path beside `path`; on success move what was written there into place
    (replacing an existing `path`), on error remove it. Local paths only: for a remote URL (s3://...)
    the path itself is yielded and written in place, since object stores have no rename; a failed
    write there leaves an unfinished store, which has no fingerprint."""
    if not _is_local(path):
        yield str(path)
        return
    target = _local(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.parent / f".{target.name}.tmp-{uuid.uuid4().hex[:8]}"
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


def _copy_stores(sources: list[tuple[TrajectoryStore, list[int]]], out: str | Path, storage_options: dict | None,
                 meta_updates: dict[str, Any], frame_shape: tuple | None) -> TrajectoryStore:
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
        dst = TrajectoryStore.create(tmp, overwrite=True, storage_options=storage_options,
                                     first_frame_shape=frame_shape[:2] if frame_shape else None)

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


def write_subset(src: TrajectoryStore, indices: Iterable[int], out: str | Path, *,
                 storage_options: dict | None = None, **meta_updates: Any) -> TrajectoryStore:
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
            raise StoreError(f"{out}: cannot concatenate {s.path} (keys {_describe(s)}) with "
                             f"{filled[0].path} (keys {_describe(filled[0])})")
    frame_shape = filled[0].first_frame_shape if filled else None
    return _copy_stores([(s, list(range(len(s)))) for s in stores], out, storage_options, {}, frame_shape)


def _describe(s: TrajectoryStore) -> str:
    keys = ", ".join(f"{k} {shape} {dtype}" for k, (shape, dtype) in sorted(s.keys.items()))
    return f"{{{keys}}}, first frames {s.first_frame_shape}"


def import_replay_buffer(src_path: str | Path, out: str | Path, *, task_index: int = 0, task_name: str = "",
                         instruction: str = "", source: Literal["expert", "base", "ema"] = "expert",
                         action_key: str = "action", success: bool = True, first_frame_key: str | None = None,
                         storage_options: dict | None = None) -> TrajectoryStore:
    """Read a diffusion_policy ReplayBuffer (Zarr v2 or v3: data/<key>, meta/episode_ends) into a new
    finalized store at `out`. `action_key` is stored as 'action'. The first frame comes from
    `first_frame_key`, by default the first (alphabetically) uint8 key shaped (T, H, W, 3), if any."""
    try:
        template = EpisodeMeta(task_index=task_index, task_name=task_name, instruction=instruction, source=source,
                               success=success)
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
        raise StoreError(f"{src_path}: not a ReplayBuffer store (it needs data/<key> arrays and "
                         f"meta/episode_ends; {'missing ' if isinstance(e, KeyError) else ''}{e})") from None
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
        raise StoreError(f"{src_path}: meta/episode_ends is not increasing within the {n_steps} steps of data/ "
                         f"at episode {int(bad[0])} (ends {ends[max(0, bad[0] - 1): bad[0] + 1].tolist()})")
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
