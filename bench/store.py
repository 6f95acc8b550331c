"""Trajectory store throughput: write and read MB/s, against copying the same bytes on the same disk.

    .venv/bin/python bench/store.py [--episodes 100] [--steps 200] [--dir DIR] [--out result.json]

Episodes: two 128x128x3 uint8 cameras (rendered-looking: smooth shading, a few flat-coloured moving
shapes, sparse +-1 noise) plus joint_states 7, gripper_states 2, ee_states 6 and action 7 float32.
MB/s counts uncompressed bytes (1 MB = 1e6 bytes). The baseline writes one file of the same size with
fsync and reads it back, in the same run and folder; ratios are store / baseline. Reads come from
the page cache in both cases (nothing is dropped between write and read).

Integrity: `read` is what every reader does (each chunk checked against the checksum manifest as it
is read); `read, unchecked` is the same read through zarr alone; `verify` is `seil inspect
--verify` (every file hashed against the manifest). Each is reported as a ratio to `read`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import _setup  # noqa: F401  (first: the repository before bench/ on sys.path)
import numpy as np
import zarr

from seil_core.store import Episode, EpisodeMeta, TrajectoryStore

CAMERAS = ("agentview_rgb", "eye_in_hand_rgb")
LOW_DIM = {"joint_states": 7, "gripper_states": 2, "ee_states": 6, "action": 7}


def rendered_frames(T: int, seed: int, size: int = 128) -> np.ndarray:
    """Frames that compress like simple renders, not like noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    shade = np.stack([90 + 40 * yy, 80 + 30 * xx, 70 + 20 * (xx + yy)], -1)  # table and wall lighting
    centres, radii = rng.uniform(0.25, 0.75, (3, 2)), rng.uniform(0.06, 0.14, 3)
    colours = rng.uniform(30, 230, (3, 3))
    out = np.empty((T, size, size, 3), np.uint8)
    for t in range(T):
        img = shade.copy()
        for k in range(3):
            cx, cy = centres[k] + 0.15 * np.sin(t / 25 + 2 * k)
            img[(xx - cx) ** 2 + (yy - cy) ** 2 < radii[k] ** 2] = colours[k]
        noise = rng.random(img.shape[:2]) < 0.05
        img[noise] += rng.choice([-1.0, 1.0], size=(int(noise.sum()), 1))
        out[t] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def make_episode(i: int, T: int) -> Episode:
    rng = np.random.default_rng(1000 + i)
    t = np.arange(T, dtype=np.float32)[:, None]
    data = {
        k: (np.sin(t / 30 + rng.uniform(0, 6, d)) + rng.normal(0, 0.01, (T, d))).astype(np.float32)
        for k, d in LOW_DIM.items()
    }
    for j, cam in enumerate(CAMERAS):
        data[cam] = rendered_frames(T, seed=2 * i + j)
    meta = EpisodeMeta(
        task_index=i % 10,
        task_name=f"task-{i % 10}",
        instruction="pick up the bowl",
        source="base",
        success=True,
        seed=i,
    )
    return Episode(data=data, meta=meta, first_frame=data["agentview_rgb"][0])


def fsync_tree(root: Path) -> None:
    for dirpath, _, files in os.walk(root):
        for name in files:
            fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
            os.fsync(fd)
            os.close(fd)


def copy_baseline(path: Path, n_bytes: int, block: bytes) -> tuple[float, float]:
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        for off in range(0, n_bytes, len(block)):
            f.write(block[: min(len(block), n_bytes - off)])
        f.flush()
        os.fsync(f.fileno())
    t_write = time.perf_counter() - t0
    t0 = time.perf_counter()
    buf = bytearray(len(block))
    with open(path, "rb") as f:
        while f.readinto(buf):
            pass
    return t_write, time.perf_counter() - t0


def run(episodes: int, steps: int, folder: Path) -> dict:
    distinct = [make_episode(i, steps) for i in range(min(episodes, 8))]  # reused: generation is not timed
    ep_bytes = sum(x.nbytes for x in distinct[0].data.values()) + distinct[0].first_frame.nbytes
    total = ep_bytes * episodes
    path = folder / "bench.zarr"
    t0 = time.perf_counter()
    store = TrajectoryStore.create(path, overwrite=True)
    for i in range(episodes):
        store.append(distinct[i % len(distinct)])
    t_write = time.perf_counter() - t0
    fsync_tree(path)
    t_write_sync = time.perf_counter() - t0
    t0 = time.perf_counter()
    store.finalize()
    t_fingerprint = time.perf_counter() - t0
    on_disk = store.summary()["bytes_on_disk"]
    image_disk = sum(f.stat().st_size for cam in CAMERAS for f in (path / "data" / cam).rglob("*") if f.is_file())
    image_bytes = sum(distinct[0].data[c].nbytes for c in CAMERAS) * episodes

    t0 = time.perf_counter()
    n_read = sum(
        sum(x.nbytes for x in ep.data.values()) + ep.first_frame.nbytes
        for ep in TrajectoryStore.open(path).iter_episodes()
    )
    t_read = time.perf_counter() - t0
    assert n_read == total
    t0 = time.perf_counter()  # the same read with no checksum checks (zarr alone, as before the manifest)
    raw = TrajectoryStore(path, zarr.open_group(str(path), mode="r"), "r", None)
    n_raw = sum(sum(x.nbytes for x in ep.data.values()) + ep.first_frame.nbytes for ep in raw.iter_episodes())
    t_read_raw = time.perf_counter() - t0
    assert n_raw == total
    t0 = time.perf_counter()
    assert TrajectoryStore.open(path).damage() == []
    t_verify = time.perf_counter() - t0

    block = os.urandom(8 << 20)
    c_write, c_read = copy_baseline(folder / "baseline.bin", total, block)
    os.unlink(folder / "baseline.bin")
    mb = total / 1e6
    return {
        "episodes": episodes,
        "steps": steps,
        "uncompressed_MB": mb,
        "on_disk_MB": on_disk / 1e6,
        "compression_ratio": total / on_disk,
        "image_compression_ratio": image_bytes / image_disk,
        "store_write_MBps": mb / t_write,
        "store_write_fsync_MBps": mb / t_write_sync,
        "store_read_MBps": mb / t_read,
        "copy_write_fsync_MBps": mb / c_write,
        "copy_read_MBps": mb / c_read,
        "write_ratio": c_write / t_write,
        "write_fsync_ratio": c_write / t_write_sync,
        "read_ratio": c_read / t_read,
        "fingerprint_s": t_fingerprint,
        "fingerprint_MBps_on_disk": on_disk / 1e6 / t_fingerprint,
        "read_s": t_read,
        "read_unchecked_s": t_read_raw,
        "verify_s": t_verify,
        "checked_read_overhead": t_read / t_read_raw - 1,
        "verify_over_read": t_verify / t_read,
        "chunk_steps": {k: v["chunk_steps"] for k, v in store.summary()["keys"].items()},
    }


def table(r: dict) -> str:
    rows = [
        ("write (append, no fsync)", r["store_write_MBps"], r["copy_write_fsync_MBps"], r["write_ratio"]),
        ("write + fsync", r["store_write_fsync_MBps"], r["copy_write_fsync_MBps"], r["write_fsync_ratio"]),
        ("read (iter_episodes)", r["store_read_MBps"], r["copy_read_MBps"], r["read_ratio"]),
    ]
    lines = [
        f"{r['episodes']} episodes x {r['steps']} steps, {r['uncompressed_MB']:.0f} MB uncompressed, "
        f"{r['on_disk_MB']:.0f} MB on disk (compression {r['compression_ratio']:.2f}x, images "
        f"{r['image_compression_ratio']:.2f}x); fingerprint {r['fingerprint_s']:.2f} s",
        "",
        "| operation | store MB/s | file copy MB/s | store / copy |",
        "|---|---:|---:|---:|",
    ]
    lines += [f"| {name} | {s:.0f} | {c:.0f} | {ratio:.2f} |" for name, s, c, ratio in rows]
    lines += [
        "",
        "| integrity | seconds | / read |",
        "|---|---:|---:|",
        f"| read (every chunk checked as read) | {r['read_s']:.2f} | 1.00 |",
        f"| read, unchecked (zarr alone) | {r['read_unchecked_s']:.2f} | {r['read_unchecked_s'] / r['read_s']:.2f} |",
        f"| verify (seil inspect --verify) | {r['verify_s']:.2f} | {r['verify_over_read']:.2f} |",
        f"| finalize (manifest + fingerprint) | {r['fingerprint_s']:.2f} | {r['fingerprint_s'] / r['read_s']:.2f} |",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--dir", type=Path, default=None, help="folder on the disk to measure (default: a temp dir)")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="seil-bench-", dir=args.dir))
    try:
        result = run(args.episodes, args.steps, folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(table(result))
    if args.out:
        args.out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
