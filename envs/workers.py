"""A pool of simulator worker processes for rollouts and evaluation.

Each worker is a spawned process (one MuJoCo thread: OMP_NUM_THREADS=1 and MUJOCO_GL are set in
its environment before it imports anything) that builds the env for a job's (suite, task, obs,
image_size, antialias, sim, textures) once and reuses it for later jobs with the same key. The pool
knows nothing of what an episode does: `episode_fn(env, job)` is any picklable top-level function.

Memory: a worker keeps one env (`max_envs_per_worker`; a LIBERO scene's compiled model is ~230 MB,
its textures 140 of them) and after building one hands back what the build left behind
(`release_build_memory`): about 1.6 GB -> 0.73 GB resident for a 4-task libero_object evaluation
worker (bench/memory.py). Jobs arrive task by task and the pool gives a worker the jobs of the env
it holds first, so keeping one env rebuilds nothing in rollouts or evaluations.

Batches (`batch` > 1 with a `batch_fn`): jobs with the same env and the same `batch_key` (not
None) are sent to one worker together, up to `UNIT_BATCHES` x `batch` of them, and
`batch_fn(envs, jobs)` steps them side by side on `batch` envs (fewer if there are fewer jobs),
an env whose episode ended taking the next job (a policy then runs one forward pass over all the
live ones: see `seil_core.rollout.policy_episodes`). The extra envs share the first one's compiled
model (`envs.libero_env.make(like=...)`: ~5 MB each instead of a scene's 100-230 MB). Which jobs
form a batch depends on the job list and `batch` alone (a key's jobs in list order, cut into
near-equal parts), never on the number of workers or on timing, so results stay the same at any
worker count.

Every job yields exactly one Result: a worker that crashes (segfault, os._exit) or hangs past
`timeout_s` (per job of its batch) is killed and replaced, and its jobs are retried (`retries`
times; a batch as the same batch) or reported failed with the reason; an exception raised by
episode_fn is reported with its traceback (not retried: it would most likely raise again).
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import gc
import glob
import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from multiprocessing.connection import wait
from typing import Any

from envs.eaug import EAug

# Environment of every worker process, set before the interpreter starts.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
# Jobs a batch holds: at most this many times `batch` (its envs), so that an env whose episode ended
# takes another job and the batch stays full, while a suite's jobs still make enough batches for
# many workers (10 tasks x 50 episodes at batch 8: 30 batches of 16-17 jobs).
UNIT_BATCHES = 3
# `mujoco_gl` of a pool whose jobs never render (state observations, no video): no GL library is
# loaded in its workers (envs.libero_env.import_robosuite); a render there fails with a clear error.
NO_GL = "disable"


@dataclass(frozen=True)
class Job:
    """One episode to run. `suite=None` gives episode_fn no env (env=None)."""

    suite: str | None
    task: int | str | None = None
    init_state: int | None = None  # official initial state index (None with a placement)
    placement: int | None = None  # or: a fresh placement's seed (envs/placements.py)
    eaug: EAug | None = None
    seed: int | None = None
    obs: str = "state"
    image_size: int = 128
    antialias: bool = True
    sim: str = "fast"  # the env's physics stepping (envs/fast_sim.py): 'fast' or 'exact'
    textures: bool = True  # False: a state-mode env without image textures, for jobs that never render
    payload: Any = None  # whatever episode_fn needs (policy path, horizon, ...)
    job_id: Any = None  # set by the pool to the job's position when None
    attempt: int = 1  # set by the pool: 1, then 2.. on retries after a crash/hang
    batch_key: Any = None  # jobs of one env and one (not None) batch_key may be stepped together

    @property
    def build(self) -> dict[str, Any]:
        """The keyword arguments of the env this job runs in (`envs.libero_env.make` and the like)."""
        return {
            "obs": self.obs,
            "image_size": self.image_size,
            "antialias": self.antialias,
            "sim": self.sim,
            "textures": self.textures,
        }

    @property
    def env_key(self) -> tuple | None:
        if self.suite is None:
            return None
        return (self.suite, self.task, self.obs, self.image_size, self.antialias, self.sim, self.textures)


@dataclass
class Result:
    job_id: Any
    job: Job
    ok: bool
    value: Any = None  # episode_fn's return value when ok
    error: str = ""  # why not ok: traceback text, 'worker crashed ...', 'timeout ...'
    attempts: int = 1
    worker_pid: int | None = None
    seconds: float = 0.0  # wall time of the last attempt
    history: list[str] = field(default_factory=list)  # errors of earlier attempts


@dataclass
class JobError:
    """What a batch_fn returns for a job of its batch that raised: that job's Result fails with this
    text (a traceback), the others of the batch keep their values."""

    error: str


def release_build_memory() -> None:
    """Give back what building an env leaves in a process. MuJoCo keeps the model it last parsed
    from XML (its compiler's mjCModel, every decoded texture and mesh: ~250 MB for a libero_object
    scene) until the next XML load, for mj_saveLastXML, which nothing here calls (robosuite's
    MjModel.get_xml, unused, would fail after this); glibc keeps the pages the compiler and an
    evicted env freed (~300 MB after a second build). mj_freeLastXML is not in MuJoCo's Python
    bindings; each step is skipped where its library is not found."""
    gc.collect()  # an evicted env's model is freed with its robosuite object graph (cycles)
    try:
        import mujoco

        for path in glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")):
            ctypes.CDLL(path).mj_freeLastXML()
    except (ImportError, OSError, AttributeError):
        pass
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _close_all(envs: list) -> None:
    for env in reversed(envs):  # the envs sharing the first one's model before it
        env.close()


def _envs_for(envs: collections.OrderedDict, job: Job, n: int, max_envs: int) -> list:
    """`n` envs of the job's key, built (the first compiled, the others sharing its model) or reused."""
    from envs.libero_env import make

    key = job.env_key
    if key not in envs:
        while len(envs) >= max_envs:
            _close_all(envs.popitem(last=False)[1])
        envs[key] = []
    envs.move_to_end(key)
    held = envs[key]
    while len(held) < n:
        held.append(make(job.suite, job.task, **job.build, like=held[0] if held else None))
        if len(held) == 1:  # a compile (or a model cache load), and any evicted envs: give it back
            release_build_memory()
    return held[:n]


def _worker_main(conn, episode_fn: Callable, max_envs: int, batch_fn: Callable | None = None, batch: int = 1) -> None:
    envs: collections.OrderedDict = collections.OrderedDict()  # env key -> the envs of that key
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        if msg is None:
            break
        jobs: tuple[Job, ...] = msg
        ids = [job.job_id for job in jobs]
        t0 = time.perf_counter()
        try:
            key = jobs[0].env_key
            n = min(len(jobs), batch)  # a batch's envs; its jobs may be more
            held = _envs_for(envs, jobs[0], n, max_envs) if key is not None else [None] * n
            if len(jobs) > 1:
                values = list(batch_fn(held, list(jobs)))
                if len(values) != len(jobs):
                    raise RuntimeError(f"batch_fn returned {len(values)} values for {len(jobs)} jobs")
            else:
                values = [episode_fn(held[0], jobs[0])]
            reply = ("ok", ids, values, time.perf_counter() - t0)
        except Exception:
            reply = ("error", ids, traceback.format_exc(), time.perf_counter() - t0)
        try:
            conn.send(reply)
        except Exception:  # an unpicklable return value: report it instead of dying
            conn.send(("error", ids, traceback.format_exc(), time.perf_counter() - t0))
    for held in envs.values():
        _close_all(held)


# A spawned worker inherits os.environ as it is when it starts, so its own values (`_environ`) are
# set in the parent for the start only; pools in different threads (a round's base and EMA stages)
# may want different values (an evaluation's MUJOCO_GL=disable, a rollout's egl): every start, and
# every read of the parent's own value, holds this lock, so no worker sees another pool's values.
_SPAWN = threading.Lock()


@contextlib.contextmanager
def _environ(values: dict[str, str]):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _Worker:
    def __init__(self, ctx, episode_fn, max_envs: int, env: dict[str, str], batch_fn=None, batch: int = 1):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_worker_main,
            args=(child, episode_fn, max_envs, batch_fn, batch),
            daemon=True,
            name="seil-env-worker",
        )
        with _SPAWN, _environ(env):
            self.process.start()
        child.close()
        self.unit: tuple[Job, ...] | None = None  # the jobs it is running (one, or a batch)
        self.deadline = float("inf")
        self.started = 0.0
        self.last_key = None

    def send(self, unit: tuple[Job, ...], timeout_s: float) -> None:
        self.unit = unit
        self.started = time.monotonic()
        self.deadline = self.started + timeout_s * len(unit)
        self.last_key = unit[0].env_key
        try:
            self.conn.send(unit)
        except (BrokenPipeError, ConnectionResetError, OSError):
            # The worker died before it could take the jobs (while idle, or starting): they stay
            # assigned, so the pool's next look at it handles the death as a crash (replace the
            # worker, retry the jobs, name the exit reason).
            pass

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(5)
        self.conn.close()

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.process.join(10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5)
        self.conn.close()


def _exit_reason(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"worker crashed (killed by {signal.Signals(-code).name})"
        except ValueError:
            pass
    return f"worker crashed (exit code {code})"


class WorkerPool:
    """`WorkerPool(n, episode_fn)`; `for r in pool.map(jobs): ...` yields a Result per job as
    it completes. Workers start on first use and live until close() (use it as a context
    manager), so envs stay built across map() calls."""

    def __init__(
        self,
        n_workers: int,
        episode_fn: Callable[[Any, Job], Any],
        *,
        timeout_s: float = 600.0,
        retries: int = 1,
        max_envs_per_worker: int = 1,
        mujoco_gl: str | None = None,
        batch: int = 1,
        batch_fn: Callable[[list, list[Job]], list] | None = None,
    ):
        if n_workers < 1:
            raise ValueError(f"n_workers must be >= 1, got {n_workers}")
        if timeout_s <= 0 or retries < 0:
            raise ValueError(f"timeout_s must be > 0 and retries >= 0, got {timeout_s}, {retries}")
        if not isinstance(batch, int) or batch < 1:
            raise ValueError(f"batch must be an int >= 1 (jobs a worker steps together), got {batch!r}")
        if batch > 1 and batch_fn is None:
            raise ValueError(f"batch={batch} needs a batch_fn(envs, jobs) that steps the jobs side by side")
        self.n_workers = n_workers
        self.episode_fn = episode_fn
        self.batch = batch
        self.batch_fn = batch_fn
        self.timeout_s = timeout_s
        self.retries = retries
        self.max_envs = max_envs_per_worker
        with _SPAWN:  # not while another pool's start has changed it
            gl = mujoco_gl or os.environ.get("MUJOCO_GL", "egl")
        self._env = {**WORKER_ENV, "MUJOCO_GL": gl}
        if gl in ("egl", "osmesa"):
            self._env["PYOPENGL_PLATFORM"] = gl
        self._ctx = mp.get_context("spawn")
        self._workers: list[_Worker] = []
        self.replaced = 0  # workers replaced after a crash or hang

    def units(self, jobs: Sequence[Job]) -> list[tuple[Job, ...]]:
        """What the workers are sent: each job alone, or (`batch` > 1) the jobs of one env and one
        `batch_key` in list order, cut into ceil(n / (UNIT_BATCHES x batch)) batches of near-equal
        size (50 jobs at batch 8: 17 + 17 + 16), in the order of their first job."""
        if self.batch == 1:
            return [(job,) for job in jobs]
        keyed: dict[tuple, list[Job]] = {}
        order: list = []  # a job alone, or a key whose batches go here
        for job in jobs:
            if job.batch_key is None or job.env_key is None:
                order.append(job)
                continue
            key = (job.env_key, job.batch_key)
            if key not in keyed:
                keyed[key] = []
                order.append(key)
            keyed[key].append(job)
        units: list[tuple[Job, ...]] = []
        for item in order:
            if isinstance(item, Job):
                units.append((item,))
                continue
            group = keyed[item]
            n = -(-len(group) // (UNIT_BATCHES * self.batch))  # batches
            size, extra = divmod(len(group), n)
            start = 0
            for i in range(n):
                end = start + size + (i < extra)
                units.append(tuple(group[start:end]))
                start = end
        return units

    def map(self, jobs: Iterable[Job], progress: Callable[[int, int, Result], None] | None = None) -> Iterator[Result]:
        """Run `jobs`, yielding results in completion order (a batch's together); `progress(done,
        total, result)` is called after each. A job without job_id gets its position in `jobs`."""
        listed = [job if job.job_id is not None else replace(job, job_id=i) for i, job in enumerate(jobs)]
        queue = collections.deque(self.units(listed))
        total, done = len(listed), 0
        history: dict[Any, list[str]] = collections.defaultdict(list)
        try:
            while queue or any(w.unit is not None for w in self._workers):
                self._dispatch(queue)
                busy = [w for w in self._workers if w.unit is not None]
                # Wake at least every second: an exception raised into this thread (a stopping
                # process's interrupt, flows.stages.interrupt_stages) lands only between waits.
                timeout = max(0.0, min(min(w.deadline for w in busy) - time.monotonic(), 1.0))
                ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=timeout))
                for w in busy:
                    for result in self._collect(w, ready, queue, history):
                        done += 1
                        if progress is not None:
                            progress(done, total, result)
                        yield result
        finally:
            # An abandoned map (consumer stopped, KeyboardInterrupt) must not leave workers
            # running jobs whose results the next map() would misread.
            for w in list(self._workers):
                if w.unit is not None:
                    w.kill()
                    self._workers.remove(w)

    def run(self, jobs: Iterable[Job], progress=None) -> list[Result]:
        """All results, in job order."""
        jobs = list(jobs)
        results = {r.job_id: r for r in self.map(jobs, progress)}
        ids = [job.job_id if job.job_id is not None else i for i, job in enumerate(jobs)]
        return [results[i] for i in ids]

    def _dispatch(self, queue: collections.deque) -> None:
        while queue:
            idle = [w for w in self._workers if w.unit is None]
            if not idle:
                if len(self._workers) >= self.n_workers:
                    return
                idle = [_Worker(self._ctx, self.episode_fn, self.max_envs, self._env, self.batch_fn, self.batch)]
                self._workers.append(idle[0])
            for w in idle:
                if not queue:
                    return
                # Prefer jobs whose env this worker already holds.
                pick = next((u for u in queue if u[0].env_key == w.last_key), queue[0])
                queue.remove(pick)
                w.send(pick, self.timeout_s)

    def _collect(self, w: _Worker, ready: set, queue: collections.deque, history: dict) -> list[Result]:
        unit = w.unit
        seconds = time.monotonic() - w.started
        if w.conn in ready or w.conn.poll():
            try:
                status, ids, value, seconds = w.conn.recv()
            except (EOFError, OSError):
                pass  # died while sending: handled as a crash below
            else:
                w.unit = None
                w.deadline = float("inf")
                ok = status == "ok"
                failed = [ok and isinstance(v, JobError) for v in (value if ok else [None] * len(unit))]
                return [
                    Result(
                        job_id=job.job_id,
                        job=job,
                        ok=ok and not failed[i],
                        value=value[i] if ok and not failed[i] else None,
                        error=(value[i].error if failed[i] else "") if ok else value,
                        attempts=job.attempt,
                        worker_pid=w.process.pid,
                        seconds=seconds,
                        history=history.pop(job.job_id, []),
                    )
                    for i, job in enumerate(unit)
                ]
        if w.process.sentinel in ready or not w.process.is_alive():
            w.process.join(1)
            reason = _exit_reason(w.process.exitcode)
        elif time.monotonic() >= w.deadline:
            what = "episode" if len(unit) == 1 else f"batch of {len(unit)} episodes"
            reason = f"timeout: {what} ran longer than {self.timeout_s * len(unit):g} s (worker killed)"
        else:
            return []
        pid = w.process.pid
        w.kill()
        self._workers.remove(w)
        self.replaced += 1
        if unit[0].attempt <= self.retries:
            for job in unit:
                history[job.job_id].append(f"attempt {job.attempt}: {reason}")
            queue.appendleft(tuple(replace(job, attempt=job.attempt + 1) for job in unit))
            return []
        return [
            Result(
                job_id=job.job_id,
                job=job,
                ok=False,
                error=reason,
                attempts=job.attempt,
                worker_pid=pid,
                seconds=seconds,
                history=history.pop(job.job_id, []),
            )
            for job in unit
        ]

    def close(self) -> None:
        for w in self._workers:
            w.stop()
        self._workers.clear()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
