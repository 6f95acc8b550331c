"""The artifact root: where every stage reads its inputs and writes its outputs.

A root is a local folder (`artifacts/` by default) or any fsspec URL (`s3://bucket/seil`,
`gs://...`, `memory://...`); the same code serves both, and trajectory stores under a URL go through
zarr's fsspec-backed store. A run is reconstructed from its folder alone:

    artifacts/
    `-- runs/<name>/                      one evolution run
        |-- config.yaml                   the run's config as given
        |-- expert.zarr                   the few-shot expert demos (a trajectory store)
        |-- selector/                     the trajectory selector, trained once on the expert demos
        |-- round-000/                    round k, zero-padded: round-000, round-001, ...
        |   |-- policy/                   pi_k and its EMA copy, trained on the pool
        |   |-- rollouts-base.zarr        recorded rollouts of the base model (with E_aug)
        |   |-- rollouts-ema.zarr         recorded rollouts of the EMA model
        |   |-- scored.zarr               the recorded demonstrations (successes) with confidences
        |   |-- selected.zarr             what the selection scheme kept this round
        |   |-- pool.zarr                 expert demos + everything selected so far
        |   `-- eval.json                 success rates of base and EMA, per task and mean
        `-- round-001/ ...

Every `.zarr` is a `seil_core.store.TrajectoryStore`; a finished one carries a checksum manifest
and a fingerprint over it, which is how a later stage checks that an input is exactly the one it
expects (and how every reader refuses a damaged one).

Paths in records and reports (stage manifests, the stage index, summary.json, sweep.json, the
evaluation JSONs, report.md and the CSVs) are relative to the folder of the file that holds them,
POSIX-style (`round-000/policy`, `../../runs/<name>`), never a machine's absolute path: a run or
sweep folder copied or moved keeps its records valid, and an output copied beside its neighbours
(a stage reused from another run) points at its own neighbours. A writer puts a `RecordPath` into
the data and `write_json` writes it relative to the file's folder; a reader resolves a recorded
path against the folder it read it from (`resolve`), and an absolute one, as records written before
this rule hold, as it is.
"""

from __future__ import annotations

import functools
import json
import os
import re
from pathlib import Path
from typing import Any, Literal

import fsspec

from seil_core.store import StoreError, TrajectoryStore, _is_local, _local, atomic_output

_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def relative(path: str | Path, folder: str | Path) -> str:
    """`path` as a record in `folder` holds it: relative to `folder` (POSIX separators, `..` where it
    lies outside), both taken as they are spelled (not through symlinks), a relative `path` from the
    working directory. A URL (s3://...) is no machine's path and stays as it is."""
    if "://" in str(path):
        return str(path)
    return Path(os.path.relpath(os.path.abspath(path), os.path.abspath(folder))).as_posix()


def resolve(recorded: str | Path, folder: str | Path) -> str:
    """A path read from a record in `folder`: relative ones against `folder` (normalised); an
    absolute one (a record written before paths were relative) or a URL as it is."""
    recorded = str(recorded)
    if "://" in recorded or os.path.isabs(recorded):
        return recorded
    return os.path.normpath(os.path.join(folder, recorded))


class RecordPath(str):
    """A path going into a record: in memory the text as given (`path` + `suffix`, so code that uses
    it as a path or shows it sees what it saw before), and `write_json` writes it relative to the
    folder of the file it writes (`relative`), `suffix` after it (a label such as "ckpt.pt (EMA)")."""

    def __new__(cls, path: str | Path, suffix: str = "") -> RecordPath:
        self = super().__new__(cls, f"{path}{suffix}")
        self.path, self.suffix = str(path), suffix
        return self

    def __reduce__(self):
        return (RecordPath, (self.path, self.suffix))

    def relative_to_folder(self, folder: str | Path) -> str:
        return relative(self.path, folder) + self.suffix


def _with_relative_paths(data: Any, folder: Path) -> Any:
    """`data` with every RecordPath in it (in dicts, lists, tuples) as its text relative to `folder`."""
    if isinstance(data, RecordPath):
        return data.relative_to_folder(folder)
    if isinstance(data, dict):
        return {k: _with_relative_paths(v, folder) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [_with_relative_paths(v, folder) for v in data]
    return data


def write_json(path: str | Path, data: Any, *, indent: int | None = 1) -> Path:
    """`data` as JSON at the local `path`, written beside it and moved into place: a reader (or a
    crash) never sees half a file. A `RecordPath` in it is written relative to the file's folder
    (module docstring); other values JSON does not know (paths, datetimes) are written as str."""
    path = Path(path)
    text = json.dumps(_with_relative_paths(data, path.parent), indent=indent, default=str) + "\n"
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text)
    return path


class ArtifactRoot:
    """A local folder or an fsspec URL under which runs live (layout in the module docstring)."""

    def __init__(self, url: str | Path = "artifacts", storage_options: dict | None = None):
        self.url = str(_local(url)) if _is_local(url) else str(url).rstrip("/")
        self.storage_options = storage_options

    def __repr__(self) -> str:
        return f"ArtifactRoot({self.url!r})"

    @functools.cached_property
    def fs(self) -> fsspec.AbstractFileSystem:
        """The root's filesystem (made on first use: s3:// needs s3fs installed only once it is used)."""
        return fsspec.core.url_to_fs(self.url, **(self.storage_options or {}))[0]

    @property
    def is_local(self) -> bool:
        return _is_local(self.url)

    def path(self, *parts: str) -> str:
        """`parts` joined under the root: a local path, or a URL for a remote root. The first part may
        be a path this root gave out (from run_dir, round_dir, path)."""
        if parts and str(parts[0]).startswith(self.url + "/"):
            parts = (str(parts[0])[len(self.url) + 1 :], *parts[1:])
        segments = []
        for part in parts:
            for seg in str(part).split("/"):
                if seg in ("", ".", ".."):
                    raise StoreError(f"{self.url}: bad path component {part!r} in {parts}")
                segments.append(seg)
        if self.is_local:
            return str(Path(self.url, *segments))
        return "/".join([self.url, *segments])

    def run_dir(self, name: str) -> str:
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise StoreError(f"{self.url}: run name {name!r} must be letters, digits, '_', '.', '-'")
        return self.path("runs", name)

    def round_dir(self, name: str, k: int) -> str:
        """runs/<name>/round-<k>/, k zero-padded to three digits."""
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise StoreError(f"{self.url}: round must be an integer >= 0, got {k!r}")
        self.run_dir(name)
        return self.path("runs", name, f"round-{k:03d}")

    def exists(self, *parts: str) -> bool:
        return self.fs.exists(self._fs_path(*parts))

    def makedirs(self, *parts: str) -> str:
        """Create the folder `parts` (a no-op on object stores, which have none) and return its path."""
        self.fs.makedirs(self._fs_path(*parts), exist_ok=True)
        return self.path(*parts)

    def runs(self) -> list[str]:
        """Names of the runs under this root."""
        root = self._fs_path("runs")
        if not self.fs.exists(root):
            return []
        return sorted(p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(root, detail=False))

    def rounds(self, name: str) -> list[int]:
        """The round numbers that have a folder in run `name`."""
        self.run_dir(name)
        fs_run = self._fs_path("runs", name)
        if not self.fs.exists(fs_run):
            return []
        names = (p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(fs_run, detail=False))
        return sorted(int(n[6:]) for n in names if re.fullmatch(r"round-\d{3,}", n))

    def store(self, *parts: str, mode: Literal["r", "a"] = "r") -> TrajectoryStore:
        """Open the trajectory store at `parts` under the root."""
        return TrajectoryStore.open(self.path(*parts), mode, storage_options=self.storage_options)

    def create_store(
        self, *parts: str, overwrite: bool = False, first_frame_shape: tuple[int, int] | None = None
    ) -> TrajectoryStore:
        """Create an empty trajectory store at `parts` under the root."""
        return TrajectoryStore.create(
            self.path(*parts),
            overwrite=overwrite,
            storage_options=self.storage_options,
            first_frame_shape=first_frame_shape,
        )

    def _fs_path(self, *parts: str) -> str:
        return fsspec.core.url_to_fs(self.path(*parts), **(self.storage_options or {}))[1]
