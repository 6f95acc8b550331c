"""A store as a LeRobotDataset v3.0 folder, and such a folder back into a store.

The v3.0 layout (LeRobot 0.4's `LeRobotDataset(repo_id, root=...)` opens it offline)::

    out/
      meta/info.json                   codebase_version "v3.0", fps 20 (LIBERO's control rate), features
      meta/stats.json                  per feature: min, max, mean, std, count, q01 q10 q50 q90 q99
      meta/tasks.parquet               one row per task: the instruction (pandas index) -> task_index
      meta/episodes/chunk-000/file-000.parquet   one row per episode: length, where its rows and video
                                       frames are, its stats, and its SEIL provenance as seil/<field>
      data/chunk-XXX/file-YYY.parquet  one row per step
      videos/<camera>/chunk-XXX/file-YYY.mp4     H.264 (yuv420p), episodes one after another

Features follow LeRobot's own LIBERO conventions: `observation.images.image` (agentview camera),
`observation.images.image2` (wrist camera), an 8-D `observation.state` (end-effector position and
axis-angle, ee_states, then the two gripper joints, gripper_states), a 7-D `action`, the
instruction as the task. The store's other keys keep their values: joint_states as
`observation.states.joint_state`, object_states as `observation.environment_state` (LeRobot's name
for the environment's state), any other key as `observation.states.<key>` (images:
`observation.images.<key>`). `import_lerobot` maps every one back.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from seil_core.store import Episode, EpisodeMeta, StoreError, TrajectoryStore, atomic_output

from .common import PROVENANCE, ExportResult, meta_from_row, open_source, provenance_row

CODEBASE_VERSION = "v3.0"
FPS = 20  # LIBERO's control frequency (robosuite control_freq 20 Hz), as LeRobot's LIBERO datasets
CHUNKS_SIZE = 1000  # files per chunk folder, LeRobot's default
FRAMES_PER_FILE = 100_000  # a new data/video file after this many frames (at an episode boundary)
VIDEO_CODEC = ("libx264", "h264", "yuv420p")  # encoder, codec name in info.json, pixel format
VIDEO_CRF = 18  # x264 quality: visually lossless (mean error about 2 levels in the tests)
VIDEO_GOP = 2  # a key frame every 2 frames, as LeRobot's encoder: random access costs one extra frame
PATH = "chunk-{chunk:03d}/file-{file:03d}"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
SEIL_PREFIX = "seil/"  # the episodes table's provenance columns

STATE = "observation.state"
STATE_PARTS = (("ee_states", 6), ("gripper_states", 2))
STATE_NAMES = ["x", "y", "z", "axis_angle_x", "axis_angle_y", "axis_angle_z", "gripper_left", "gripper_right"]
RENAMES = {
    "agentview_rgb": "observation.images.image",
    "eye_in_hand_rgb": "observation.images.image2",
    "joint_states": "observation.states.joint_state",
    "object_states": "observation.environment_state",
    "action": "action",
}
FRAME_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def _is_image(shape: tuple, dtype: np.dtype) -> bool:
    return dtype == np.uint8 and len(shape) == 3 and shape[2] == 3


def feature_name(key: str, shape: tuple, dtype: np.dtype) -> str:
    if key in RENAMES:
        return RENAMES[key]
    return f"observation.images.{key}" if _is_image(shape, dtype) else f"observation.states.{key}"


def _layout(keys: dict[str, tuple[tuple, np.dtype]]) -> tuple[dict[str, dict], dict[str, list[str]], list[str]]:
    """LeRobot features for a store's keys: (features, feature -> the store keys it is made of, notes)."""
    features: dict[str, dict] = {}
    parts: dict[str, list[str]] = {}
    notes: list[str] = []
    used: set[str] = set()
    if all(k in keys and keys[k][0] == (n,) for k, n in STATE_PARTS):
        features[STATE] = {"dtype": "float32", "shape": [8], "names": {"motors": STATE_NAMES}}
        parts[STATE] = [k for k, _ in STATE_PARTS]
        used.update(parts[STATE])
    else:
        notes.append(
            "no 8-D observation.state: the store lacks ee_states (6) + gripper_states (2); its keys are "
            "exported one feature each"
        )
    for key, (shape, dtype) in sorted(keys.items()):
        if key in used:
            continue
        name = feature_name(key, shape, dtype)
        if _is_image(shape, dtype):
            h, w, c = shape
            features[name] = {
                "dtype": "video",
                "shape": [h, w, c],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": VIDEO_CODEC[1],
                    "video.pix_fmt": VIDEO_CODEC[2],
                    "video.is_depth_map": False,
                    "video.fps": FPS,
                    "video.channels": c,
                    "has_audio": False,
                },
            }
        else:
            size = int(np.prod(shape, dtype=np.int64)) if shape else 1
            if len(shape) != 1:
                notes.append(f"{key}: per-step shape {shape} is flattened to ({size},) in {name}")
            features[name] = {"dtype": np.dtype(dtype).name, "shape": [size], "names": None}
        parts[name] = [key]
    features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for c in FRAME_COLUMNS[1:]:
        features[c] = {"dtype": "int64", "shape": [1], "names": None}
    return features, parts, notes


def _stats(x: np.ndarray, image: bool) -> dict[str, np.ndarray]:
    """LeRobot's per-feature statistics of one episode: over steps, per channel (in [0, 1]) for images."""
    if image:
        step = max(1, len(x) // 100)  # about 100 frames, every pixel: the statistics of a camera
        v = x[::step].reshape(-1, x.shape[-1]).astype(np.float64) / 255.0
    else:
        v = x.reshape(len(x), -1).astype(np.float64)
    out = {
        "min": v.min(0),
        "max": v.max(0),
        "mean": v.mean(0),
        "std": v.std(0),
        "count": np.array([len(x)]),
    }
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(v, q, axis=0)
    if image:
        out = {k: (s if k == "count" else s.reshape(-1, 1, 1)) for k, s in out.items()}
    return out


def _aggregate(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The dataset's statistics from its episodes': exact min, max, mean, std and count; quantiles
    as the frame-weighted mean of the episodes' (what LeRobot's own aggregation does)."""
    n = np.array([float(s["count"][0]) for s in per_episode])
    w = (n / n.sum()).reshape(-1, *([1] * per_episode[0]["mean"].ndim))
    means = np.stack([s["mean"] for s in per_episode])
    mean = (w * means).sum(0)
    var = (w * (np.stack([s["std"] for s in per_episode]) ** 2 + (means - mean) ** 2)).sum(0)
    out = {
        "min": np.min([s["min"] for s in per_episode], axis=0),
        "max": np.max([s["max"] for s in per_episode], axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(n.sum())]),
    }
    for k in per_episode[0]:
        if k.startswith("q"):
            out[k] = (w * np.stack([s[k] for s in per_episode])).sum(0)
    return out


def _column(x: np.ndarray, dtype: str):
    import pyarrow as pa

    flat = x.reshape(len(x), -1).astype(dtype)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])


def _hf_metadata(features: dict[str, dict]) -> bytes:
    """The `huggingface` schema metadata `datasets` writes, so tools reading the parquet alone see the features."""
    out = {}
    for name, f in features.items():
        if f["dtype"] == "video":
            continue
        value = {"dtype": f["dtype"], "_type": "Value"}
        out[name] = value if name in FRAME_COLUMNS else {"feature": value, "length": f["shape"][0], "_type": "List"}
    return json.dumps({"info": {"features": out}}).encode()


def _pandas_index_table(tasks: list[str]):
    """meta/tasks.parquet as pandas writes a DataFrame indexed by task (LeRobot reads it with pandas)."""
    import pyarrow as pa

    meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [
            {"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": None}
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    table = pa.table(
        {"task_index": pa.array(range(len(tasks)), pa.int64()), "__index_level_0__": pa.array(tasks, pa.string())}
    )
    return table.replace_schema_metadata({b"pandas": json.dumps(meta).encode()})


class _VideoFile:
    """One camera's MP4 of the current file: frames appended episode after episode."""

    def __init__(self, path: Path, shape: tuple[int, int, int]):
        import imageio_ffmpeg

        path.parent.mkdir(parents=True, exist_ok=True)
        h, w, _ = shape
        encoder, _, pix_fmt = VIDEO_CODEC
        self.frames = 0
        self._writer = imageio_ffmpeg.write_frames(
            str(path),
            (w, h),
            fps=FPS,
            codec=encoder,
            pix_fmt_in="rgb24",
            pix_fmt_out=pix_fmt,
            quality=None,
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-crf", str(VIDEO_CRF), "-g", str(VIDEO_GOP)],
        )
        self._writer.send(None)

    def add(self, frames: np.ndarray) -> None:
        for f in frames:
            self._writer.send(np.ascontiguousarray(f))
        self.frames += len(frames)

    def close(self) -> None:
        self._writer.close()


def export_lerobot(store_path: str | Path, out: str | Path, *, robot_type: str = "panda") -> ExportResult:
    """Write the finished store at `store_path` as a LeRobotDataset v3.0 folder at `out` (replaced if it exists)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    store = open_source(store_path)
    features, parts, notes = _layout(store.keys)
    cameras = [n for n, f in features.items() if f["dtype"] == "video"]
    metas = store.metas()
    by_task = sorted({(m.task_index, m.instruction) for m in metas})
    tasks = list(dict.fromkeys(instruction for _, instruction in by_task))
    task_of = {instruction: i for i, instruction in enumerate(tasks)}
    if len(tasks) < len(by_task):
        notes.append("tasks with the same instruction share one LeRobot task; seil/task_index tells them apart")
    hf_meta = _hf_metadata(features)

    with atomic_output(out) as tmp:
        root = Path(tmp)
        episodes: list[dict[str, Any]] = []
        ep_stats: dict[str, list[dict]] = {name: [] for name in features}
        chunk = file = 0
        tables: list = []
        videos: dict[str, _VideoFile] = {}
        file_frames = 0

        def flush() -> None:
            path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            table = pa.concat_tables(tables)
            pq.write_table(table.replace_schema_metadata({b"huggingface": hf_meta}), path)
            for v in videos.values():
                v.close()

        for i, ep in enumerate(store.iter_episodes()):
            if file_frames >= FRAMES_PER_FILE:
                flush()
                tables, videos, file_frames = [], {}, 0
                file += 1
                if file == CHUNKS_SIZE:
                    chunk, file = chunk + 1, 0
            T, start = len(ep), int(store.episode_ends[i] - len(ep))
            columns: dict[str, Any] = {}
            row: dict[str, Any] = {
                "episode_index": i,
                "tasks": [ep.meta.instruction],
                "length": T,
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": start,
                "dataset_to_index": start + T,
            }
            frame_cols = {
                "timestamp": np.arange(T, dtype=np.float32) / FPS,
                "frame_index": np.arange(T, dtype=np.int64),
                "episode_index": np.full(T, i, np.int64),
                "index": np.arange(start, start + T, dtype=np.int64),
                "task_index": np.full(T, task_of[ep.meta.instruction], np.int64),
            }
            for name, f in features.items():
                if name in frame_cols:
                    x = frame_cols[name]
                    columns[name] = pa.array(x)
                    ep_stats[name].append(_stats(x, False))
                    continue
                x = np.concatenate([ep.data[k].reshape(T, -1) for k in parts[name]], axis=1)
                if f["dtype"] == "video":
                    x = ep.data[parts[name][0]]
                    if name not in videos:
                        path = root / VIDEO_PATH.format(video_key=name, chunk_index=chunk, file_index=file)
                        videos[name] = _VideoFile(path, x.shape[1:])
                    v = videos[name]
                    row[f"videos/{name}/chunk_index"] = chunk
                    row[f"videos/{name}/file_index"] = file
                    row[f"videos/{name}/from_timestamp"] = v.frames / FPS
                    row[f"videos/{name}/to_timestamp"] = (v.frames + T) / FPS
                    v.add(x)
                    ep_stats[name].append(_stats(x, True))
                else:
                    columns[name] = _column(x, f["dtype"])
                    ep_stats[name].append(_stats(x, False))
            for name in features:
                for k, s in ep_stats[name][-1].items():
                    row[f"stats/{name}/{k}"] = s.tolist()
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            for k, v in provenance_row(ep.meta).items():
                row[SEIL_PREFIX + k] = v
            episodes.append(row)
            order = [n for n in features if n not in cameras]
            tables.append(pa.table({n: columns[n] for n in order}))
            file_frames += T
        flush()

        ep_path = root / "meta/episodes" / f"{PATH.format(chunk=0, file=0)}.parquet"
        ep_path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(episodes), ep_path)
        pq.write_table(_pandas_index_table(tasks), root / "meta/tasks.parquet")
        stats = {name: {k: v.tolist() for k, v in _aggregate(s).items()} for name, s in ep_stats.items()}
        (root / "meta/stats.json").write_text(json.dumps(stats, indent=2))
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": robot_type,
            "total_episodes": len(store),
            "total_frames": store.n_steps,
            "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": FPS,
            "splits": {"train": f"0:{len(store)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if cameras else None,
            "features": features,
        }
        (root / "meta/info.json").write_text(json.dumps(info, indent=4))

    if cameras:
        notes.append(
            f"images are H.264 video (crf {VIDEO_CRF}, yuv420p, as LeRobot's own videos are lossy): a decoded "
            "frame is within about 2 levels of the store's on average, single pixels at sharp colour edges "
            "further (chroma subsampling); images are right way up, as the store holds them"
        )
    if store.first_frame_shape is not None:
        notes.append("first frames (the selector's input) are not written; a camera's frame 0 stands in on import")
    notes.append(
        "per-episode provenance is in meta/episodes as seil/<field> columns (eaug_offsets, provenance, extra "
        "as JSON); LeRobot's loaders ignore them"
    )
    return ExportResult(str(out), len(store), store.n_steps, notes)


# ------------------------------------------------------------------------------------ import
_KEY_BAD = re.compile(r"[^A-Za-z0-9_.-]")
INVERSE = {v: k for k, v in RENAMES.items()}


def _store_key(name: str) -> str:
    if name in INVERSE:
        return INVERSE[name]
    for prefix in ("observation.images.", "observation.states.", "observation."):
        if name.startswith(prefix):
            name = name[len(prefix) :]
            break
    return _KEY_BAD.sub("_", name)


class LeRobotImportError(StoreError):
    """A folder that is not a LeRobotDataset v3.0 this importer reads; the message names the file."""


def _read_tasks(root: Path) -> list[str]:
    import pyarrow.parquet as pq

    t = pq.read_table(root / "meta/tasks.parquet").to_pydict()
    names = t.get("task") or t.get("__index_level_0__")
    if names is None:
        raise LeRobotImportError(f"{root}/meta/tasks.parquet: no task strings (columns {sorted(t)})")
    order = sorted(zip(t["task_index"], names))
    return [name for _, name in order]


def _read_table(paths: list[Path]) -> dict[str, list]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not paths:
        raise LeRobotImportError("no parquet files found")
    return pa.concat_tables([pq.read_table(p) for p in paths], promote_options="default").to_pydict()


def _decode(path: Path) -> np.ndarray:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    meta = gen.__next__()
    w, h = meta["size"]
    frames = [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen]
    return np.stack(frames) if frames else np.zeros((0, h, w, 3), np.uint8)


def _match_task(instruction: str) -> tuple[int, str, str] | None:
    """(index, name, suite) of the LIBERO task with this instruction, if one has it."""
    from envs.suites import SUITES, list_tasks

    want = " ".join(instruction.lower().replace("_", " ").split())
    for suite in SUITES:
        for spec in list_tasks(suite):
            if " ".join(spec.instruction.lower().split()) == want:
                return spec.index, spec.name, suite
    return None


def import_lerobot(src: str | Path, out: str | Path, *, batch_steps: int = 20_000) -> ExportResult:
    """Read a LeRobotDataset v3.0 folder into a new finished store at `out` (replaced if it exists).

    Features map back to store keys (`RENAMES`; observation.state, 8-D, into ee_states and
    gripper_states). Episodes exported by SEIL get their metadata back from the seil/ columns;
    others are expert demos of the task whose LIBERO instruction is the episode's task (or, when no
    LIBERO task has it, of the LeRobot task index)."""
    root = Path(src)
    info_path = root / "meta/info.json"
    if not info_path.is_file():
        raise LeRobotImportError(f"{src}: no meta/info.json (not a LeRobot dataset folder)")
    info = json.loads(info_path.read_text())
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise LeRobotImportError(
            f"{info_path}: codebase_version is {version!r}; this importer reads {CODEBASE_VERSION!r} "
            "(convert older datasets with LeRobot's v2.1 -> v3.0 converter first)"
        )
    fps = info.get("fps", FPS)
    features = info["features"]
    tasks = _read_tasks(root)
    eps = _read_table(sorted((root / "meta/episodes").glob("*/*.parquet")))
    order = np.argsort(eps["episode_index"])
    data = _read_table(sorted((root / "data").glob("*/*.parquet")))
    by_index = np.argsort(data["index"])
    index = np.asarray(data["index"])[by_index]
    notes: list[str] = []
    if fps != FPS:
        notes.append(f"the dataset's fps is {fps}; LIBERO's control rate is {FPS}: steps are kept as recorded")
    keys: dict[str, list[str]] = {}
    for name, f in features.items():
        if name in FRAME_COLUMNS:
            continue
        if name == STATE and f["shape"] == [8]:
            keys[name] = [k for k, _ in STATE_PARTS]
        else:
            keys[name] = [_store_key(name)]
    columns = {
        name: np.asarray(data[name], dtype=features[name]["dtype"])[by_index]
        for name in keys
        if features[name]["dtype"] not in ("video", "image")
    }
    task_index = np.asarray(data["task_index"])[by_index]
    videos: dict[Path, np.ndarray] = {}
    cameras = [n for n in keys if features[n]["dtype"] == "video"]
    if any(features[n]["dtype"] == "image" for n in keys):
        raise LeRobotImportError(f"{info_path}: image features stored in parquet are not read; export them as video")

    def episode(j: int) -> Episode:
        row = {k: v[j] for k, v in eps.items()}
        lo, hi = np.searchsorted(index, [row["dataset_from_index"], row["dataset_to_index"]])
        T = int(hi - lo)
        ep_data: dict[str, np.ndarray] = {}
        for name, ks in keys.items():
            f = features[name]
            if f["dtype"] == "video":
                path = root / info["video_path"].format(
                    video_key=name,
                    chunk_index=row[f"videos/{name}/chunk_index"],
                    file_index=row[f"videos/{name}/file_index"],
                )
                if path not in videos:
                    videos.clear()  # one file at a time: episodes come in file order
                    videos[path] = _decode(path)
                first = int(round(row[f"videos/{name}/from_timestamp"] * fps))
                x = videos[path][first : first + T]
                if len(x) != T:
                    raise LeRobotImportError(
                        f"{path}: episode {row['episode_index']} needs {T} frames from {first}, has {len(x)}"
                    )
                ep_data[ks[0]] = x
                continue
            x = columns[name][lo:hi].reshape(T, -1)
            if len(ks) == 2:
                ep_data[ks[0]], ep_data[ks[1]] = x[:, :6], x[:, 6:]
            else:
                ep_data[ks[0]] = x
        seil = {k[len(SEIL_PREFIX) :]: v for k, v in row.items() if k.startswith(SEIL_PREFIX)}
        if set(PROVENANCE) - {"model"} <= set(seil):
            meta = meta_from_row(seil, T)
        else:
            task = tasks[int(task_index[lo])]
            found = _match_task(task)
            index_, name_, suite = found or (tasks.index(task), task, "")
            meta = EpisodeMeta(
                task_index=index_,
                task_name=name_,
                instruction=task,
                source="expert",
                success=True,
                extra={"origin": "lerobot", "dataset": str(src), "episode": int(row["episode_index"]), "suite": suite},
            )
        frame = ep_data["agentview_rgb"][0] if "agentview_rgb" in ep_data else None
        return Episode(data=ep_data, meta=meta, first_frame=frame)

    total = 0
    with atomic_output(out) as tmp:
        dst = TrajectoryStore.create(tmp, overwrite=True)
        batch: list[Episode] = []
        size = 0
        for j in order.tolist():
            ep = episode(j)
            batch.append(ep)
            size += len(ep)
            total += len(ep)
            if size >= batch_steps:
                dst.append_many(batch)
                batch, size = [], 0
        if batch:
            dst.append_many(batch)
        dst.finalize()
    if "seil/source" not in eps:
        notes.append("no SEIL provenance columns: every episode is recorded as a successful expert demo")
    missing = {"joint_states", "object_states"} - {k for ks in keys.values() for k in ks}
    if missing:
        notes.append(
            f"the dataset has no {sorted(missing)}: a state-mode policy needs them; train with the keys it has"
        )
    if cameras:
        notes.append("first frames are the agentview camera's frame 0 at its own size")
    return ExportResult(str(out), len(order), total, notes)
