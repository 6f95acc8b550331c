"""The checksum manifest of a finished store and its verification (package docstring, "Integrity"):
the fingerprint over root attributes and manifest, listing and hashing a store's files, naming the
array, chunk and episodes a damaged file holds (`_Namer`), and the read-time check of every byte
(`_VerifiedStore`)."""

from __future__ import annotations

import asyncio
import hashlib
import json
import re

import fsspec
import numpy as np
import zarr
from zarr.core.buffer import default_buffer_prototype
from zarr.storage import WrapperStore

from .schema import StoreError
from .storage import _is_local, _local


class StoreDamage(StoreError):
    """A finished store's bytes are not those its checksum manifest records (a chunk missing,
    truncated, altered or added); the message names the store, the array and the episodes hit."""

    exit_code = 1  # a failure, not bad input


MANIFEST = "manifest"  # the group whose attributes hold a finished store's checksum manifest
MANIFEST_VERSION = 1
_DIGEST_HEX = 32  # sha256, first 128 bits: an accidental collision is out of reach


def _digest(b) -> str:
    """sha256 (first 128 bits, hex) of bytes or a contiguous buffer."""
    return hashlib.sha256(b).hexdigest()[:_DIGEST_HEX]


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
        return StoreDamage(
            f"{self.path}: damaged store: {shown}. The store's bytes are not those recorded "
            "when it was finished, so nothing is read from it: re-make it or restore a copy "
            f"(`seil inspect --verify {self.path}` lists every damaged chunk)"
        )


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
        rel = p[len(root) + 1 :] if p.startswith(root + "/") else p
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
        raise StoreDamage(
            f"{path}: damaged store: it is finished (fingerprint {attrs['fingerprint']}) but its "
            f"checksum manifest ({MANIFEST}/zarr.json) is missing; re-make it"
        ) from None
    except (ValueError, KeyError, TypeError) as e:
        raise StoreDamage(
            f"{path}: damaged store: its checksum manifest ({MANIFEST}/zarr.json) is unreadable ({e}); re-make it"
        ) from None
    if _fingerprint_of(attrs, manifest) != attrs["fingerprint"]:
        raise StoreDamage(
            f"{path}: damaged store: its root attributes or checksum manifest changed after it was "
            f"finished (they no longer hash to its fingerprint {attrs['fingerprint']}); re-make it"
        )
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
        g = zarr.open_group(
            store=zarr.storage.LocalStore(_local(path), read_only=True)
            if _is_local(path)
            else zarr.storage.FsspecStore(fs, path=root, read_only=True),
            mode="r",
        )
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


def _scan_files(path: str, so: dict | None, episodes: int, steps: int, arrays: list) -> dict:
    """The manifest of a store's files as they are now: each one's size and digest (`TrajectoryStore._scan`)."""
    fs, root = fsspec.core.url_to_fs(path, **(so or {}))
    present = _list_files(fs, root)
    stale = sorted(r for r in present if r.startswith(f"{MANIFEST}/"))
    if stale:
        raise StoreError(f"{path}: unexpected files under {MANIFEST}/ ({stale[:3]}); cannot finish it")
    hashed = _hash_files(fs, root, sorted(present))
    missing = sorted(r for r, v in hashed.items() if v is None)
    if missing:
        raise StoreError(f"{path}: files vanished while it was being finished ({missing[:3]})")
    return {
        "version": MANIFEST_VERSION,
        "digest": f"sha256/{_DIGEST_HEX * 4}",
        "episodes": episodes,
        "steps": steps,
        "chunk_len": {name: int(arr.chunks[0]) for name, arr in arrays},
        "files": {r: [v[0], v[1]] for r, v in sorted(hashed.items())},
    }


def _damage(
    path: str, so: dict | None, fingerprint: str | None, opened_manifest: dict | None, ends: np.ndarray
) -> list[str]:
    """What `TrajectoryStore.damage` returns, for the store at `path` as it was opened (its
    fingerprint, manifest and committed episode ends)."""
    if fingerprint is None or opened_manifest is None:
        raise StoreError(f"{path}: not finished: it has no checksum manifest to verify against")
    fs, root = fsspec.core.url_to_fs(path, **(so or {}))
    try:
        attrs = json.loads(fs.cat_file(f"{root.rstrip('/')}/zarr.json")).get("attributes", {})
    except (OSError, ValueError) as e:
        return [f"its root zarr.json is missing or unreadable ({e})"]
    if attrs.get("fingerprint") != fingerprint:
        return [f"it changed since it was opened (fingerprint {fingerprint}, now {attrs.get('fingerprint')})"]
    try:
        manifest = _read_manifest(path, fs, root, attrs)
    except StoreDamage as e:
        return [str(e).split(": damaged store: ", 1)[-1]]
    files = manifest["files"]
    present = _list_files(fs, root)
    hashed = _hash_files(fs, root, sorted(present))
    namer = _Namer(path, opened_manifest, ends)
    out = []
    for r in sorted(set(files) | set(hashed)):
        got = hashed.get(r)
        if got is None or r not in files or tuple(files[r]) != got:
            out.append(namer.problem(r, files.get(r), None if got is None else got[0], None if got is None else got[1]))
    return out
