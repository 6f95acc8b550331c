"""Compiled MuJoCo models kept on disk, so an env is built in a third to two fifths of the time.

Building a LIBERO env is ~90% MuJoCo compiling the scene's XML (`mj_loadXML`: meshes, their
convex hulls, textures): 2.6 s of 2.8 for libero_object task 0 without textures in a cProfile,
and every worker of every stage pays it again for every task it runs. The compiled model saved
in MuJoCo's binary format (MJB) loads in ~0.2-0.4 s and simulates bit for bit as the compiled one
(tests/test_model_cache.py); a whole build then took 1.11 s instead of 2.77 (5.41 -> 1.78 s with
textures; bench/simulator.py, libero_spatial task 0, docs/benchmarks.md).

The key of a cached model is a hash of everything the compile reads: the XML text itself, the
MuJoCo version and the path, size and modification time of every file the XML names (meshes,
textures). The file carries a CRC-32 of its bytes, checked at every load: a damaged or truncated
file is never used; it is compiled again and replaced. Writes are atomic (temp file, then rename),
so processes building the same scene side by side at worst both compile it.

Where: `$SEIL_MODEL_CACHE` (default `~/.cache/seil/models`); `SEIL_MODEL_CACHE=off` compiles
every time. Size: at most `$SEIL_MODEL_CACHE_GB` (default 10) GB, the least recently used files
removed first. A scene takes ~100 MB without textures and ~240 MB with them (libero_object).
"""

from __future__ import annotations

import hashlib
import os
import re
import struct
import tempfile
import zlib
from pathlib import Path

import mujoco

_MAGIC = b"SEILMJB1"
_HEADER = struct.Struct("<8sIQ")  # magic, crc32 of the MJB bytes, their length
_FILE_ATTR = re.compile(r'\bfile\w*="([^"]+)"')
DEFAULT_GB = 10.0


def cache_dir() -> Path | None:
    """The cache folder, or None when caching is off."""
    where = os.environ.get("SEIL_MODEL_CACHE", "")
    if where.strip().lower() in ("off", "0", "false", "no"):
        return None
    return Path(where).expanduser() if where else Path.home() / ".cache" / "seil" / "models"


def model_key(xml: str) -> str:
    """What a compile of `xml` depends on, hashed: the text, MuJoCo's version and every named file's
    path, size and modification time."""
    h = hashlib.sha256()
    h.update(mujoco.__version__.encode() + b"\0" + xml.encode())
    for name in sorted(set(_FILE_ATTR.findall(xml))):
        try:
            st = os.stat(name)
            h.update(f"\0{name}\0{st.st_size}\0{st.st_mtime_ns}".encode())
        except OSError:
            h.update(f"\0{name}\0missing".encode())  # relative to a meshdir, or absent: the text decides
    return h.hexdigest()[:32]


def compile_model(xml: str) -> mujoco.MjModel:
    """`mujoco.MjModel.from_xml_string(xml)`, served from the cache when it holds this model."""
    folder = cache_dir()
    if folder is None:
        return mujoco.MjModel.from_xml_string(xml)
    path = folder / f"{model_key(xml)}.mjb"
    model = _load(path)
    if model is not None:
        return model
    model = mujoco.MjModel.from_xml_string(xml)
    try:
        _save(model, path)
        _evict(folder, keep=path)
    except OSError:
        pass  # a full or read-only disk costs the next build a compile, nothing else
    return model


def _load(path: Path) -> mujoco.MjModel | None:
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    if len(blob) >= _HEADER.size:
        magic, crc, size = _HEADER.unpack_from(blob)
        body = memoryview(blob)[_HEADER.size :]
        if magic == _MAGIC and size == len(body) and zlib.crc32(body) == crc:
            try:
                # from MuJoCo's in-memory file system: what is loaded is the bytes just checked
                model = mujoco.MjModel.from_binary_path("model.mjb", {"model.mjb": bytes(body)})
            except Exception:
                model = None
            if model is not None:
                try:
                    os.utime(path)  # recently used: evicted last
                except OSError:
                    pass
                return model
    try:  # damaged, truncated or another format: never used, compiled again
        path.unlink()
    except OSError:
        pass
    return None


def _save(model: mujoco.MjModel, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".mjb", dir=path.parent)
    os.close(fd)
    try:
        mujoco.mj_saveModel(model, tmp, None)
        body = Path(tmp).read_bytes()
        with open(tmp, "wb") as f:
            f.write(_HEADER.pack(_MAGIC, zlib.crc32(body), len(body)))
            f.write(body)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _evict(folder: Path, keep: Path) -> None:
    """Remove the least recently used files until the folder fits its size limit."""
    try:
        limit = float(os.environ.get("SEIL_MODEL_CACHE_GB", DEFAULT_GB)) * 2**30
    except ValueError:
        limit = DEFAULT_GB * 2**30
    files = []
    for p in folder.glob("*.mjb"):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in files)
    for _, size, p in sorted(files):
        if total <= limit:
            break
        if p == keep:
            continue
        try:
            p.unlink()
            total -= size
        except OSError:
            pass
