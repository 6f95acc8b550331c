"""Rollout throughput: env steps/s with the policy in the loop and recording on, against the bare
env stepping the same actions, and 2 worker processes against 1, all in one run.

    python bench/rollout.py [--ckpt CKPT | --train-steps 300] [--length 300] [--episodes 4]
                            [--pool-episodes 8] [--out result.json]

The policy is a real PolicyRunner (`cpu` preset, state observations) trained here for a few steps
on one scripted-expert rollout of each of two libero_object tasks, unless --ckpt gives one (its competence does
not matter: every step costs one forward pass). Overhead: each policy episode (seil_core.rollout.
policy_episode: act, validate, record observations, first frame, stack arrays) is followed by a
bare episode that resets to the same initial state and steps the actions the policy chose, so both
simulate the same trajectory; steps/s count resets in both. Pool: the same policy episodes through
WorkerPool(1) and WorkerPool(2), timed after a warm-up map that builds the envs and loads the policy.
The machine is shared: the load average is printed beside the figures.
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)
import numpy as np  # noqa: E402

SUITE = "libero_object"


def train_checkpoint(workdir: Path, steps: int) -> str:
    from seil_core.rollout import record_rollouts
    from seil_core.train import train

    demos = record_rollouts("expert", SUITE, tasks=[0, 1], episodes=1, out=workdir / "demos.zarr", workers=2)
    return str(train(demos.path, workdir / "policy", preset="cpu", steps=steps, progress=False))


def overhead(ckpt: str, episodes: int, length: int) -> dict:
    import torch

    from envs.libero_env import make
    from envs.workers import Job
    from seil_core.actors import load_runner, resolve_policy
    from seil_core.rollout import EpisodeSpec, policy_episode

    torch.set_num_threads(1)
    res = resolve_policy(ckpt, SUITE)
    task = res.tasks[0].index
    env = make(SUITE, task, obs=res.obs_mode)
    spec = EpisodeSpec(res.spec, horizon=length, record=True, first_frame_size=128)
    load_runner(res.spec.policy, res.spec.ema, res.spec.mtime_ns)  # loaded once, as in a worker
    policy_episode(env, Job(SUITE, task, init_state=0, payload=spec))  # warm-up: renderer, torch
    t_policy = t_bare = t_act = c_policy = c_bare = 0.0
    steps = 0
    for i in range(episodes):
        t0, c0 = time.perf_counter(), time.process_time()
        v = policy_episode(env, Job(SUITE, task, init_state=i, payload=spec))
        t_policy += time.perf_counter() - t0
        c_policy += time.process_time() - c0
        t_act += v["act_seconds"]
        actions = v["data"]["action"].astype(np.float64)
        t0, c0 = time.perf_counter(), time.process_time()
        env.reset(init_state=i)
        for a in actions:
            env.step(a)
        t_bare += time.perf_counter() - t0
        c_bare += time.process_time() - c0
        steps += len(actions)
    env.close()
    policy_rate, bare_rate = steps / t_policy, steps / t_bare
    return {
        "steps": steps,
        "episodes": episodes,
        "bare_steps_per_s": bare_rate,
        "policy_steps_per_s": policy_rate,
        "overhead": 1 - policy_rate / bare_rate,
        # CPU time is what the process itself used: less sensitive to other load on the machine
        "bare_steps_per_cpu_s": steps / c_bare,
        "policy_steps_per_cpu_s": steps / c_policy,
        "cpu_overhead": 1 - c_bare / c_policy,
        "act_ms_per_step": 1000 * t_act / steps,
        "other_ms_per_step": 1000 * (t_policy - t_bare - t_act) / steps,
    }


def pool_speedup(ckpt: str, episodes: int, length: int) -> dict:
    from envs.workers import Job, WorkerPool
    from seil_core.actors import resolve_policy
    from seil_core.rollout import EpisodeSpec, policy_episode

    res = resolve_policy(ckpt, SUITE)  # every task the policy knows
    tasks = [t.index for t in res.tasks]
    spec = EpisodeSpec(res.spec, horizon=length, record=True, first_frame_size=128)
    jobs = [Job(SUITE, tasks[i % len(tasks)], init_state=i // len(tasks), payload=spec) for i in range(episodes)]
    out, cpu = {}, {}
    for n in (1, 2):
        with WorkerPool(n, policy_episode) as pool:
            # warm-up: every worker builds both envs and loads the policy
            pool.run([Job(SUITE, t, init_state=0, payload=EpisodeSpec(res.spec, horizon=2)) for t in tasks] * n)
            t0 = time.perf_counter()
            values = [r.value for r in pool.map(jobs) if r.ok]
            steps = sum(v["steps"] for v in values)
            out[n] = steps / (time.perf_counter() - t0)
            cpu[n] = steps / sum(v["cpu_seconds"] for v in values)
    # wall-clock speedup needs two idle cores; steps per worker CPU-second shows whether two
    # workers slow each other down (memory, caches) when they do get a core each
    return {
        "episodes": episodes,
        "one_worker_steps_per_s": out[1],
        "two_workers_steps_per_s": out[2],
        "speedup": out[2] / out[1],
        "one_worker_steps_per_cpu_s": cpu[1],
        "two_workers_steps_per_cpu_s": cpu[2],
        "cpu_speedup_bound": 2 * cpu[2] / cpu[1],
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", help="policy checkpoint to use (default: train a cpu-preset one here)")
    ap.add_argument("--train-steps", type=int, default=300, help="optimizer steps of the policy trained here")
    ap.add_argument("--length", type=int, default=300, help="policy steps per episode")
    ap.add_argument("--episodes", type=int, default=4, help="policy/bare episode pairs for the overhead")
    ap.add_argument("--pool-episodes", type=int, default=8, help="episodes per worker-pool run")
    ap.add_argument("--out", help="also write the figures as JSON here")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ckpt = args.ckpt or train_checkpoint(Path(tmp), args.train_steps)
        print(f"policy {ckpt} ready in {time.perf_counter() - t0:.0f} s", flush=True)
        load0 = os.getloadavg()[0]
        o = overhead(ckpt, args.episodes, args.length)
        print(f"overhead done: {o}", flush=True)
        p = pool_speedup(ckpt, args.pool_episodes, args.length // 2)
        load1 = os.getloadavg()[0]
    result = {
        "suite": SUITE,
        "obs_mode": "state",
        "policy": "cpu preset PolicyRunner" if not args.ckpt else ckpt,
        "length": args.length,
        "overhead": o,
        "pool": p,
        "loadavg": [load0, load1],
        "cpus": os.cpu_count(),
    }
    print(
        f"\n{SUITE}, state observations, {args.length}-step episodes; load average "
        f"{load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores\n"
    )
    print("| measurement | env steps/s (wall) | env steps per CPU-second | note |")
    print("|---|---|---|---|")
    print(
        f"| bare env (same actions) | {o['bare_steps_per_s']:.1f} | {o['bare_steps_per_cpu_s']:.1f} | "
        f"{o['steps']} steps incl. resets |"
    )
    print(
        f"| policy + recording | {o['policy_steps_per_s']:.1f} | {o['policy_steps_per_cpu_s']:.1f} | overhead "
        f"{100 * o['overhead']:.1f}% wall, {100 * o['cpu_overhead']:.1f}% CPU (target < 15%); act "
        f"{o['act_ms_per_step']:.2f} ms/step, other {o['other_ms_per_step']:.2f} ms/step |"
    )
    print(
        f"| 1 worker, policy in loop | {p['one_worker_steps_per_s']:.1f} | {p['one_worker_steps_per_cpu_s']:.1f} "
        f"| {p['episodes']} episodes |"
    )
    print(
        f"| 2 workers, policy in loop | {p['two_workers_steps_per_s']:.1f} | "
        f"{p['two_workers_steps_per_cpu_s']:.1f} per worker | {p['speedup']:.2f}x one wall (target >= 1.8x); "
        f"{p['cpu_speedup_bound']:.2f}x on two free cores (from CPU time) |"
    )
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
