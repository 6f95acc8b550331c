"""Stage caching that cannot serve a wrong artifact.

A stage's cache key is a hash of its name, its code, the config values it uses and the fingerprints
of its input artifacts. The code part is derived from the code, not listed by hand (`code_closure`,
`code_hash`): static analysis of the source files finds what the stage body runs of this project
(`seil_core`, `envs`, `flows`): its own source and that of the module-level helpers it names
(recursively; names only in function signatures' annotations, never run, do not count), and every
project module it imports, directly or transitively: every `import` anywhere in a reached module's
file (top level and inside functions, as the code imports lazily), relative imports resolved, `from
pkg import sub` counted as the submodule, a string naming a project module (`importlib.import_module`,
a lazy-export table) as an import of it, parent packages' `__init__` included. Editing any of those
files, or the body or a helper it names, changes the key; editing another file does not. A process
computes each hash once (the code it runs is the code it imported).

Prefect keys its persisted results on that key (so a new flow run, or a UI retry, gets `Cached`
task runs), but a persisted result is only a path: before calling a stage, the flow checks the
artifact at the stage's output path against the stage's manifest (`<output>.stage.json`: key +
content fingerprint). A missing, unfinished, overwritten or foreign artifact makes the flow refresh
the cache, so the producer re-runs, and since its fingerprint feeds the keys of every stage after
it, they re-run too.

An Artifact in memory holds the paths the flow gave (absolute); the manifest and the stage index
record them relative to their own folder (seil_core/artifacts.py: the manifest names its output
`policy`, its checkpoint `policy/checkpoint-2000.pt`, the index `../runs/<name>/round-000/policy`),
so a root moved or copied elsewhere keeps its cache, and they read absolute paths as they are
(manifests and indexes written before).
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import json
import os
import textwrap
import types
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Literal

import pydantic
from prefect.cache_policies import CachePolicy

from seil_core.artifacts import RecordPath, resolve, write_json
from seil_core.store import atomic_output

Kind = Literal["store", "checkpoint", "selector", "json"]


class Artifact(pydantic.BaseModel):
    """What a stage hands the next one: a path and the content fingerprint it had when made."""

    kind: Kind
    path: str
    fingerprint: str
    seconds: float = 0.0  # wall time of the stage body that made it (for Prefect's share)
    started: float = 0.0  # epoch seconds when that body started
    info: dict[str, Any] = {}  # small summary for logs and tables (episodes, success rate, ...)
    reused_from: str | None = None  # copied from another run's output with the same key (not computed)

    def recorded(self) -> dict[str, Any]:
        """The artifact as a record holds it (`model_dump`), its paths as RecordPath, which
        `write_json` writes relative to the record's folder: `path`, `reused_from` and every info
        value that names a path in the artifact (a checkpoint in a policy folder)."""
        data = self.model_dump()
        data["path"] = RecordPath(self.path)
        if self.reused_from is not None:
            data["reused_from"] = RecordPath(self.reused_from)
        data["info"] = {k: RecordPath(v) if _inside(v, self.path) else v for k, v in self.info.items()}
        return data

    @classmethod
    def from_record(cls, data: dict[str, Any], folder: str | Path) -> Artifact:
        """The artifact a record in `folder` holds (`recorded`), its paths resolved against `folder`;
        a record with absolute paths (written before they were relative) as it is."""
        artifact = cls.model_validate(data)
        path = resolve(artifact.path, folder)
        info = {k: resolve(v, folder) if _inside(v, artifact.path) else v for k, v in artifact.info.items()}
        reused = None if artifact.reused_from is None else resolve(artifact.reused_from, folder)
        return artifact.model_copy(update={"path": path, "info": info, "reused_from": reused})


def _inside(value: Any, path: str) -> bool:
    """True when `value` is a path in (or at) the artifact at `path` (both absolute, or both relative
    as a record holds them)."""
    if not isinstance(value, str) or not value or "://" in value or "://" in path:
        return False
    value, path = os.path.abspath(value), os.path.abspath(path)
    return value == path or value.startswith(path.rstrip("/") + "/")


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


# ----------------------------------------------------------------------------- the code part of a key
# Derived from the code, not listed by hand: static analysis of the source files (nothing is imported).
PROJECT_PACKAGES = ("seil_core", "envs", "flows")
PROJECT_ROOT = Path(__file__).resolve().parent.parent  # the folder holding the three packages


@dataclass(frozen=True)
class CodeClosure:
    """What a stage body runs of this project: `parts`, the top-level definitions of the body's own
    module `module` that it reaches (itself first, then the helpers it names, recursively), and
    `modules`, every project module it imports directly or transitively (whole files)."""

    module: str
    parts: tuple[str, ...]
    modules: tuple[str, ...]


@dataclass(frozen=True)
class _Tree:
    """The project modules found under a root: names of modules and of packages (`__init__.py`)."""

    root: Path
    modules: frozenset[str]
    packages: frozenset[str]

    @classmethod
    def scan(cls, root: Path) -> _Tree:
        modules, packages = set(), set()
        for top in PROJECT_PACKAGES:
            for f in (root / top).rglob("*.py"):
                parts = f.relative_to(root).with_suffix("").parts
                if not all(p.isidentifier() for p in parts):
                    continue
                if parts[-1] == "__init__":
                    parts = parts[:-1]
                    packages.add(".".join(parts))
                modules.add(".".join(parts))
        return cls(root, frozenset(modules), frozenset(packages))

    def file(self, name: str) -> Path | None:
        """The source file of project module `name` (a package's `__init__.py`)."""
        if name not in self.modules:
            return None
        parts = name.split(".")
        if name in self.packages:
            return self.root.joinpath(*parts, "__init__.py")
        return self.root.joinpath(*parts[:-1], parts[-1] + ".py")


def _module_file(name: str, root: Path) -> Path | None:
    """The source file of project module `name` under `root`."""
    return _Tree.scan(root).file(name)


@cache
def _parsed(source: bytes) -> ast.Module:
    return ast.parse(source)


def _import_targets(node: ast.AST, importer: str, tree: _Tree) -> list[tuple[str | None, str]]:
    """(bound name or None, project module) for what an import statement in module `importer`
    loads, or for a string naming a project module (`importlib.import_module("envs.eaug")`, a
    lazy-export table)."""
    out: list[tuple[str | None, str]] = []
    if isinstance(node, ast.Import):
        for a in node.names:
            if a.name in tree.modules:
                out.append((a.asname or a.name.partition(".")[0], a.name))
    elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
            pkg = (importer if importer in tree.packages else importer.rpartition(".")[0]).split(".")
            pkg = pkg[: len(pkg) - (node.level - 1)]
            base = ".".join([*pkg, *([node.module] if node.module else [])])
        if base in tree.modules:
            out.append((None, base))
        for a in node.names:
            sub = f"{base}.{a.name}"
            if a.name != "*" and sub in tree.modules:
                out.append((a.asname or a.name, sub))  # `from pkg import submodule`
            elif a.name != "*" and base in tree.modules:
                out.append((a.asname or a.name, base))
    elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in tree.modules:
        out.append((None, node.value))
    return out


@cache
def _module_imports(name: str, source: bytes, tree: _Tree) -> frozenset[str]:
    """Every project module that module `name` (of that source) imports anywhere in its file (top
    level, inside functions, under TYPE_CHECKING: the code imports lazily), and its parent packages."""
    found = {m for node in ast.walk(_parsed(source)) for _, m in _import_targets(node, name, tree)}
    parts = name.split(".")
    found.update(".".join(parts[:i]) for i in range(1, len(parts)))
    return frozenset(found & tree.modules - {name})


def _module_closure(seeds: Iterable[str], tree: _Tree) -> dict[str, bytes]:
    """The seeds' import closure: module name -> source, sorted by name."""
    todo, seen = [m for m in seeds if m in tree.modules], {}
    while todo:
        m = todo.pop()
        if m not in seen:
            seen[m] = tree.file(m).read_bytes()
            todo.extend(_module_imports(m, seen[m], tree))
    return dict(sorted(seen.items()))


def _walk_code(node: ast.AST) -> Iterator[ast.AST]:
    """ast.walk without function signatures' annotations (never run: `from __future__ import
    annotations`). Class-level annotations stay: they define dataclass and pydantic fields."""
    todo = [node]
    while todo:
        n = todo.pop()
        yield n
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
            todo.extend(c for c in ast.iter_child_nodes(n) if c is not n.returns)
        elif isinstance(n, ast.arguments):  # defaults stay; an `ast.arg` is a name and its annotation
            todo.extend(c for c in ast.iter_child_nodes(n) if not isinstance(c, ast.arg))
        else:
            todo.extend(ast.iter_child_nodes(n))


def _top_level(module: ast.Module, name: str, tree: _Tree) -> tuple[dict[str, list[ast.stmt]], dict[str, set[str]]]:
    """A module's top-level definitions (name -> statements) and imported project names (name -> modules)."""
    defs: dict[str, list[ast.stmt]] = {}
    imported: dict[str, set[str]] = {}
    for stmt in module.body:
        if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defs.setdefault(stmt.name, []).append(stmt)
        elif isinstance(stmt, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            for t in stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name):
                        defs.setdefault(n.id, []).append(stmt)
        elif isinstance(stmt, (ast.Import, ast.ImportFrom)):
            for bound, m in _import_targets(stmt, name, tree):
                if bound is not None:
                    imported.setdefault(bound, set()).add(m)
    return defs, imported


def _segment(lines: list[bytes], stmt: ast.stmt) -> bytes:
    first = min([stmt.lineno, *(d.lineno for d in getattr(stmt, "decorator_list", []))])
    return b"\n".join(lines[first - 1 : stmt.end_lineno])


@cache
def _closure(module: str, qualname: str, root: Path) -> tuple[CodeClosure, str] | None:
    """For a top-level function of a project module (else None)."""
    tree = _Tree.scan(root)
    f = tree.file(module)
    if f is None or "." in qualname:
        return None
    source = f.read_bytes()
    defs, imported = _top_level(_parsed(source), module, tree)
    if qualname not in defs:
        return None
    parts, seeds, todo = [qualname], set(), [qualname]
    while todo:
        for stmt in defs[todo.pop()]:
            for n in _walk_code(stmt):
                seeds.update(m for _, m in _import_targets(n, module, tree))
                if isinstance(n, ast.Name) and not isinstance(n.ctx, ast.Store):
                    seeds.update(imported.get(n.id, ()))
                    if n.id in defs and n.id not in parts:
                        parts.append(n.id)
                        todo.append(n.id)
    sources = _module_closure(seeds, tree)
    closure = CodeClosure(module, (qualname, *sorted(parts[1:])), tuple(sources))
    h = hashlib.sha256(f"{module}.{qualname}\0".encode())
    lines = source.splitlines()
    for part in closure.parts:
        for stmt in defs[part]:
            h.update(f"{module}:{part}\0".encode() + _segment(lines, stmt) + b"\0")
    for m, src in sources.items():
        h.update(m.encode() + b"\0" + src + b"\0")
    return closure, h.hexdigest()[:16]


def _code_fingerprint(code: types.CodeType) -> bytes:
    """Bytecode, names and constants of a code object and those nested in it (stable across processes)."""
    parts = [code.co_code, repr((code.co_names, code.co_varnames, code.co_freevars)).encode()]
    for c in code.co_consts:
        parts.append(_code_fingerprint(c) if isinstance(c, types.CodeType) else repr(c).encode())
    return b"\0".join(parts)


def _code_names(code: types.CodeType) -> set[str]:
    return set(code.co_names).union(*(_code_names(c) for c in code.co_consts if isinstance(c, types.CodeType)))


@cache
def _foreign_closure(body: Callable, root: Path) -> tuple[CodeClosure, str]:
    """For a body that is not a top-level function of a project module (a stand-in a test or a
    script puts into STAGES): its source (or bytecode, when there is no source file), and the
    closure of the project modules it imports or whose objects it names among its globals."""
    tree = _Tree.scan(root)
    seeds: set[str] = set()
    module = getattr(body, "__module__", None) or ""
    try:
        own = textwrap.dedent(inspect.getsource(body)).encode()
        seeds.update(m for n in _walk_code(_parsed(own)) for _, m in _import_targets(n, module, tree))
    except (OSError, TypeError, SyntaxError):
        own = _code_fingerprint(body.__code__)
    for name in _code_names(body.__code__):
        seeds.add(name)  # `import envs.eaug` names it in the bytecode
        value = getattr(body, "__globals__", {}).get(name)
        owner = value.__name__ if isinstance(value, types.ModuleType) else getattr(value, "__module__", None)
        if isinstance(owner, str):
            seeds.add(owner)
    sources = _module_closure(seeds, tree)
    closure = CodeClosure(module, (getattr(body, "__qualname__", repr(body)),), tuple(sources))
    h = hashlib.sha256(f"{module}.{closure.parts[0]}\0".encode() + own + b"\0")
    for m, src in sources.items():
        h.update(m.encode() + b"\0" + src + b"\0")
    return closure, h.hexdigest()[:16]


def _closure_of(body: Callable, root: Path | None) -> tuple[CodeClosure, str]:
    root = (Path(root) if root is not None else PROJECT_ROOT).resolve()
    found = _closure(getattr(body, "__module__", None) or "", getattr(body, "__qualname__", ""), root)
    return found if found is not None else _foreign_closure(body, root)


def code_closure(body: Callable, root: Path | None = None) -> CodeClosure:
    """What of this project stage body `body` runs, read from the source files under `root`
    (default: where the packages are installed, this repository)."""
    return _closure_of(body, root)[0]


def code_hash(body: Callable, root: Path | None = None) -> str:
    """Hash of the code stage body `body` runs: its own source and that of the helpers of its module
    it names, plus the source of every project module in its closure (`code_closure`). Editing any
    of them invalidates the stage. Computed once per process (the code it runs is the code it
    imported); `clear_code_cache` forgets it (tests that edit files)."""
    return _closure_of(body, root)[1]


def clear_code_cache() -> None:
    """Forget the code hashes computed in this process (the parse caches are keyed on source)."""
    _closure.cache_clear()
    _foreign_closure.cache_clear()


def stage_key(stage: str, code: str, config: dict, inputs: dict[str, Artifact | None]) -> str:
    """The stage's cache key: its name, its code (`code_hash(stage.body)`), the config values it
    uses and the fingerprints of its inputs."""
    payload = {
        "stage": stage,
        "code": code,
        "config": config,
        "inputs": {k: (v.fingerprint if v is not None else None) for k, v in sorted(inputs.items())},
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def manifest_path(out: str | Path) -> Path:
    out = Path(out)
    return out.parent / f"{out.name}.stage.json"


def write_manifest(artifact: Artifact, key: str) -> None:
    """`<output>.stage.json`: the key and the artifact, its paths relative to the manifest's folder."""
    write_json(manifest_path(artifact.path), {"key": key, "artifact": artifact.recorded()})


def valid_output(out: str | Path, key: str) -> Artifact | None:
    """The artifact at `out` if a previous run of the same stage (same key) made exactly it (its
    paths absolute again: resolved against the manifest's folder)."""
    mp = manifest_path(out)
    try:
        manifest = json.loads(mp.read_text())
        artifact = Artifact.from_record(manifest["artifact"], mp.parent)
    except (OSError, ValueError, KeyError, TypeError, AttributeError, pydantic.ValidationError):
        return None
    if manifest.get("key") != key or os.path.abspath(artifact.path) != os.path.abspath(out):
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


def _indexed(f: Path) -> list[str]:
    """The outputs an index file lists, absolute (recorded relative to the index folder, or absolute
    by indexes written before); [] for a missing or unreadable one."""
    try:
        paths = json.loads(f.read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(paths, list):
        return []
    folder = f.parent.resolve()
    return [resolve(p, folder) for p in paths if isinstance(p, str)]


def record_output(index: str | Path, key: str, out: str | Path) -> None:
    """Remember that `out` holds a finished output of `key` (relative to the index folder)."""
    f = _index_file(Path(index).resolve(), key)  # relative between resolved paths, as _indexed reads them
    f.parent.mkdir(parents=True, exist_ok=True)
    out = str(Path(out).resolve())
    paths = [p for p in _indexed(f) if p != out] + [out]
    write_json(f, [RecordPath(p) for p in paths], indent=None)


def find_reusable(index: str | Path, key: str, out: str | Path) -> Artifact | None:
    """A finished output of `key` elsewhere under the root that is still exactly what it was."""
    here = str(Path(out).resolve())
    for p in reversed(_indexed(_index_file(index, key))):
        if p != here:
            artifact = valid_output(p, key)
            if artifact is not None:
                return artifact
    return None


def _moved(value: str, src: str, out: str | Path) -> str:
    """`value`, a path in the artifact at `src`, as the same path in its copy at `out`."""
    rel = os.path.relpath(os.path.abspath(value), os.path.abspath(src))
    return str(out) if rel == "." else os.path.join(str(out), rel)


def copy_artifact(src: Artifact, out: str | Path, started: float, seconds: float) -> Artifact:
    """`src` copied to `out` (beside it, then renamed into place), its info's paths moved along."""
    import shutil

    out = Path(out)
    with atomic_output(out) as tmp:
        if Path(src.path).is_dir():
            shutil.copytree(src.path, tmp)
        else:
            shutil.copy2(src.path, tmp)
    fp = fingerprint_of(src.kind, out)
    if fp != src.fingerprint:
        raise RuntimeError(f"copy of {src.path} to {out} changed its fingerprint ({src.fingerprint} -> {fp})")
    info = {k: (_moved(v, src.path, out) if _inside(v, src.path) else v) for k, v in src.info.items()}
    return Artifact(
        kind=src.kind, path=str(out), fingerprint=fp, started=started, seconds=seconds, info=info, reused_from=src.path
    )
