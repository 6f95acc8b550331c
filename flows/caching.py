"""Stage caching that cannot serve a wrong artifact.

A stage's cache key is a hash of its name, its code (the source of the modules it runs), the config
values it uses and the fingerprints of its input artifacts. Prefect keys its persisted results on
that (so a new flow run, or a UI retry, gets `Cached` task runs), but a persisted result is only a
path: before calling a stage, the flow checks the artifact at the stage's output path against the
stage's manifest (`<output>.stage.json`: key + content fingerprint). A missing, unfinished,
overwritten or foreign artifact makes the flow refresh the cache, so the producer re-runs, and since
its fingerprint feeds the keys of every stage after it, they re-run too.
"""
from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import os
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import pydantic
from prefect.cache_policies import CachePolicy

from seil_core.artifacts import write_json

Kind = Literal["store", "checkpoint", "selector", "json"]


class Artifact(pydantic.BaseModel):
    """What a stage hands the next one: a path and the content fingerprint it had when made."""

    kind: Kind
    path: str
    fingerprint: str
    seconds: float = 0.0          # wall time of the stage body that made it (for Prefect's share)
    started: float = 0.0          # epoch seconds when that body started
    info: dict[str, Any] = {}     # small summary for logs and tables (episodes, success rate, ...)
    reused_from: str | None = None  # copied from another run's output with the same key (not computed)


def _hash_files(path: Path) -> str | None:
    """sha256 over a file, or over a folder's files (relative names + bytes, sorted)."""
    h = hashlib.sha256()
    if path.is_file():
        files = [path]
        base = path.parent
    elif path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file())
        base = path
    else:
        return None
    for f in files:
        h.update(str(f.relative_to(base)).encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return "sha256:" + h.hexdigest()


def fingerprint_of(kind: Kind, path: str | Path) -> str | None:
    """The artifact's current content fingerprint; None when it is missing or unfinished."""
    if kind == "store":
        from seil_core.store import StoreError, TrajectoryStore

        try:
            store = TrajectoryStore.open(path)
        except (StoreError, FileNotFoundError, OSError):
            return None
        if store.fingerprint is None or not store.verify():
            return None
        return store.fingerprint
    return _hash_files(Path(path))


def make_artifact(kind: Kind, path: str | Path, started: float, seconds: float, **info) -> Artifact:
    fp = fingerprint_of(kind, path)
    if fp is None:
        raise RuntimeError(f"stage output {path} is missing or unfinished")
    return Artifact(kind=kind, path=str(path), fingerprint=fp, started=started, seconds=seconds, info=info)


@lru_cache(maxsize=None)
def code_hash(modules: tuple[str, ...]) -> str:
    """Hash of the source of the modules a stage runs: editing any of them invalidates the stage."""
    h = hashlib.sha256()
    for name in sorted(modules):
        h.update(name.encode() + b"\0" + inspect.getsource(importlib.import_module(name)).encode())
    return h.hexdigest()[:16]


def stage_key(stage: str, modules: tuple[str, ...], config: dict, inputs: dict[str, Artifact | None]) -> str:
    payload = {
        "stage": stage,
        "code": code_hash(modules),
        "config": config,
        "inputs": {k: (v.fingerprint if v is not None else None) for k, v in sorted(inputs.items())},
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def manifest_path(out: str | Path) -> Path:
    out = Path(out)
    return out.parent / f"{out.name}.stage.json"


def write_manifest(artifact: Artifact, key: str) -> None:
    write_json(manifest_path(artifact.path), {"key": key, "artifact": artifact.model_dump()})


def valid_output(out: str | Path, key: str) -> Artifact | None:
    """The artifact at `out` if a previous run of the same stage (same key) made exactly it."""
    mp = manifest_path(out)
    try:
        manifest = json.loads(mp.read_text())
        artifact = Artifact.model_validate(manifest["artifact"])
    except (OSError, ValueError, KeyError, pydantic.ValidationError):
        return None
    if manifest.get("key") != key or Path(artifact.path) != Path(out):
        return None
    if fingerprint_of(artifact.kind, out) != artifact.fingerprint:
        return None
    return artifact


class StageKeyPolicy(CachePolicy):
    """Prefect cache policy reading the key the flow computed (the task's `key` argument) and the
    output path: a persisted result names one path, so two runs with the same key each get their
    own (sharing between runs goes through the stage index, which copies)."""

    def compute_key(self, task_ctx, inputs: dict[str, Any], flow_parameters: dict[str, Any], **kwargs) -> str | None:
        if inputs.get("key") is None:
            return None
        return hashlib.sha256(f"{inputs['key']}\0{inputs.get('out')}".encode()).hexdigest()


# ----------------------------------------------------------------------------- reuse across runs
# A stage key names exactly what a stage computes (code, config values, input fingerprints), not where
# it writes. Runs under one artifact root that share a key (the ablation rows of a sweep share their
# expert demos, selector and round 0; schemes share round 1's rollouts) copy the finished output
# instead of recomputing it. The index only points at outputs; each is re-validated before a copy.

def _index_file(index: str | Path, key: str) -> Path:
    return Path(index) / f"{key}.json"


def record_output(index: str | Path, key: str, out: str | Path) -> None:
    """Remember that `out` holds a finished output of `key`."""
    f = _index_file(index, key)
    f.parent.mkdir(parents=True, exist_ok=True)
    try:
        paths = json.loads(f.read_text())
    except (OSError, ValueError):
        paths = []
    out = str(Path(out).resolve())
    paths = [p for p in paths if p != out] + [out]
    write_json(f, paths, indent=None)


def find_reusable(index: str | Path, key: str, out: str | Path) -> Artifact | None:
    """A finished output of `key` elsewhere under the root that is still exactly what it was."""
    try:
        paths = json.loads(_index_file(index, key).read_text())
    except (OSError, ValueError):
        return None
    here = Path(out).resolve()
    for p in reversed(paths):
        if Path(p) != here:
            artifact = valid_output(p, key)
            if artifact is not None:
                return artifact
    return None


def copy_artifact(src: Artifact, out: str | Path, started: float, seconds: float) -> Artifact:
    """`src` copied to `out` (beside it, then renamed into place), its info's paths moved along."""
    import shutil

    out = Path(out)
    tmp = out.with_name(f".{out.name}.copy{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp) if tmp.is_dir() else tmp.unlink()
    if Path(src.path).is_dir():
        shutil.copytree(src.path, tmp)
    else:
        shutil.copy2(src.path, tmp)
    os.replace(tmp, out)
    fp = fingerprint_of(src.kind, out)
    if fp != src.fingerprint:
        raise RuntimeError(f"copy of {src.path} to {out} changed its fingerprint ({src.fingerprint} -> {fp})")
    info = {k: (str(out) + v[len(src.path):] if isinstance(v, str) and v.startswith(src.path) else v)
            for k, v in src.info.items()}
    return Artifact(kind=src.kind, path=str(out), fingerprint=fp, started=started, seconds=seconds, info=info,
                    reused_from=src.path)
