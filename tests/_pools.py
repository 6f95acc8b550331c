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
