"""Small synthetic pools for the policy and training tests (actions are a function of the state)."""

from __future__ import annotations

import numpy as np

from seil_core.store import Episode, EpisodeMeta, TrajectoryStore

INSTRUCTIONS = [
    "pick up the soup and place it in the basket",
    "pick up the milk and place it in the basket",
    "pick up the butter and place it in the basket",
]


def synthetic_episode(
    i: int, task: int, *, obs: str = "state", T: int = 30, img: int = 32, success: bool = True, object_dim: int = 16
) -> Episode:
    rng = np.random.default_rng(1000 * task + i)
    t = np.linspace(0, 1, T, dtype=np.float32)[:, None]
    joints = (rng.normal(size=(1, 7)) + t * (task + 1)).astype(np.float32)
    data = {
        "joint_states": joints,
        "gripper_states": np.concatenate([0.04 - 0.03 * t, -0.04 + 0.03 * t], 1).astype(np.float32),
        "ee_states": np.tile(rng.normal(size=(1, 6)), (T, 1)).astype(np.float32) + t,
    }
    if obs == "state":
        data["object_states"] = np.tile(rng.normal(size=(1, object_dim)), (T, 1)).astype(np.float32)
    else:
        frame = np.zeros((T, img, img, 3), np.uint8)
        frame[:, :, :, task % 3] = (255 * t[:, :, None]).astype(np.uint8)
        data["agentview_rgb"] = frame
        data["eye_in_hand_rgb"] = frame[:, ::-1].copy()
    action = np.tanh(0.5 * np.sin(joints[:, :7] + task)).astype(np.float32)
    action[:, 6] = np.where(t[:, 0] > 0.5, 1.0, -1.0)
    data["action"] = action
    meta = EpisodeMeta(
        task_index=task,
        task_name=f"task_{task}",
        instruction=INSTRUCTIONS[task % 3],
        source="expert",
        success=success,
        extra={"suite": "libero_object"},
    )
    return Episode(data=data, meta=meta)


def make_pool(
    path, *, obs: str = "state", tasks: int = 2, episodes: int = 2, T: int = 30, img: int = 32, success: bool = True
) -> str:
    store = TrajectoryStore.create(path)
    store.append_many(
        [
            synthetic_episode(i, k, obs=obs, T=T + 3 * i, img=img, success=success)
            for k in range(tasks)
            for i in range(episodes)
        ]
    )
    store.finalize()
    return str(path)


def committed_size_pool(path, *, seed: int = 0) -> str:
    """A pool the size of a libero_object 1-shot round-1 pool in state mode: one expert demo for each
    of the 10 tasks and 4 selected rollouts of round 0's harvest (base and EMA, under E_aug, scored),
    150-300 steps each, the keys, shapes and first frames our rollouts record."""
    rng = np.random.default_rng(seed)
    specs = list_tasks_of("libero_object")
    episodes = []
    for j, (spec, source) in enumerate(
        [(s, "expert") for s in specs]
        + [(specs[k], src) for k, src in ((0, "base"), (3, "ema"), (5, "ema"), (8, "base"))]
    ):
        T = int(rng.integers(150, 301))
        rollout = source != "expert"
        data = {
            "action": rng.uniform(-1, 1, (T, 7)).astype(np.float32),
            "ee_states": rng.normal(size=(T, 6)).astype(np.float32),
            "gripper_states": rng.uniform(-0.04, 0.04, (T, 2)).astype(np.float32),
            "joint_states": rng.normal(size=(T, 7)).astype(np.float32),
            "object_states": rng.normal(size=(T, 16)).astype(np.float32),
        }
        meta = EpisodeMeta(
            task_index=spec.index,
            task_name=spec.name,
            instruction=spec.instruction,
            source=source,
            round=0,
            eaug_offsets={"alphabet_soup_1": [0.01 * j, -0.02]} if rollout else {},
            seed=1000 + j if rollout else None,
            success=True,
            confidence=float(rng.uniform(0.2, 0.9)) if rollout else None,
            provenance={"store": f"round-000/rollouts-{source}.zarr", "episode": j} if rollout else {},
            extra={"suite": "libero_object", "obs_mode": "state", "sim": "fast"}
            | (
                {"policy": f"round-000/policy:{source}", "scenes": "eaug"} if rollout else {"origin": "scripted-expert"}
            ),
        )
        frame = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
        episodes.append(Episode(data=data, meta=meta, first_frame=frame))
    store = TrajectoryStore.create(path)
    store.append_many(episodes)
    store.finalize()
    return str(path)


def rgb_pool(path, *, episodes: int = 3, size: int = 64) -> str:
    """A tiny rgb-mode pool whose camera images move (a bright square crossing a gradient), so that
    a frame read from the wrong step or the wrong episode differs from the right one."""
    rng = np.random.default_rng(7)
    specs = list_tasks_of("libero_object")
    store = TrajectoryStore.create(path)
    yy, xx = np.mgrid[0:size, 0:size]
    for i in range(episodes):
        T = 20 + 7 * i
        frames = np.zeros((T, size, size, 3), np.uint8)
        for t in range(T):
            frames[t, ..., 0] = (xx * 255 // size).astype(np.uint8)
            frames[t, ..., 1] = (yy * 255 // size).astype(np.uint8)
            x0 = (4 * t + 9 * i) % (size - 12)
            frames[t, 10:22, x0 : x0 + 12, 2] = 255
        data = {
            "action": rng.uniform(-1, 1, (T, 7)).astype(np.float32),
            "ee_states": rng.normal(size=(T, 6)).astype(np.float32),
            "gripper_states": rng.uniform(-0.04, 0.04, (T, 2)).astype(np.float32),
            "joint_states": rng.normal(size=(T, 7)).astype(np.float32),
            "agentview_rgb": frames,
            "eye_in_hand_rgb": frames[:, ::-1].copy(),
        }
        spec = specs[i % len(specs)]
        meta = EpisodeMeta(
            task_index=spec.index,
            task_name=spec.name,
            instruction=spec.instruction,
            source="expert" if i == 0 else "ema",
            round=i,
            success=i != 2,
            extra={"suite": "libero_object", "obs_mode": "rgb"},
        )
        store.append(Episode(data=data, meta=meta, first_frame=frames[0]))
    store.finalize()
    return str(path)


def list_tasks_of(suite: str):
    from envs.suites import list_tasks

    return list_tasks(suite)
