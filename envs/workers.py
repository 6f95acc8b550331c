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

Every job yields exactly one Result: a worker that crashes (segfault, os._exit) or hangs past
`timeout_s` is killed and replaced, and its job is retried (`retries` times) or reported failed with
the reason; an exception raised by episode_fn is reported with its traceback (not retried: it
would most likely raise again).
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
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from multiprocessing.connection import wait
from typing import Any

from envs.eaug import EAug

# Environment of every worker process, set before the interpreter starts.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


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


def _worker_main(conn, episode_fn: Callable, max_envs: int) -> None:
    envs: collections.OrderedDict = collections.OrderedDict()
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        if msg is None:
            break
        job: Job = msg
        t0 = time.perf_counter()
        try:
            env = None
            key = job.env_key
            if key is not None:
                if key not in envs:
                    from envs.libero_env import make

                    while len(envs) >= max_envs:
                        envs.popitem(last=False)[1].close()
                    envs[key] = make(
                        job.suite,
                        job.task,
                        obs=job.obs,
                        image_size=job.image_size,
                        antialias=job.antialias,
                        sim=job.sim,
                        textures=job.textures,
                    )
                    release_build_memory()
                envs.move_to_end(key)
                env = envs[key]
            value = episode_fn(env, job)
            reply = ("ok", job.job_id, value, time.perf_counter() - t0)
        except Exception:
            reply = ("error", job.job_id, traceback.format_exc(), time.perf_counter() - t0)
        try:
            conn.send(reply)
        except Exception:  # an unpicklable return value: report it instead of dying
            conn.send(("error", job.job_id, traceback.format_exc(), time.perf_counter() - t0))
    for env in envs.values():
        env.close()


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
    def __init__(self, ctx, episode_fn, max_envs: int, env: dict[str, str]):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_worker_main, args=(child, episode_fn, max_envs), daemon=True, name="seil-env-worker"
        )
        with _environ(env):
            self.process.start()
        child.close()
        self.job: Job | None = None
        self.deadline = float("inf")
        self.started = 0.0
        self.last_key = None

    def send(self, job: Job, timeout_s: float) -> None:
        self.job = job
        self.started = time.monotonic()
        self.deadline = self.started + timeout_s
        self.last_key = job.env_key
        self.conn.send(job)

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
    ):
        if n_workers < 1:
            raise ValueError(f"n_workers must be >= 1, got {n_workers}")
        if timeout_s <= 0 or retries < 0:
            raise ValueError(f"timeout_s must be > 0 and retries >= 0, got {timeout_s}, {retries}")
        self.n_workers = n_workers
        self.episode_fn = episode_fn
        self.timeout_s = timeout_s
        self.retries = retries
        self.max_envs = max_envs_per_worker
        gl = mujoco_gl or os.environ.get("MUJOCO_GL", "egl")
        self._env = {**WORKER_ENV, "MUJOCO_GL": gl}
        if gl in ("egl", "osmesa"):
            self._env["PYOPENGL_PLATFORM"] = gl
        self._ctx = mp.get_context("spawn")
        self._workers: list[_Worker] = []
        self.replaced = 0  # workers replaced after a crash or hang

    def map(self, jobs: Iterable[Job], progress: Callable[[int, int, Result], None] | None = None) -> Iterator[Result]:
        """Run `jobs`, yielding results in completion order; `progress(done, total, result)` is
        called after each. A job without job_id gets its position in `jobs`."""
        queue = collections.deque(
            job if job.job_id is not None else replace(job, job_id=i) for i, job in enumerate(jobs)
        )
        total, done = len(queue), 0
        history: dict[Any, list[str]] = collections.defaultdict(list)
        try:
            while queue or any(w.job is not None for w in self._workers):
                self._dispatch(queue)
                busy = [w for w in self._workers if w.job is not None]
                # Wake at least every second: an exception raised into this thread (a stopping
                # process's interrupt, flows.stages.interrupt_stages) lands only between waits.
                timeout = max(0.0, min(min(w.deadline for w in busy) - time.monotonic(), 1.0))
                ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=timeout))
                for w in busy:
                    result = self._collect(w, ready, queue, history)
                    if result is not None:
                        done += 1
                        if progress is not None:
                            progress(done, total, result)
                        yield result
        finally:
            # An abandoned map (consumer stopped, KeyboardInterrupt) must not leave workers
            # running jobs whose results the next map() would misread.
            for w in list(self._workers):
                if w.job is not None:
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
            idle = [w for w in self._workers if w.job is None]
            if not idle:
                if len(self._workers) >= self.n_workers:
                    return
                idle = [_Worker(self._ctx, self.episode_fn, self.max_envs, self._env)]
                self._workers.append(idle[0])
            for w in idle:
                if not queue:
                    return
                # Prefer a job whose env this worker already holds.
                pick = next((j for j in queue if j.env_key == w.last_key), queue[0])
                queue.remove(pick)
                w.send(pick, self.timeout_s)

    def _collect(self, w: _Worker, ready: set, queue: collections.deque, history: dict) -> Result | None:
        job = w.job
        seconds = time.monotonic() - w.started
        if w.conn in ready or w.conn.poll():
            try:
                status, job_id, value, seconds = w.conn.recv()
            except (EOFError, OSError):
                pass  # died while sending: handled as a crash below
            else:
                w.job = None
                w.deadline = float("inf")
                ok = status == "ok"
                return Result(
                    job_id=job_id,
                    job=job,
                    ok=ok,
                    value=value if ok else None,
                    error="" if ok else value,
                    attempts=job.attempt,
                    worker_pid=w.process.pid,
                    seconds=seconds,
                    history=history.pop(job_id, []),
                )
        if w.process.sentinel in ready or not w.process.is_alive():
            w.process.join(1)
            reason = _exit_reason(w.process.exitcode)
        elif time.monotonic() >= w.deadline:
            reason = f"timeout: episode ran longer than {self.timeout_s:g} s (worker killed)"
        else:
            return None
        pid = w.process.pid
        w.kill()
        self._workers.remove(w)
        self.replaced += 1
        if job.attempt <= self.retries:
            history[job.job_id].append(f"attempt {job.attempt}: {reason}")
            queue.appendleft(replace(job, attempt=job.attempt + 1))
            return None
        return Result(
            job_id=job.job_id,
            job=job,
            ok=False,
            error=reason,
            attempts=job.attempt,
            worker_pid=pid,
            seconds=seconds,
            history=history.pop(job.job_id, []),
        )

    def close(self) -> None:
        for w in self._workers:
            w.stop()
        self._workers.clear()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
