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

Modules: `schema` (Episode, EpisodeMeta, the meta/ columns, StoreError), `storage` (paths, codecs,
chunked appends and reads), `integrity` (the checksum manifest, StoreDamage), `opening` (`_Opening`,
TrajectoryStore's base: `open` with its format and manifest checks, the committed episodes, the trim
of a torn tail), `trajectories` (TrajectoryStore: create, append, read, score, finalize, summary;
open_checked, open_finished), `outputs` (atomic_output, write_subset, concat), `replay`
(import_replay_buffer). Every name is re-exported here.
"""

from .integrity import (
    _CHUNK_RE,
    _DIGEST_HEX,
    MANIFEST,
    MANIFEST_VERSION,
    StoreDamage,
    _check_manifest,
    _damage,
    _digest,
    _ends_if_intact,
    _episode_span,
    _fingerprint_of,
    _hash_files,
    _list_files,
    _Namer,
    _read_manifest,
    _scan_files,
    _VerifiedStore,
)
from .opening import _Opening
from .outputs import _COPY_FIELDS, _copy_stores, _describe, _write_batched, atomic_output, concat, write_subset
from .replay import import_replay_buffer
from .schema import (
    _COLUMNS,
    _KEY_RE,
    CHUNK_BYTES,
    FORMAT,
    FORMAT_VERSION,
    META_CHUNK,
    Episode,
    EpisodeMeta,
    StoreError,
    _decode,
    _encode,
    _errors,
    _validate_episode,
)
from .storage import _append_rows, _BlockReader, _blosc, _chunk_len, _is_local, _local, _same_location, _zarr_store
from .trajectories import TrajectoryStore, open_checked, open_finished

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "CHUNK_BYTES",
    "META_CHUNK",
    "MANIFEST",
    "MANIFEST_VERSION",
    "StoreError",
    "StoreDamage",
    "EpisodeMeta",
    "Episode",
    "TrajectoryStore",
    "open_checked",
    "open_finished",
    "atomic_output",
    "write_subset",
    "concat",
    "import_replay_buffer",
]
