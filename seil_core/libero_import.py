"""Import official LIBERO HDF5 demonstrations into a trajectory store.

LIBERO's dataset layout (one file per task, 50 human demos each)::

    data/                      attrs: problem_info (JSON with language_instruction), bddl_file_name,
                                      env_args, macros_image_convention ("opengl" = upside down)
      demo_<i>/
        obs/agentview_rgb      (T, 128, 128, 3) uint8
        obs/eye_in_hand_rgb    (T, 128, 128, 3) uint8
        obs/joint_states       (T, 7)
        obs/gripper_states     (T, 2)
        obs/ee_states          (T, 6)
        actions                (T, 7)
        states                 (T, S) flattened MuJoCo states
        rewards, dones         (T,)

The task is identified from the language instruction (or, failing that, the BDDL file name and the
file name), against the four suites of `envs.suites`. In `rgb` mode the recorded observations are
copied (images turned right way up); in `state` mode the recorded simulator states are replayed in
the task's env to compute the same state observations our rollouts produce.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from envs.suites import SUITES, TaskSpec, list_tasks
from seil_core.errors import SeilError

PROPRIO_KEYS = ("joint_states", "gripper_states", "ee_states")
CAMERA_KEYS = ("agentview_rgb", "eye_in_hand_rgb")


class LiberoImportError(SeilError, ValueError):
    """A LIBERO file that cannot be imported; the message names the file (and demo)."""


def spread_indices(n_available: int, shots: int) -> list[int]:
    """`shots` indices spread evenly over `n_available` demos (first and last included)."""
    if shots < 1:
        raise ValueError(f"shots must be >= 1, got {shots}")
    if shots >= n_available:
        return list(range(n_available))
    return sorted({int(round(x)) for x in np.linspace(0, n_available - 1, shots)})


def _normalise(text: str) -> str:
    return " ".join(text.lower().replace("_", " ").split())


def identify_task(path: Path, data_attrs: dict, suites: Sequence[str] = SUITES) -> TaskSpec:
    """The suite task a LIBERO demo file belongs to, from its instruction, BDDL or file name."""
    candidates: list[str] = []
    info = data_attrs.get("problem_info")
    if info:
        try:
            candidates.append(json.loads(info).get("language_instruction", ""))
        except (TypeError, json.JSONDecodeError):
            pass
    bddl = data_attrs.get("bddl_file_name")
    if bddl:
        candidates.append(Path(str(bddl)).stem)
    candidates.append(path.stem.removesuffix("_demo"))
    wanted = [_normalise(c) for c in candidates if c]
    for suite in suites:
        for spec in list_tasks(suite):
            names = {_normalise(spec.instruction), _normalise(spec.name), _normalise(Path(spec.bddl_file).stem)}
            if any(w in names for w in wanted):
                return spec
    raise LiberoImportError(
        f"{path}: no task of suites {list(suites)} matches its instruction / BDDL / file name {candidates!r}"
    )


def _demo_keys(data) -> list[str]:
    keys = [k for k in data.keys() if k.startswith("demo_")]
    return sorted(keys, key=lambda k: int(k.split("_")[1]) if k.split("_")[1].isdigit() else k)


def _read_rgb_episode(demo, path: Path, key: str, flip: bool) -> dict[str, np.ndarray]:
    missing = [k for k in (*PROPRIO_KEYS, *CAMERA_KEYS) if k not in demo["obs"]]
    if missing or "actions" not in demo:
        raise LiberoImportError(f"{path}:{key}: missing {missing or ['actions']} (LIBERO layout expected)")
    out = {k: np.asarray(demo["obs"][k], dtype=np.float32) for k in PROPRIO_KEYS}
    for k in CAMERA_KEYS:
        img = np.asarray(demo["obs"][k], dtype=np.uint8)
        out[k] = np.ascontiguousarray(img[:, ::-1]) if flip else img
    out["action"] = np.asarray(demo["actions"], dtype=np.float32)
    return out


def _replay_state_episode(env, demo, path: Path, key: str) -> dict[str, np.ndarray]:
    """State observations from replaying the recorded simulator states (no rendering)."""
    states = np.asarray(demo["states"])
    steps = [env.reset_to(s) for s in states]
    out = {k: np.stack([o[k] for o in steps]).astype(np.float32) for k in steps[0]}
    out["action"] = np.asarray(demo["actions"], dtype=np.float32)
    if len(out["action"]) != len(states):
        raise LiberoImportError(f"{path}:{key}: {len(states)} states but {len(out['action'])} actions")
    return out


def import_libero(
    files: Sequence[str | Path],
    out: str | Path,
    *,
    shots: int,
    obs: str = "rgb",
    first_frame_size: int = 128,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
):
    """Convert LIBERO HDF5 demo files into one store, `shots` demos per task spread over each file.

    All files must belong to one suite (the store's task indices are that suite's). Returns the
    finished `TrajectoryStore`.
    """
    import cv2
    import h5py

    from seil_core.store import Episode, EpisodeMeta, TrajectoryStore, atomic_output

    if obs not in ("rgb", "state"):
        raise ValueError(f"obs must be 'rgb' or 'state', got {obs!r}")
    if not files:
        raise ValueError("no LIBERO HDF5 files given")
    paths = [Path(f) for f in files]
    for p in paths:
        if not p.is_file():
            raise LiberoImportError(f"{p}: no such file")
    out = Path(out)
    if out.exists() and not overwrite:
        raise LiberoImportError(f"{out}: already exists (pass overwrite=True / --overwrite to replace it)")

    plan = []
    for p in paths:
        try:
            f = h5py.File(p, "r")
        except OSError as e:
            raise LiberoImportError(f"{p}: not an HDF5 file ({e})") from e
        with f:
            if "data" not in f:
                raise LiberoImportError(f"{p}: no 'data' group (LIBERO layout expected)")
            spec = identify_task(p, dict(f["data"].attrs))
            keys = _demo_keys(f["data"])
            if not keys:
                raise LiberoImportError(f"{p}: 'data' holds no demo_<i> groups")
        plan.append((p, spec, keys))
    suites = {spec.suite for _, spec, _ in plan}
    if len(suites) > 1:
        raise LiberoImportError(f"files span several suites {sorted(suites)}; import one suite per store")

    env_cache: dict[int, object] = {}
    with atomic_output(out) as tmp:
        store = TrajectoryStore.create(tmp, overwrite=True)
        for p, spec, keys in plan:
            with h5py.File(p, "r") as f:
                data = f["data"]
                flip = str(data.attrs.get("macros_image_convention", "opengl")) == "opengl"
                for di in spread_indices(len(keys), shots):
                    key = keys[di]
                    demo = data[key]
                    if obs == "rgb":
                        ep_data = _read_rgb_episode(demo, p, key, flip)
                        frame0 = ep_data["agentview_rgb"][0]
                    else:
                        if spec.index not in env_cache:
                            from envs.libero_env import make

                            env_cache[spec.index] = make(spec.suite, spec.index, obs="state")
                        env = env_cache[spec.index]
                        ep_data = _replay_state_episode(env, demo, p, key)
                        env.reset_to(np.asarray(demo["states"][0]))
                        frame0 = env.first_frame(first_frame_size)
                    if frame0.shape[0] != first_frame_size:
                        frame0 = cv2.resize(frame0, (first_frame_size, first_frame_size), interpolation=cv2.INTER_AREA)
                    meta = EpisodeMeta(
                        task_index=spec.index,
                        task_name=spec.name,
                        instruction=spec.instruction,
                        source="expert",
                        success=True,
                        extra={"suite": spec.suite, "origin": "libero-hdf5", "file": p.name, "demo": key},
                    )
                    store.append(Episode(data=ep_data, meta=meta, first_frame=frame0))
                    if progress:
                        progress(f"{spec.name}: {key}")
        store.finalize()
    for env in env_cache.values():
        env.close()
    return TrajectoryStore.open(out)
