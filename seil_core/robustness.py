"""The robustness view: a policy evaluated on LIBERO-PRO's perturbed suites (envs/variants.py).

LIBERO's protocol on a variant: episode j of a task starts from the variant's official initial
state j (its own `.pruned_init.npz`; more episodes cycle through them), LIBERO's settle steps, then
the policy for at most the horizon; success is LIBERO's check of the variant's goal predicates,
ever within the horizon. No E_aug: the variant is the perturbation. The policy is told the base
task (by name), and a policy trained on the base suite is checked against the base suite
(`seil_core.actors.resolve_policy`).

A variant, or a task of it, that the policy cannot be scored on (`envs.variants.applicability`: a
new goal, a paraphrase, an object the state observation has no slot for, no initial states) is not
run: a whole variant is refused (`evaluate_variant`) or listed under `skipped` with the reason
(`evaluate_variants`); a task is left out and listed under `tasks_skipped`.

Episode rows are those of seil_core/evaluate.py (task_index, episode, init_state_index,
init_source 'libero-pro', start_digest of the variant's state, seed None, eaug_offsets {}, success,
failure_reason, steps, lost, video, seconds): two models evaluated on the same variant get the same
(initial state) per episode, so the report pairs them as it pairs the official view.

Worker side: a variant env is not a `WorkerPool` env (its jobs carry `suite=None`); the episode
function `variant_episode` builds it per process (one at a time) and runs `policy_episode` on it.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from envs.variants import VariantError, applicability, check_variant, describe, skip_reason, variant_names, variant_task
from envs.workers import Job, WorkerPool, release_build_memory
from seil_core.actors import resolve_policy
from seil_core.evaluate import _policy_label, episode_row, task_summary
from seil_core.rollout import EpisodeOutcome, EpisodeSpec, check_run_args, outcome_of, policy_episode

ALL = "all"  # robustness.variants: every variant of the run's suite
INIT_SOURCE = "libero-pro"


@dataclass(frozen=True)
class VariantEpisode:
    """The payload of a variant job: which variant env to build, and the policy episode to run."""

    suite: str
    variant: str
    episode: EpisodeSpec


_ENVS: collections.OrderedDict = collections.OrderedDict()  # this worker's variant env (one at a time)


def variant_episode(env, job: Job) -> dict:
    """Worker-side: the job's variant env (built once per process and kept while jobs need it),
    then `seil_core.rollout.policy_episode` on it."""
    from envs.variants import make_variant

    p: VariantEpisode = job.payload
    key = (p.suite, p.variant, job.task, job.obs, job.image_size, job.antialias, job.sim, job.textures)
    if key not in _ENVS:
        while _ENVS:
            _ENVS.popitem()[1].close()
        _ENVS[key] = make_variant(p.suite, p.variant, job.task, **job.build)
        release_build_memory()
    return policy_episode(_ENVS[key], replace(job, payload=p.episode))


def variant_pool(workers: int) -> WorkerPool:
    """A worker pool for variant episodes (close it, or use it as a context manager)."""
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    return WorkerPool(workers, variant_episode)


def _pool(pool: WorkerPool | None, workers: int, stack: ExitStack) -> WorkerPool:
    if pool is None:
        return stack.enter_context(variant_pool(workers))
    if pool.episode_fn is not variant_episode:
        raise ValueError("pool must run seil_core.robustness.variant_episode episodes (variant_pool)")
    return pool


def evaluate_variant(
    policy_ckpt,
    suite: str,
    variant: str,
    *,
    ema: bool = False,
    tasks: Sequence[int | str] | None = None,
    episodes: int = 50,
    workers: int = 2,
    videos: int = 0,
    video_dir: str | Path | None = None,
    video_size: int = 128,
    seed: int = 0,
    horizon: int | None = None,
    progress: Callable[[int, int, EpisodeOutcome], None] | None = None,
    pool: WorkerPool | None = None,
    sim: str = "fast",
) -> dict[str, Any]:
    """Success rates of a policy on one LIBERO-PRO variant of `suite` (module docstring); the
    arguments as `seil_core.evaluate.evaluate`'s (no E_aug), `pool` a `variant_pool`. A variant the
    policy cannot be scored on (on any of the tasks) is a VariantError naming why (the suite's
    variants when it has no such variant); a task that cannot be scored is left out. Returns evaluate's dict,
    with `variant`, what it changes, the instruction of each task in the variant's BDDL and the
    tasks left out (`tasks_skipped`: index -> reason)."""
    from envs.suites import SETTLE_STEPS

    check_run_args(suite, episodes=episodes, seed=seed, horizon=horizon, sim=sim)
    check_variant(suite, variant)
    if not isinstance(videos, int) or videos < 0:
        raise ValueError(f"videos must be an int >= 0, got {videos!r}")
    if videos and video_dir is None:
        raise ValueError("videos > 0 needs a video_dir to write them to")
    res = resolve_policy(policy_ckpt, suite, ema=ema, tasks=tasks, obs=None)
    whole = skip_reason(suite, variant, res.obs_mode, tasks=[t.index for t in res.tasks])
    if whole is not None:
        raise VariantError(f"{suite}_{variant} cannot score this {res.obs_mode} policy: {whole}")
    reasons = applicability(suite, variant, res.obs_mode)
    skipped = {t.index: reasons[t.index].reason for t in res.tasks if reasons[t.index] is not None}
    run = [t for t in res.tasks if t.index not in skipped]
    jobs = []
    for task in run:
        n_states = variant_task(suite, variant, task.index).spec.n_init_states
        for j in range(episodes):
            video = None
            if j < videos:
                video = str(Path(video_dir) / f"{variant}-task{task.index:02d}-{task.name}-ep{j:03d}.mp4")
            jobs.append(
                Job(
                    suite=None,
                    task=task.index,
                    init_state=j % n_states,
                    obs=res.obs_mode,
                    image_size=res.image_size,
                    sim=sim,
                    textures=res.obs_mode != "state" or video is not None,
                    job_id=(task.index, j),
                    payload=VariantEpisode(
                        suite,
                        variant,
                        EpisodeSpec(res.spec, horizon=horizon, record=False, video_path=video, video_size=video_size),
                    ),
                )
            )
    by_index = {t.index: t for t in run}
    rows: dict[tuple, dict] = {}
    t0 = time.perf_counter()
    with ExitStack() as stack:
        for done, result in enumerate(_pool(pool, workers, stack).map(jobs), 1):
            task_index, j = result.job_id
            outcome = outcome_of(result, res.spec.source, by_index[task_index], j)
            rows[(task_index, j)] = episode_row(result, outcome, INIT_SOURCE)
            if progress is not None:
                progress(done, len(jobs), outcome)
    rows_out = [rows[k] for k in sorted(rows)]
    per_task = [_task_summary(suite, variant, task, rows_out) for task in run]
    return {
        "suite": suite,
        "variant": variant,
        "changes": describe(suite, variant),
        "policy": _policy_label(res.spec),
        "ema": res.spec.ema,
        "source": res.spec.source,
        "obs_mode": res.obs_mode,
        "sim": sim,
        "episodes_per_task": episodes,
        "protocol": "libero-pro" if horizon is None else "custom",
        "initial_states": f"LIBERO-PRO {suite}_{variant} official",
        "seed": seed,
        "horizon": horizon or run[0].horizon,
        "settle_steps": SETTLE_STEPS,
        "mean_success_rate": sum(t["success_rate"] for t in per_task) / len(per_task),
        "tasks": per_task,
        "tasks_skipped": skipped,
        "episodes": rows_out,
        "env_steps": sum(e["steps"] for e in rows_out),
        "wall_seconds": round(time.perf_counter() - t0, 2),
        "videos": [e["video"] for e in rows_out if e["video"]],
    }


def _task_summary(suite: str, variant: str, task, rows: list[dict]) -> dict:
    """One task's line, as seil_core/evaluate.py writes it, with the variant's instruction."""
    return task_summary(task, rows, variant_instruction=variant_task(suite, variant, task.index).instruction)


def expand(suite: str, names: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """The run's variant list for `suite`: `names` in order (`all`: every variant of the suite),
    and the names the suite does not have, each with why (the other suites that have it)."""
    known = variant_names(suite)
    out: list[str] = []
    missing: dict[str, str] = {}
    for name in names:
        for v in known if name == ALL else [name]:
            if v in out:
                continue
            try:
                out.append(check_variant(suite, v))
            except VariantError as e:
                missing[v] = str(e)
    return out, missing


def evaluate_variants(
    policy_ckpt,
    suite: str,
    names: Sequence[str],
    *,
    progress: Callable[[str], Callable[[int, int, EpisodeOutcome], None] | None] | None = None,
    workers: int = 2,
    **kw,
) -> dict[str, Any]:
    """Every variant of `names` (`all`: all of the suite's) through one worker pool:
    {"variants": {name: `evaluate_variant`'s dict}, "skipped": {name: why}}: a name the suite does
    not have, or a variant this policy cannot be scored on, is skipped with the reason (never scored).
    `progress(variant)` gives that variant's progress callback; `kw`: `evaluate_variant`'s."""
    variants, skipped = expand(suite, names)
    res = resolve_policy(policy_ckpt, suite, ema=kw.get("ema", False), tasks=kw.get("tasks"), obs=None)
    scored = []
    for v in variants:
        why = skip_reason(suite, v, res.obs_mode, tasks=[t.index for t in res.tasks])
        if why is None:
            scored.append(v)
        else:
            skipped[v] = why
    out: dict[str, Any] = {"variants": {}, "skipped": skipped}
    if scored:
        with variant_pool(workers) as pool:
            for v in scored:
                out["variants"][v] = evaluate_variant(
                    policy_ckpt, suite, v, pool=pool, progress=progress(v) if progress else None, **kw
                )
    return out
