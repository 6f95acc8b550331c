"""Recorded rollouts: the base and EMA policies act in the simulator and every episode is kept.

`record_rollouts` runs K episodes per task on the env layer's worker pool and writes each one,
success or not, to a trajectory store: the observations the policy saw, its actions, the first
frame (the selector's input) and the metadata of `seil_core.store.EpisodeMeta` (source base/ema,
round, where it started, E_aug offsets and seed, success, failure reason). Episode j of a task
starts (`starts='sampled'`, the default) from a fresh placement of the task's BDDL regions
(envs/placements.py) with the seed `placement_seed(placement_seed, 'rollouts', task, j, round)`,
never an official initial state (those are evaluation's), the same scene for the base and the EMA
model; or (`starts='official'`, the old protocol) from official initial state j mod 50. E_aug
perturbs the start when it is given; its seeds derive from (seed, round, source, task, j), so a
run is deterministic given its seeds and base and EMA explore different perturbations of the
same scenes. `record_rollouts_many` runs several models (base and EMA) through one
pool, each into its own store: the workers interleave their episodes and keep every env built.

Stores are built beside their outputs and moved into place when complete; episodes are written in
job order (whatever order the workers finish them in). An episode the pool could not run (a worker
crash or timeout after its retry, or an error before the first step) has no steps to store: it is
listed in the store's `rollout` attribute under `lost`, with the reason.

`policy_episode` is the worker-side episode of both rollouts and evaluation (`seil_core.evaluate`);
`policy_episodes` steps a batch of them side by side in one worker (`env_batch` episodes of one
task and one model, their envs sharing one compiled scene), the policy choosing every live
episode's action in one forward pass: at `ENV_BATCH` = 8 the policy takes 6-9% of a step
instead of 20-28% (bench/envs.py). Which episodes form a batch is fixed by the job list, so a run's
results do not depend on the worker count; they do depend on `env_batch`, at float precision (a
forward pass over 8 rows rounds differently from one over 1), which is why it is recorded and in
the stage keys.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager, nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from envs.eaug import EAug
from envs.workers import NO_GL, Job, JobError, Result, WorkerPool
from seil_core.actors import EXPERT, ActorSpec, PolicyError, ResolvedPolicy, actor_for, resolve_policy
from seil_core.demos import episode_data

_ROLLOUT, _EVAL = 0, 1  # seed-derivation tags: rollouts and evaluation never share E_aug offsets
# Episodes a worker steps side by side, one forward pass of the policy over them (`policy_episodes`;
# bench/envs.py measures the policy's share of a step by batch size). Results depend on it at
# float precision, so it is part of every run's settings; 1 is one episode at a time.
ENV_BATCH = 8
_SOURCE_CODE = {"base": 0, "ema": 1, "expert": 2}


@dataclass(frozen=True)
class EpisodeSpec:
    """What one policy episode does (the payload of its Job)."""

    actor: ActorSpec
    horizon: int | None = None  # policy steps; None: the suite's (LIBERO: 600)
    record: bool = True  # return observations and actions (rollouts), or only the outcome
    first_frame_size: int = 0  # px of the agentview first frame to return; 0: none
    video_path: str | None = None  # write an MP4 of the episode's agentview camera here
    video_size: int = 128  # px of the video frames (a multiple of 16)
    fps: int = 20  # LIBERO's control rate


class _Episode:
    """One policy episode's bookkeeping in a worker (`policy_episode`, `policy_episodes`): reset to
    the job's start, record each step, the outcome and the timings."""

    def __init__(self, env, job: Job):
        self.env, self.job = env, job
        self.spec: EpisodeSpec = job.payload
        self.t_start, self.cpu_start = time.perf_counter(), time.process_time()
        self.obs = env.reset(init_state=job.init_state, placement=job.placement, eaug=job.eaug, seed=job.seed)
        self.reset_info = dict(env.last_reset_info)
        size = self.spec.first_frame_size
        self.first_frame = env.first_frame(size) if size else None
        self.horizon = self.spec.horizon or env.spec.horizon
        self.video = _agentview(env, self.spec) if self.spec.video_path else None
        self.frames = [self.video(self.obs)] if self.video else []
        self.observations: list = []
        self.actions: list = []
        self.success, self.reason, self.t, self.done = False, "", 0, False
        self.act_s = self.loop_s = 0.0
        self.state = None  # the policy's EpisodeState when stepped in a batch
        self.position = 0  # its job's place in the batch
        self.reset_s = time.perf_counter() - self.t_start  # the reset, its first frame

    def fail(self, reason: str) -> None:
        """End the episode before its step (a policy error, a bad action)."""
        self.reason, self.done = reason, True

    def step(self, action) -> None:
        """Check the actor's action and take it."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,) or not np.isfinite(action).all():
            finite = bool(np.isfinite(action).all())
            return self.fail(f"bad action from the policy: shape {action.shape}, finite {finite}")
        if self.spec.record:
            self.observations.append(self.obs)
            self.actions.append(action)
        self.obs, done, info = self.env.step(action)
        self.t += 1
        if self.video:
            self.frames.append(self.video(self.obs))
        self.success = bool(info["success"])
        if done:
            self.reason, self.done = info["failure_reason"], True
        elif self.t >= self.horizon:
            self.reason, self.done = "" if self.success else "horizon", True

    def result(self, seconds: float | None = None, cpu_seconds: float | None = None) -> dict:
        out = {
            "success": self.success,
            "failure_reason": self.reason,
            "steps": self.t,
            "reset_info": self.reset_info,
            "first_frame": self.first_frame,
            "seconds": time.perf_counter() - self.t_start if seconds is None else seconds,
            "cpu_seconds": time.process_time() - self.cpu_start if cpu_seconds is None else cpu_seconds,
            "loop_seconds": self.loop_s,
            "act_seconds": self.act_s,
            "video": None,
        }
        if self.spec.record and self.observations:
            out["data"] = episode_data(self.observations, self.actions)
        if self.video and len(self.frames) > 1:
            out["video"] = write_video(self.frames, self.spec.video_path, self.spec.fps)
        return out


def policy_episode(env, job: Job) -> dict:
    """Worker-side: reset to the job's initial state (E_aug on top), LIBERO's settle steps (in
    reset), then the actor until success, the horizon or an unstable sim. observations[t] is what
    the actor saw before actions[t]."""
    spec: EpisodeSpec = job.payload
    actor = actor_for(spec.actor, env)
    ep = _Episode(env, job)
    actor.reset(env.spec.name)
    t_loop = time.perf_counter()
    with _inference(spec.actor):
        while not ep.done:
            t0 = time.perf_counter()
            try:
                action = actor.act(ep.obs)
            except Exception as e:  # a policy bug ends this episode, not the whole run
                ep.fail(f"policy error: {type(e).__name__}: {e}")
                break
            ep.act_s += time.perf_counter() - t0
            ep.step(action)
    ep.loop_s = time.perf_counter() - t_loop
    return ep.result()


def batchable(actor: ActorSpec) -> bool:
    """Whether episodes of `actor` can be stepped side by side with one forward pass (a trained
    checkpoint; reference actors and factories run one episode at a time)."""
    return actor.factory is None and actor.policy != EXPERT


def policy_episodes(envs: Sequence, jobs: Sequence[Job]) -> list[dict]:
    """Worker-side: the jobs' episodes stepped side by side, one env each (`envs.workers` batches:
    jobs of one env key and one actor; there may be more jobs than envs): the first len(envs) start
    at once, and an env whose episode ends starts the next job, so the batch stays full until the
    jobs run out. Per step the policy chooses every live episode's action in one forward pass
    (`PolicyRunner.actions`). Each episode is `policy_episode`'s, to float precision (a batched
    forward pass rounds differently); its `act_seconds` and `seconds` count its share of each pass.
    Which job starts in which env, and when, follows from the jobs alone, so a batch's results are
    the same on every run. An error of one episode's observation ends that episode; an error of the
    pass ends every live one (both as policy errors, recorded); an exception of one episode's env
    (its reset or a step) fails that job alone (`envs.workers.JobError`), as it would alone."""
    import traceback

    spec: EpisodeSpec = jobs[0].payload
    if len({job.payload.actor for job in jobs}) != 1:
        raise ValueError("a batch's jobs must share one actor")
    if not batchable(spec.actor) or len(envs) == 1:
        return [policy_episode(envs[i % len(envs)], job) for i, job in enumerate(jobs)]
    runner = actor_for(spec.actor, envs[0])
    cpu0 = time.process_time()
    out: list = [None] * len(jobs)
    share: dict[int, float] = {}  # job position -> wall seconds it accounts for (reset, steps, share of passes)
    episodes: dict[int, _Episode] = {}
    queue = list(range(len(jobs)))[::-1]  # job positions, the next one last

    def start(env) -> _Episode | None:
        """The next job's episode in `env` (None when the jobs ran out); a job whose reset raised
        fails alone and the next one is tried."""
        while queue:
            i = queue.pop()
            try:
                ep = _Episode(env, jobs[i])
            except Exception:
                out[i] = JobError(traceback.format_exc())
                continue
            ep.state, ep.position = runner.start(env.spec.name), i
            share[i] = ep.reset_s
            episodes[i] = ep
            return ep
        return None

    live = [ep for ep in (start(env) for env in envs) if ep is not None]
    with _inference(spec.actor):
        while live:
            t0 = time.perf_counter()
            ready = []
            for ep in live:
                try:
                    runner.observe(ep.state, ep.obs)
                    ready.append(ep)
                except Exception as e:
                    ep.fail(f"policy error: {type(e).__name__}: {e}")
            try:
                actions = runner.actions([ep.state for ep in ready]) if ready else []
            except Exception as e:
                for ep in ready:
                    ep.fail(f"policy error: {type(e).__name__}: {e}")
                ready, actions = [], []
            per_episode = (time.perf_counter() - t0) / max(1, len(ready))
            for ep, action in zip(ready, actions):
                ep.act_s += per_episode
                t1 = time.perf_counter()
                try:
                    ep.step(action)
                except Exception:
                    out[ep.position] = JobError(traceback.format_exc())
                    ep.done = True
                share[ep.position] += per_episode + time.perf_counter() - t1
            still = []
            for ep in live:
                if not ep.done:
                    still.append(ep)
                    continue
                nxt = start(ep.env)  # the ended episode's env takes the next job
                if nxt is not None:
                    still.append(nxt)
            live = still
    cpu = time.process_time() - cpu0
    total = sum(share.values()) or 1.0
    for i, ep in episodes.items():
        if out[i] is None:
            ep.loop_s = share[i] - ep.reset_s
            out[i] = ep.result(seconds=share[i], cpu_seconds=cpu * share[i] / total)
    return out


def _inference(actor: ActorSpec):
    # A trained policy acts under torch.inference_mode, which skips autograd bookkeeping beyond
    # no_grad's (measured 2.3 -> 1.5 ms per act() of the cpu preset); reference actors need no torch.
    if actor.factory is None and actor.policy != EXPERT:
        import torch

        return torch.inference_mode()
    return nullcontext()


def _agentview(env, spec: EpisodeSpec) -> Callable[[dict], np.ndarray]:
    # rgb mode already rendered the camera at the right size; state mode renders only here
    if env.obs_mode == "rgb" and env.image_size == spec.video_size:
        return lambda obs: obs["agentview_rgb"]
    return lambda obs: env.first_frame(spec.video_size)


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: int = 20) -> str:
    """An H.264 MP4 of (H, W, 3) uint8 frames, written beside `path` and moved into place."""
    import imageio.v2 as imageio

    from seil_core.store import atomic_output  # here: a worker that writes no video never imports the store

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with (
        atomic_output(path) as tmp,
        imageio.get_writer(tmp, fps=fps, codec="libx264", quality=8, pixelformat="yuv420p", macro_block_size=16) as w,
    ):
        for f in frames:
            w.append_data(np.ascontiguousarray(f))
    return str(path)


def episode_seed(seed: int, *parts: int) -> int:
    """A 31-bit seed for one episode, a function of the run's seed and the episode's identity."""
    return int(np.random.SeedSequence([seed, *parts]).generate_state(1)[0] >> 1)


@dataclass(frozen=True)
class EpisodeOutcome:
    """One finished episode, as progress callbacks see it."""

    source: str
    task_index: int
    task_name: str
    episode: int  # j: the episode's number within its task
    init_state_index: int | None  # None: a sampled placement
    success: bool
    failure_reason: str  # '' on success; 'horizon', 'unstable: ...', 'policy error: ...', 'lost: ...'
    steps: int
    seconds: float
    lost: bool = False  # the pool could not run it (no steps recorded)


def outcome_of(result: Result, source: str, task, episode: int) -> EpisodeOutcome:
    """The outcome of a pool result; a failed job or one with no step is lost, with the reason."""
    v = result.value if result.ok else None
    lost = v is None or v["steps"] == 0
    if v is None:
        reason = "lost: " + (result.error.strip().splitlines() or ["unknown error"])[-1]
    elif lost:
        reason = "lost: " + (v["failure_reason"] or "no step taken")
    else:
        reason = v["failure_reason"]
    return EpisodeOutcome(
        source=source,
        task_index=task.index,
        task_name=task.name,
        episode=episode,
        init_state_index=result.job.init_state,
        success=bool(v and v["success"] and not lost),
        failure_reason=reason,
        steps=v["steps"] if v else 0,
        seconds=result.seconds,
        lost=lost,
    )


@contextmanager
def progress_bar(description: str) -> Iterator[Callable[[int, int, EpisodeOutcome], None]]:
    """A rich progress bar on stderr with the running success rate; yields the progress callback.
    The bar appears with the first finished episode, so an error before any episode prints alone."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("success {task.fields[wins]}/{task.completed} ({task.fields[rate]})"),
        TextColumn("{task.fields[lost]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    bar = Progress(*columns, console=Console(stderr=True))
    task, wins, lost = None, 0, 0

    def update(done: int, total: int, outcome: EpisodeOutcome) -> None:
        nonlocal task, wins, lost
        if task is None:
            bar.start()
            task = bar.add_task(description, total=total, wins=0, rate="-", lost="")
        wins += outcome.success
        lost += outcome.lost
        bar.update(
            task,
            completed=done,
            total=total,
            wins=wins,
            rate=f"{100 * wins / done:.0f}%",
            lost=f"{lost} lost" if lost else "",
        )

    try:
        yield update
    finally:
        if task is not None:
            bar.stop()


def check_run_args(suite: str, *, episodes: int, seed: int, horizon: int | None, sim: str = "fast") -> None:
    """Refuse values that would make a run meaningless, before anything starts."""
    from envs.suites import HORIZON, SIM_MODES

    if sim not in SIM_MODES:
        raise ValueError(f"sim must be one of {', '.join(SIM_MODES)} (envs/fast_sim.py), got {sim!r}")
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes per task must be an int >= 1, got {episodes!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if suite in HORIZON and horizon is not None and not (1 <= horizon <= HORIZON[suite]):
        raise ValueError(f"horizon must be 1..{HORIZON[suite]} (the suite's) steps, got {horizon}")


def pool_for(
    pool: WorkerPool | None, workers: int, stack: ExitStack, env_batch: int | None = None, *, renders: bool = True
) -> WorkerPool:
    """The caller's pool (its episode function must be policy_episode; `env_batch`, when given, its
    batch), or a new one closed with `stack`, whose workers step `env_batch` (None: `ENV_BATCH`)
    episodes side by side and, when none of the jobs `renders`, load no GL library (`NO_GL`). The
    pool's `batch` is what the run records."""
    if env_batch is not None:
        check_env_batch(env_batch)
    if pool is not None:
        if pool.episode_fn is not policy_episode:
            raise ValueError("pool must run seil_core.rollout.policy_episode episodes")
        if env_batch is not None and pool.batch != env_batch:
            raise ValueError(
                f"the pool steps {pool.batch} episodes side by side; the run asks for env_batch={env_batch}"
            )
        return pool
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    gl = {} if renders else {"mujoco_gl": NO_GL}
    return stack.enter_context(policy_pool(workers, ENV_BATCH if env_batch is None else env_batch, **gl))


def policy_pool(workers: int, env_batch: int = ENV_BATCH, **kwargs) -> WorkerPool:
    """A WorkerPool of policy episodes, `env_batch` stepped side by side (`policy_episodes`)."""
    check_env_batch(env_batch)
    return WorkerPool(workers, policy_episode, batch=env_batch, batch_fn=policy_episodes, **kwargs)


def check_env_batch(env_batch) -> None:
    if not isinstance(env_batch, int) or isinstance(env_batch, bool) or not 1 <= env_batch <= 64:
        raise ValueError(f"env_batch (episodes a worker steps side by side) must be an int in 1..64, got {env_batch!r}")


def batch_key(actor: ActorSpec):
    """A job's `batch_key`: its actor when episodes of it can share a forward pass, else None."""
    return actor if batchable(actor) else None


@dataclass(frozen=True)
class RolloutRequest:
    """One model to roll out, into its own store. `policy`: a checkpoint path, 'expert' (the
    scripted reference actor) or an actor factory `factory(env) -> Actor`."""

    policy: Any
    out: str | Path
    ema: bool = False


def record_rollouts(
    policy_ckpt,
    suite: str,
    *,
    ema: bool = False,
    tasks: Sequence[int | str] | None = None,
    episodes: int = 25,
    eaug: EAug | None = None,
    round: int = 0,
    workers: int = 2,
    seed: int = 0,
    out: str | Path,
    first_frame_size: int = 128,
    obs: str | None = None,
    horizon: int | None = None,
    overwrite: bool = False,
    progress: Callable[[int, int, EpisodeOutcome], None] | None = None,
    pool: WorkerPool | None = None,
    sim: str = "fast",
    starts: str = "sampled",
    placement_seed: int | None = None,
    env_batch: int | None = None,
):
    """Roll out one model: `episodes` per task, every episode recorded into the store at `out`.

    `policy_ckpt`: a checkpoint path, 'expert' or an actor factory; `tasks`: indices or names (None:
    every task of the suite the policy knows); `eaug`: E_aug on top of the official initial states
    (None: off); `round`: the evolution round recorded on each episode; `obs`: the env's observation
    mode (None: the policy's); `horizon`: policy steps per episode (None: the suite's); `sim`: the
    physics stepping, 'fast' or 'exact' (envs/fast_sim.py), recorded in the store; `progress`:
    called as progress(done, total, outcome) after each episode; `pool`: a WorkerPool running
    `policy_episode` to use instead of starting `workers` processes; `starts`: 'sampled' or
    'official' (module docstring); `placement_seed`: the seed of the sampled starts (None: `seed`;
    give base and EMA the same one so they start from the same scenes); `env_batch`: episodes a
    worker steps side by side, one forward pass over them (None: the pool's, or `ENV_BATCH`),
    recorded in the store.
    Returns the store, read-only."""
    return record_rollouts_many(
        [RolloutRequest(policy_ckpt, out, ema)],
        suite,
        tasks=tasks,
        episodes=episodes,
        eaug=eaug,
        round=round,
        workers=workers,
        seed=seed,
        first_frame_size=first_frame_size,
        obs=obs,
        horizon=horizon,
        overwrite=overwrite,
        progress=progress,
        sim=sim,
        pool=pool,
        starts=starts,
        placement_seed=placement_seed,
        env_batch=env_batch,
    )[0]


def record_rollouts_many(
    requests: Sequence[RolloutRequest],
    suite: str,
    *,
    tasks: Sequence[int | str] | None = None,
    episodes: int = 25,
    eaug: EAug | None = None,
    round: int = 0,
    workers: int = 2,
    seed: int = 0,
    first_frame_size: int = 128,
    obs: str | None = None,
    horizon: int | None = None,
    overwrite: bool = False,
    progress: Callable[[int, int, EpisodeOutcome], None] | None = None,
    pool: WorkerPool | None = None,
    sim: str = "fast",
    starts: str = "sampled",
    placement_seed: int | None = None,
    env_batch: int | None = None,
) -> list:
    """Several models (typically base and EMA) rolled out at the same time through one pool, each
    into its own store; arguments as in `record_rollouts`, shared by every request. Every store is
    checked before any episode runs; none is moved into place unless all complete."""
    from seil_core.demos import STARTS, start_record
    from seil_core.demos import placement_seed as placement_of
    from seil_core.store import Episode, EpisodeMeta, TrajectoryStore, atomic_output

    check_run_args(suite, episodes=episodes, seed=seed, horizon=horizon, sim=sim)
    if starts not in STARTS:
        raise ValueError(f"starts must be one of {', '.join(STARTS)}, got {starts!r}")
    if placement_seed is None:
        placement_seed = seed
    sampled = starts == "sampled"
    if not isinstance(round, int) or round < 0:
        raise ValueError(f"round must be an int >= 0, got {round!r}")
    if not (isinstance(first_frame_size, int) and 8 <= first_frame_size <= 1024):
        raise ValueError(f"first_frame_size must be an int in 8..1024 px, got {first_frame_size!r}")
    if not requests:
        raise ValueError("no rollout requested")
    import fsspec

    outs = [str(r.out) for r in requests]  # local paths or fsspec URLs, like every store
    located = [fsspec.core.url_to_fs(o) for o in outs]
    if len({(str(fs.protocol), root.rstrip("/")) for fs, root in located}) != len(outs):
        raise ValueError(f"two rollouts write to the same store: {', '.join(outs)}")
    for o, (fs, root) in zip(outs, located):
        if fs.exists(root) and not overwrite:
            raise FileExistsError(f"{o}: already exists (pass --overwrite to replace it)")
    resolved: list[ResolvedPolicy] = [
        resolve_policy(r.policy, suite, ema=r.ema, tasks=tasks, obs=obs) for r in requests
    ]

    jobs, order = [], [[] for _ in requests]
    task_of = {}
    all_tasks = sorted({s.index: s for res in resolved for s in res.tasks}.values(), key=lambda s: s.index)
    for task in all_tasks:
        task_of[task.index] = task
        for j in range(episodes):
            for r, res in enumerate(resolved):
                if task not in res.tasks:
                    continue
                source = res.spec.source
                jobs.append(
                    Job(
                        suite=suite,
                        task=task.index,
                        init_state=None if sampled else j % task.n_init_states,
                        placement=placement_of(placement_seed, "rollouts", task.index, j, round) if sampled else None,
                        eaug=eaug,
                        seed=episode_seed(seed, _ROLLOUT, round, _SOURCE_CODE[source], task.index, j) if eaug else None,
                        obs=res.obs_mode,
                        image_size=res.image_size,
                        sim=sim,
                        job_id=(r, task.index, j),
                        batch_key=batch_key(res.spec),
                        payload=EpisodeSpec(res.spec, horizon=horizon, record=True, first_frame_size=first_frame_size),
                    )
                )
                order[r].append((task.index, j))

    with ExitStack() as stack:
        tmps = [stack.enter_context(atomic_output(o)) for o in outs]
        stores = [TrajectoryStore.create(t, overwrite=True, first_frame_shape=(first_frame_size,) * 2) for t in tmps]
        pending: list[dict] = [{} for _ in requests]
        nxt = [0] * len(requests)
        lost: list[list[dict]] = [[] for _ in requests]
        done = 0

        def flush(r: int) -> None:
            while nxt[r] < len(order[r]) and order[r][nxt[r]] in pending[r]:
                item = pending[r].pop(order[r][nxt[r]])
                nxt[r] += 1
                if isinstance(item, Episode):
                    stores[r].append(item)
                else:
                    lost[r].append(item)

        runner = pool_for(pool, workers, stack, env_batch)
        for result in runner.map(jobs):
            r, task_index, j = result.job_id
            res, task = resolved[r], task_of[task_index]
            outcome = outcome_of(result, res.spec.source, task, j)
            v = result.value
            if outcome.lost:
                pending[r][(task_index, j)] = {
                    "task_index": task_index,
                    "task_name": task.name,
                    "episode": j,
                    "init_state_index": result.job.init_state,
                    "placement_seed": result.job.placement,
                    "seed": result.job.seed,
                    "reason": outcome.failure_reason.removeprefix("lost: "),
                    "error": result.error if not result.ok else "",
                }
            else:
                info = v["reset_info"]
                meta = EpisodeMeta(
                    task_index=task_index,
                    task_name=task.name,
                    instruction=task.instruction,
                    source=res.spec.source,
                    round=round,
                    init_state_index=-1 if info["init_state_index"] is None else info["init_state_index"],
                    eaug_offsets=info["eaug_offsets"] or {},
                    seed=result.job.seed,
                    success=outcome.success,
                    failure_reason=outcome.failure_reason,
                    extra={
                        "suite": suite,
                        "obs_mode": res.obs_mode,
                        "policy": res.spec.label,
                        "episode": j,
                        "scenes": "eaug" if eaug else "default",
                        "eaug_tries": info.get("eaug_tries", 0),
                        **start_record(info),
                    },
                )
                pending[r][(task_index, j)] = Episode(data=v["data"], meta=meta, first_frame=v["first_frame"])
            flush(r)
            done += 1
            if progress is not None:
                progress(done, len(jobs), outcome)
        for r, res in enumerate(resolved):
            if len(lost[r]) == len(order[r]):
                first = lost[r][0]
                raise RuntimeError(
                    f"{outs[r]}: every rollout episode was lost; the first "
                    f"({first['task_name']} episode 0): {first['reason']}\n{first['error']}"
                )
            stores[r] = _finish(
                tmps[r],
                {
                    "suite": suite,
                    "policy": res.spec.label,
                    "ema": res.spec.ema,
                    "source": res.spec.source,
                    "round": round,
                    "episodes_per_task": episodes,
                    "tasks": [s.index for s in res.tasks],
                    "eaug": asdict(eaug) if eaug else None,
                    "seed": seed,
                    "starts": starts,
                    "placement_seed": placement_seed if sampled else None,
                    "obs_mode": res.obs_mode,
                    "sim": sim,
                    "env_batch": runner.batch,
                    "horizon": horizon or res.tasks[0].horizon,
                    "lost": lost[r],
                },
            )
    return [TrajectoryStore.open(o) for o in outs]


def _finish(path: str, rollout_attrs: dict):
    """Record how the rollouts were made in the store's attributes (covered by its fingerprint),
    then finalize it."""
    import zarr

    from seil_core.store import TrajectoryStore

    zarr.open_group(store=path, mode="r+").update_attributes({"rollout": rollout_attrs})
    store = TrajectoryStore.open(path, "a")
    store.finalize()
    return store


__all__ = [
    "EpisodeOutcome",
    "EpisodeSpec",
    "PolicyError",
    "RolloutRequest",
    "episode_data",
    "episode_seed",
    "policy_episode",
    "record_rollouts",
    "record_rollouts_many",
    "write_video",
]
