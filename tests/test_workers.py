"""The worker pool: results for every job, crashes and hangs detected, retried or reported."""

from __future__ import annotations

import os
import signal
import time

import pytest

from envs.workers import Job, WorkerPool


def episode(env, job):
    """Test episode: behaviour chosen by job.payload, no simulator unless job.suite is set."""
    what = job.payload
    if what == "crash" or (what == "crash-once" and job.attempt == 1):
        os._exit(3)
    if what == "segfault":
        os.kill(os.getpid(), signal.SIGSEGV)
    if what == "hang" or (what == "hang-once" and job.attempt == 1):
        time.sleep(600)
    if what == "raise":
        raise ValueError("boom from episode_fn")
    if what == "threads":
        return os.environ.get("OMP_NUM_THREADS"), os.environ.get("MUJOCO_GL")
    if what == "sim":
        import numpy as np

        obs = env.reset(job.init_state, seed=job.seed)
        for _ in range(3):
            obs, done, info = env.step(np.zeros(7))
        return os.getpid(), id(env), info["t"], obs["object_states"].shape
    return ("ok", job.job_id, os.getpid())


def test_results_for_every_job_and_progress():
    seen = []
    with WorkerPool(2, episode, timeout_s=60) as pool:
        results = pool.run(
            [Job(None, payload=i) for i in range(6)] + [Job(None, payload="threads")],
            progress=lambda done, total, r: seen.append((done, total)),
        )
    assert [r.job_id for r in results] == list(range(7))
    assert all(r.ok and r.attempts == 1 for r in results)
    assert [r.value[1] for r in results[:6]] == list(range(6))
    assert len({r.worker_pid for r in results}) == 2
    assert results[6].value == ("1", os.environ.get("MUJOCO_GL", "egl"))
    assert seen == [(i, 7) for i in range(1, 8)]


def test_exception_is_a_failed_result_with_traceback():
    with WorkerPool(1, episode, timeout_s=60) as pool:
        bad, good = pool.run([Job(None, payload="raise"), Job(None, payload="after")])
    assert not bad.ok and bad.attempts == 1
    assert "ValueError: boom from episode_fn" in bad.error and "Traceback" in bad.error
    assert good.ok and good.worker_pid == bad.worker_pid  # the worker lived on


@pytest.mark.slow
def test_crash_retried_then_reported():
    with WorkerPool(2, episode, timeout_s=60, retries=1) as pool:
        results = pool.run(
            [
                Job(None, payload="crash-once"),
                Job(None, payload="crash"),
                Job(None, payload="segfault"),
                Job(None, payload="fine"),
            ]
        )
        assert pool.replaced == 5  # crash-once 1, crash 2, segfault 2
    once, always, segv, fine = results
    assert once.ok and once.attempts == 2 and "exit code 3" in once.history[0]
    assert not always.ok and always.attempts == 2 and "exit code 3" in always.error
    assert not segv.ok and "SIGSEGV" in segv.error
    assert fine.ok


@pytest.mark.slow
def test_hang_times_out_retried_or_reported():
    with WorkerPool(2, episode, timeout_s=3, retries=1) as pool:
        t0 = time.monotonic()
        hang, once, fine = pool.run(
            [Job(None, payload="hang"), Job(None, payload="hang-once"), Job(None, payload="fine")]
        )
        assert time.monotonic() - t0 < 30
    assert not hang.ok and hang.attempts == 2 and "timeout" in hang.error
    assert once.ok and once.attempts == 2 and "timeout" in once.history[0]
    assert fine.ok


def test_no_retry_when_retries_zero():
    with WorkerPool(1, episode, timeout_s=60, retries=0) as pool:
        (r,) = pool.run([Job(None, payload="crash-once")])
    assert not r.ok and r.attempts == 1 and "crashed" in r.error


@pytest.mark.slow
def test_env_built_once_per_worker_and_reused():
    jobs = [Job("libero_object", 0, init_state=i, payload="sim") for i in range(3)]
    with WorkerPool(1, episode, timeout_s=300) as pool:
        results = pool.run(jobs)
    assert all(r.ok for r in results), [r.error for r in results]
    assert all(r.value[2:] == (3, (16,)) for r in results)
    assert len({r.value[:2] for r in results}) == 1  # same process, same env object: reused


def batch_episode(envs, jobs):
    """Test batch: one value per job, its attempt and the batch's size; 'crash-once' in any job
    crashes the batch's first attempt; a 'raise' job fails alone (JobError)."""
    from envs.workers import JobError

    if any(job.payload == "crash-once" for job in jobs) and jobs[0].attempt == 1:
        os._exit(4)
    return [
        JobError("ValueError: this job's env")
        if job.payload == "raise"
        else ("batch", job.job_id, len(jobs), job.attempt, os.getpid())
        for job in jobs
    ]


def test_batches_are_consecutive_jobs_of_one_key_whatever_the_worker_count():
    tasks = [0, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0]
    jobs = [Job("s", t, payload=i, batch_key="a", job_id=i) for i, t in enumerate(tasks)]
    jobs.append(Job("s", 0, payload="solo", job_id=11))  # no batch_key: alone
    jobs.append(Job("s", 0, payload="b", batch_key="b", job_id=12))  # another actor: its own batch
    pool = WorkerPool(1, episode, batch=2, batch_fn=batch_episode)  # at most UNIT_BATCHES x 2 = 6 jobs a batch
    units = [[j.job_id for j in u] for u in pool.units(jobs)]
    assert units == [[0, 1, 3, 4, 6], [7, 8, 9, 10], [2, 5], [11], [12]]  # 9 jobs of task 0: 5 + 4
    assert [[j.job_id for j in u] for u in WorkerPool(4, episode, batch=2, batch_fn=batch_episode).units(jobs)] == units
    assert [[j.job_id for j in u] for u in WorkerPool(1, episode).units(jobs)] == [[i] for i in range(13)]


def test_batches_need_an_env_and_a_batch_fn():
    jobs = [Job(None, payload=i, batch_key="a") for i in range(5)]  # no env (suite None): never batched
    assert [len(u) for u in WorkerPool(2, episode, batch=4, batch_fn=batch_episode).units(jobs)] == [1] * 5
    with pytest.raises(ValueError, match="batch_fn"):
        WorkerPool(1, episode, batch=2)
    with pytest.raises(ValueError, match="batch must be an int >= 1"):
        WorkerPool(1, episode, batch=0, batch_fn=batch_episode)


@pytest.mark.slow
def test_a_job_of_a_batch_can_fail_alone():
    jobs = [Job("libero_object", 0, payload=p, batch_key="a") for p in ("x", "raise", "y")]
    with WorkerPool(1, episode, batch=3, batch_fn=batch_episode, timeout_s=300) as pool:
        x, bad, y = pool.run(jobs)
    assert x.ok and y.ok and x.value[2] == 3
    assert not bad.ok and bad.error == "ValueError: this job's env" and bad.value is None


@pytest.mark.slow
def test_a_crashed_batch_is_retried_as_a_batch():
    jobs = [Job("libero_object", 0, payload=p, batch_key="a") for p in ("x", "crash-once", "y")]
    with WorkerPool(1, episode, batch=3, batch_fn=batch_episode, timeout_s=300) as pool:
        results = pool.run(jobs)
        assert pool.replaced == 1
    assert [r.job_id for r in results] == [0, 1, 2]
    assert all(r.ok and r.attempts == 2 and r.value[2:4] == (3, 2) for r in results)
    assert all("exit code 4" in r.history[0] for r in results)
    assert len({r.worker_pid for r in results}) == 1


def test_a_worker_that_died_while_idle_is_a_crash_and_its_job_is_retried():
    # A worker killed between jobs: sending it the next job must not raise BrokenPipeError into
    # the caller; the job is retried on a new worker and the death named.
    with WorkerPool(1, episode, timeout_s=60) as pool:
        (first,) = pool.run([Job(None, payload="a")])
        os.kill(first.worker_pid, signal.SIGKILL)
        time.sleep(0.5)
        (second,) = pool.run([Job(None, payload="b")])
        assert pool.replaced == 1
    assert second.ok and second.attempts == 2 and second.worker_pid != first.worker_pid
    assert "worker crashed (killed by SIGKILL)" in second.history[0]


@pytest.mark.slow
def test_pools_started_side_by_side_keep_their_own_gl():
    """A round's base and EMA stages start pools in two threads, an evaluation's with MUJOCO_GL=disable
    and a rollout's with the default: each worker gets its own pool's value, never the other's (a
    worker inherits the parent's environment as it is at its start)."""
    import threading

    from envs.workers import NO_GL

    seen = {"off": [], "default": []}

    def start(kind, gl):
        for _ in range(4):
            with WorkerPool(2, episode, timeout_s=60, **({"mujoco_gl": gl} if gl else {})) as pool:
                seen[kind] += [r.value[1] for r in pool.run([Job(None, payload="threads")] * 2)]

    other = threading.Thread(target=start, args=("off", NO_GL))
    other.start()
    start("default", None)
    other.join()
    assert seen["off"] == [NO_GL] * 8
    assert seen["default"] == [os.environ.get("MUJOCO_GL", "egl")] * 8
