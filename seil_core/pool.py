"""The pool: what the next policy trains on, growing by each round's selected episodes.

pool_0 = the expert demos; pool_{k+1} = pool_k + the episodes selected in round k. An episode never
enters twice.

Identity of an episode = where it was first written: (fingerprint of that store, index in it).
The store keeps this as `provenance` from the first copy on (`write_subset`/`concat` set
{store, fingerprint, episode} when an episode has none and keep it afterwards), so a recorded
rollout is the same episode in the recorded store, the scored store, the selected store and every
pool; an episode without provenance is identified by the store it is in now, which is exactly the
provenance the merge gives it. Provenance without a fingerprint (`import_replay_buffer`) falls
back to the original store's path. Why not a content hash: it would mean reading every step of
every pool episode (per-step camera images included) at each merge, and two rollouts that happen
to be identical are still two recordings; provenance is in the metadata, read without the data.

Everything else the metadata holds travels with the episode: round, source model (base / EMA),
confidence, initial state, E_aug offsets, seed.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from seil_core.store import EpisodeMeta, StoreError, TrajectoryStore, concat, open_finished, write_subset


def episode_id(meta: EpisodeMeta, store: TrajectoryStore, index: int) -> tuple[str, int]:
    """The identity described in the module docstring."""
    p = meta.provenance
    if "episode" in p and (p.get("fingerprint") or p.get("store")):
        origin = p.get("fingerprint") or f"path:{p['store']}"
        return origin, int(p["episode"])
    return store.fingerprint or store.compute_fingerprint(), index


def ids(store: TrajectoryStore) -> list[tuple[str, int]]:
    return [episode_id(m, store, i) for i, m in enumerate(store.metas())]


def merge(pool_path: str | Path, add_path: str | Path, out_path: str | Path) -> TrajectoryStore:
    """The next pool at `out_path`: every episode of the pool, then those of `add` not already in it
    (in add's order). Refuses failed episodes (the pool holds demonstrations: experts and recorded
    successes) and stores whose keys or first frames differ."""
    pool, add = open_finished(pool_path), open_finished(add_path)
    failed = add.select(success=False)
    if failed:
        raise StoreError(
            f"{add_path}: episode {failed[0]} ({len(failed)} in all) is not a success; the pool "
            "takes recorded successes only (select them with `seil select`)"
        )
    seen = set(ids(pool))
    new = []
    for i, key in enumerate(ids(add)):
        if key not in seen:  # also drops an episode repeated within `add`
            seen.add(key)
            new.append(i)
    if len(new) == len(add):
        return concat([pool, add], out_path)
    # write_subset gives each kept episode the provenance it has or {add, fingerprint, i}: its identity
    local_dir = None if "://" in str(out_path) else Path(out_path).parent
    if local_dir is not None:
        local_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".merge-", dir=local_dir))
    try:
        return concat([pool, write_subset(add, new, tmp / "add.zarr")], out_path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
