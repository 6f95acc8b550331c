"""Evaluation by LIBERO's protocol: success rate per task and its mean over tasks.

LIBERO's `metric.py`: episode j of a task starts from the task's official initial state j (the
benchmark ships 50; more episodes cycle through them), steps `SETTLE_STEPS` zero actions, then the
policy acts for at most the suite's horizon (600); an episode succeeds if the task's goal held at
any step. The success rate of a task is successes / episodes and the suite's is the mean over its
tasks. With `eaug` the same episodes start from the official states plus small E_aug offsets
(seeded by (seed, task, j), identical for every model: a robustness view, not LIBERO's protocol).

Evaluation always starts from the official states; demos and rollouts start from fresh placements
(envs/placements.py), so no evaluation episode starts where a demo or a rollout did (the run
manifest, `seil_core/manifest.py`, lists every start). Every episode row, in every view, records where
it started: `init_source` ('official'), `start_digest` (the official state's sha1, before E_aug),
`init_state_index` (j modulo the task's official states), `seed` (the E_aug seed; None in the
official view) and `eaug_offsets`
({object: [dx, dy]} of every movable object; {} in the official view). The offsets are a function
of (task, init_state_index, seed, E_aug settings) alone, not of the model or of the worker process
that ran the episode (envs/eaug.py), so two models evaluated with the same `seed` and `eaug` get
per episode the same (init_state_index, seed, eaug_offsets). A lost episode records {} (its worker
reported no offsets).

An episode the pool could not run (worker crash or timeout after its retry) counts as a failure
and is reported (`lost`). Videos: MP4s of the agentview camera of the first `videos` episodes of
each task; only those episodes render (state mode renders nothing otherwise).

The checkpoint ("policy") and the videos are RecordPaths: the path as given in the returned dict,
relative to the results file's folder in the file `write_results` (or the evaluate stage) writes.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import asdict
from pathlib import Path
from typing import Any

from envs.eaug import EAug
from envs.workers import Job, WorkerPool
from seil_core.artifacts import RecordPath, write_json
from seil_core.rollout import (
    _EVAL,
    EpisodeOutcome,
    EpisodeSpec,
    batch_key,
    check_run_args,
    episode_seed,
    outcome_of,
    pool_for,
)


def evaluate(
    policy_ckpt,
    suite: str,
    *,
    ema: bool = False,
    tasks: Sequence[int | str] | None = None,
    episodes: int = 50,
    eaug: EAug | None = None,
    workers: int = 2,
    videos: int = 0,
    video_dir: str | Path | None = None,
    video_size: int = 128,
    seed: int = 0,
    obs: str | None = None,
    horizon: int | None = None,
    progress: Callable[[int, int, EpisodeOutcome], None] | None = None,
    pool: WorkerPool | None = None,
    sim: str = "fast",
    env_batch: int | None = None,
) -> dict[str, Any]:
    """Success rates of a policy on `suite` (LIBERO's protocol; module docstring).

    `policy_ckpt`: a checkpoint path, 'expert' (the scripted reference actor) or an actor factory;
    `tasks`: indices or names (None: every task of the suite the policy knows); `videos`: MP4s of
    the first N episodes per task into `video_dir`; `horizon`: override the suite's horizon (quick
    checks only: then it is not LIBERO's protocol); `sim`: the physics stepping, 'fast' or 'exact'
    (envs/fast_sim.py), recorded in the result; `env_batch`: episodes a worker steps side by side,
    one forward pass of the policy over them (None: the pool's, or `seil_core.rollout.ENV_BATCH`;
    results depend on it at float precision), recorded too; `progress(done, total, outcome)` after
    each episode. Returns a JSON-ready dict: per-task and mean success rate (fractions in [0, 1]),
    every episode's outcome, the settings."""
    from envs.suites import SETTLE_STEPS
    from seil_core.actors import resolve_policy

    check_run_args(suite, episodes=episodes, seed=seed, horizon=horizon, sim=sim)
    if not isinstance(videos, int) or videos < 0:
        raise ValueError(f"videos must be an int >= 0, got {videos!r}")
    if videos and video_dir is None:
        raise ValueError("videos > 0 needs a video_dir to write them to")
    if not (isinstance(video_size, int) and 16 <= video_size <= 1024 and video_size % 16 == 0):
        raise ValueError(f"video_size must be a multiple of 16 in 16..1024 px, got {video_size!r}")
    res = resolve_policy(policy_ckpt, suite, ema=ema, tasks=tasks, obs=obs)

    jobs = []
    for task in res.tasks:
        for j in range(episodes):
            video = str(Path(video_dir) / f"task{task.index:02d}-{task.name}-ep{j:03d}.mp4") if j < videos else None
            jobs.append(
                Job(
                    suite=suite,
                    task=task.index,
                    init_state=j % task.n_init_states,
                    eaug=eaug,
                    seed=episode_seed(seed, _EVAL, task.index, j) if eaug else None,
                    obs=res.obs_mode,
                    image_size=res.image_size,
                    sim=sim,
                    # an episode that renders nothing needs no textures (140 MB of a worker's memory)
                    textures=res.obs_mode != "state" or video is not None,
                    job_id=(task.index, j),
                    batch_key=batch_key(res.spec),
                    payload=EpisodeSpec(
                        res.spec, horizon=horizon, record=False, video_path=video, video_size=video_size
                    ),
                )
            )
    by_index = {t.index: t for t in res.tasks}
    rows: dict[tuple, dict] = {}
    t0 = time.perf_counter()
    with ExitStack() as stack:
        renders = any(job.textures for job in jobs)  # rgb observations or a video
        runner = pool_for(pool, workers, stack, env_batch, renders=renders)
        for done, result in enumerate(runner.map(jobs), 1):
            task_index, j = result.job_id
            outcome = outcome_of(result, res.spec.source, by_index[task_index], j)
            rows[(task_index, j)] = episode_row(result, outcome, "official")
            if progress is not None:
                progress(done, len(jobs), outcome)
    wall = time.perf_counter() - t0
    episodes_out = [rows[k] for k in sorted(rows)]
    per_task = [task_summary(task, episodes_out) for task in res.tasks]
    steps = sum(e["steps"] for e in episodes_out)
    return {
        "suite": suite,
        "policy": _policy_label(res.spec),
        "ema": res.spec.ema,
        "source": res.spec.source,
        "obs_mode": res.obs_mode,
        "sim": sim,
        "env_batch": runner.batch,
        "episodes_per_task": episodes,
        "protocol": "libero" if eaug is None and horizon is None else "custom",
        "initial_states": "official" if eaug is None else "official + E_aug offsets",
        "eaug": asdict(eaug) if eaug else None,
        "seed": seed,
        "horizon": horizon or res.tasks[0].horizon,
        "settle_steps": SETTLE_STEPS,
        "mean_success_rate": sum(t["success_rate"] for t in per_task) / len(per_task),
        "tasks": per_task,
        "episodes": episodes_out,
        "env_steps": steps,
        "wall_seconds": round(wall, 2),
        "videos": [e["video"] for e in episodes_out if e["video"]],
    }


def episode_row(result, outcome: EpisodeOutcome, init_source: str) -> dict:
    """One episode's row of a results file (module docstring) from its worker result and outcome;
    `init_source` names where its initial states come from ('official' here; the robustness view
    names its LIBERO-PRO variant's)."""
    task_index, j = result.job_id
    v = result.value if result.ok else None
    info = v["reset_info"] if v else {}
    return {
        "task_index": task_index,
        "episode": j,
        "init_state_index": result.job.init_state,
        "init_source": init_source,
        "start_digest": info.get("start_digest"),
        "seed": result.job.seed,
        "eaug_offsets": info.get("eaug_offsets") or {},
        "success": outcome.success,
        "failure_reason": outcome.failure_reason,
        "steps": outcome.steps,
        "lost": outcome.lost,
        "video": RecordPath(v["video"]) if v and v["video"] else None,
        "seconds": round(result.seconds, 3),
    }


def task_summary(task, rows: Sequence[dict], **extra) -> dict:
    """One task's line of a results file from every episode row (of any task): episodes,
    successes, success rate, failures by reason, lost episodes, mean steps to success; `extra`
    keys follow the instruction (the robustness view adds the variant's)."""
    mine = [e for e in rows if e["task_index"] == task.index]
    failures: dict[str, int] = {}
    for e in mine:
        if not e["success"]:
            key = e["failure_reason"].split(":")[0] or "failed"
            failures[key] = failures.get(key, 0) + 1
    wins = [e["steps"] for e in mine if e["success"]]
    return {
        "task_index": task.index,
        "task_name": task.name,
        "instruction": task.instruction,
        **extra,
        "episodes": len(mine),
        "successes": len(wins),
        "success_rate": len(wins) / len(mine),
        "failures": failures,
        "lost": sum(e["lost"] for e in mine),
        "mean_steps_to_success": sum(wins) / len(wins) if wins else None,
    }


def _policy_label(spec) -> str:
    """The actor's label (`ActorSpec.label`); a checkpoint's as a RecordPath, which a results file
    records relative to its own folder ("policy/checkpoint-2000.pt (EMA)" beside a round's policy)."""
    if spec.factory is None and spec.source != "expert":
        return RecordPath(spec.policy, " (EMA)" if spec.ema else "")
    return spec.label


def write_results(results: dict, path: str | Path) -> Path:
    """The results JSON at `path`, written beside it and moved into place; its paths (the policy
    checkpoint, the videos) relative to the file's folder."""
    return write_json(path, results, indent=2)
