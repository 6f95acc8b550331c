"""Simulator throughput: raw MuJoCo vs our LIBERO env in `state` mode with each sim mode (fast,
exact) on every suite, then (on the first suite) reset cost, rendering and 1 vs 2 worker
processes, all measured in one run.

    python bench/envs.py [--suites libero_object libero_spatial ...] [--task 0] [--steps 300]
                         [--env-batch 8] [--out bench/out/envs.json]

Ratios are against the raw simulator: env steps/s divided by (mj_step/s / substeps), substeps
being the MuJoCo steps per 20 Hz control step (25 at LIBERO's 2 ms timestep). 1.0 would mean the
env costs nothing beyond physics; the rest is robosuite's controller, LIBERO's predicates, our
observations and rendering.

Per suite (JSON `sim_modes[suite]`, the README's table): the limit, `state` steps/s in each sim
mode and their ratios; 1 and 2 worker processes (fast, random actions, episodes incl. resets);
`worker_rss_mb`, the resident memory of a worker that has run evaluation-style episodes (policy
loaded, no rendering, the scenes built without textures, `--env-batch` of them side by side as an
evaluation runs them); and `breakdown_ms_per_step`, where a fast `state` step with a policy in
the loop spends its time, with `--env-batch` envs stepped side by side as a worker steps them
(`seil_core.rollout.policy_episodes`; `..._batch1`: one env, one episode at a time): physics
(`mj_step1`, `mj_step2`), controller (robosuite's `set_goal`, the Jacobian and mass matrix, the
OSC kernel), observables (the observation dict), predicates (LIBERO's success check and
`_post_process`), policy (`PolicyRunner.observe` + `actions`, its one forward pass shared by the
episodes), other (the env's bookkeeping, the Python loop), each timed by wrapping the call (which
costs some time itself: the instrumented and plain totals are both given). `policy_share` is the
policy's part of a step: how far a policy in the loop lowers the bare env's rate. Two ceilings
beside them: `physics_procs_speedup`, the total raw `mj_step`/s of 2
processes stepping the scene at the same time over 1 process's (what the cores give physics
alone: the most the worker pool's 2 / 1 can reach on this machine), and
`policy_forward_ms_per_obs`, the policy's forward pass per observation at batch sizes 1-8 (what a
worker would pay per step if it ran one forward pass over several envs). The policy is a
`cpu`-preset checkpoint trained 5 steps on a synthetic pool (its competence does not matter: each
step costs one forward pass).
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)
import numpy as np  # noqa: E402

from seil_core.rollout import ENV_BATCH  # noqa: E402


def random_actions(n: int, seed: int) -> np.ndarray:
    """Uniform random arm deltas and gripper commands of +-1 (a gripper that opens and closes)."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (n, 7))
    actions[:, 6] = np.where(actions[:, 6] > 0, 1.0, -1.0)
    return actions


def random_episode(env, job):
    """Worker episode: reset, then `job.payload` steps of uniform random actions."""
    rng = np.random.default_rng(job.seed)
    env.reset(job.init_state)
    for _ in range(job.payload):
        _, done, _ = env.step(rng.uniform(-1, 1, 7))
        if done:
            break
    return env.t


def scene_at_rest(env):
    """A fresh MjData of the env's model at official state 0, the arm holding its initial pose."""
    import mujoco

    data = mujoco.MjData(env._model)
    env.reset(0)
    state = env.get_state()
    nq = env._model.nq
    data.time, data.qpos[:], data.qvel[:] = state[0], state[1 : 1 + nq], state[1 + nq :]
    data.ctrl[:] = env._data.ctrl  # gravity-compensating torques of a holding arm
    mujoco.mj_forward(env._model, data)
    return data


def raw_mj_steps_per_s(env, n: int) -> float:
    import mujoco

    data = scene_at_rest(env)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(env._model, data)
    return n / (time.perf_counter() - t0)


def env_steps_per_s(env, steps: int, seed: int = 0) -> float:
    actions = random_actions(steps, seed)
    env.reset(1)
    done_steps, elapsed = 0, 0.0
    while done_steps < steps:
        t0 = time.perf_counter()
        _, done, _ = env.step(actions[done_steps])
        elapsed += time.perf_counter() - t0
        done_steps += 1
        if done:
            env.reset(1)
    return steps / elapsed


def reset_seconds(env, n: int, eaug=None) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        env.reset(i % env.spec.n_init_states, eaug=eaug, seed=None if eaug is None else 1000 + i)
    return (time.perf_counter() - t0) / n


def workers_steps_per_s(suite: str, task: int, n_workers: int, episodes: int, length: int, sim: str) -> float:
    from envs.workers import Job, WorkerPool

    with WorkerPool(n_workers, random_episode, timeout_s=600) as pool:
        # Build each worker's env first: the pool's steady state is what rollouts see.
        warm = pool.run([Job(suite, task, init_state=0, seed=0, payload=1, sim=sim) for _ in range(n_workers)])
        assert all(r.ok for r in warm), [r.error for r in warm]
        jobs = [Job(suite, task, init_state=i % 50, seed=i, payload=length, sim=sim) for i in range(episodes)]
        t0 = time.perf_counter()
        results = pool.run(jobs)
        elapsed = time.perf_counter() - t0
    assert all(r.ok for r in results), [r.error for r in results if not r.ok]
    return sum(r.value for r in results) / elapsed


def _raw_physics_process(suite: str, task: int, seconds: float, start, out) -> None:
    """One process of `physics_procs_steps_per_s`: build the scene, wait for the others, then
    `mj_step` it for `seconds` of wall time."""
    from envs.libero_env import make

    env = make(suite, task, textures=False)
    raw_mj_steps_per_s(env, 500)  # warm
    start.wait()
    out.put(raw_mj_steps_for(env, seconds))
    env.close()


def raw_mj_steps_for(env, seconds: float) -> float:
    """mj_step/s on the scene at rest (as `raw_mj_steps_per_s`), stepping for `seconds` of wall time."""
    import mujoco

    data = scene_at_rest(env)
    n, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        for _ in range(100):
            mujoco.mj_step(env._model, data)
        n += 100
    return n / elapsed


def physics_procs_steps_per_s(suite: str, task: int, n_procs: int, seconds: float) -> float:
    """Total raw `mj_step`/s of `n_procs` processes stepping the same scene at the same time (each for
    `seconds` after a common start): what the machine's cores give physics alone, with no Python env,
    controller or IPC. Its 2 / 1 ratio is the ceiling for the worker pool's 2 / 1."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    start, out = ctx.Barrier(n_procs), ctx.Queue()
    procs = [ctx.Process(target=_raw_physics_process, args=(suite, task, seconds, start, out)) for _ in range(n_procs)]
    for p in procs:
        p.start()
    rates = [out.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    return float(sum(rates))


def policy_forward_ms(runner, obs: dict, task: int, sizes=(1, 2, 4, 8, 16), reps: int = 100) -> dict:
    """ms per observation of the policy's (traced) forward pass at each batch size: what one
    forward pass over several episodes' observations (a worker stepping several envs) would cost
    per step, against today's one pass per env step."""
    import torch

    runner.reset(task)
    runner.predict_chunk(obs)  # one frame of history, normalised as act() does
    one = {k: torch.from_numpy(np.stack([f[k] for f in runner._history]))[None] for k in runner.config.obs_keys}
    out = {}
    with torch.inference_mode():  # as policy_episodes runs it
        for b in sizes:
            batch = {k: v.expand(b, *v.shape[1:]).contiguous() for k, v in one.items()}
            tasks = torch.full((b,), runner._task, dtype=torch.long)
            for _ in range(5):
                runner._forward(batch, tasks)  # traces this shape, warms up
            t0 = time.perf_counter()
            for _ in range(reps):
                runner._forward(batch, tasks)
            out[b] = 1000 * (time.perf_counter() - t0) / reps / b
    return out


COMPONENTS = ("physics", "controller", "observables", "predicates", "policy")


def step_breakdown(envs: list, runner, task: int, steps: int) -> dict:
    """ms per fast `state` step (policy in the loop) by component, `len(envs)` envs stepped side by
    side (one forward pass over their episodes per step, as a worker does); see the module
    docstring. `steps` counts episode steps over all envs."""
    import mujoco
    import torch
    from robosuite.controllers.osc import OperationalSpaceController

    import envs.fast_sim as fast_sim

    spent = dict.fromkeys(COMPONENTS, 0.0)

    def timed(fn, part):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - t0

        return wrapper

    patches = [
        (mujoco, "mj_step1", "physics"),
        (mujoco, "mj_step2", "physics"),
        (mujoco, "mj_jacSite", "controller"),
        (mujoco, "mj_fullM", "controller"),
        (fast_sim, "_substep", "controller"),
        (OperationalSpaceController, "set_goal", "controller"),
    ]
    for env in envs:
        patches += [(env, "_obs", "observables"), (env, "success", "predicates")]
        patches += [(env.raw, "_post_process", "predicates")]
    saved = [(owner, name, owner.__dict__.get(name)) for owner, name, _ in patches]
    for owner, name, part in patches:
        setattr(owner, name, timed(getattr(owner, name), part))
    total, done_steps = 0.0, 0
    try:
        with torch.inference_mode():  # as policy_episodes runs the policy

            def restart(i):
                before = dict(spent)  # what a reset spends is not a step's
                states[i], obs[i] = runner.start(task), envs[i].reset(i + 1)
                spent.update(before)

            states, obs = [None] * len(envs), [None] * len(envs)
            for i in range(len(envs)):
                restart(i)
            while done_steps < steps:
                t0 = time.perf_counter()
                for st, o in zip(states, obs):
                    runner.observe(st, o)
                actions = runner.actions(states)
                t1 = time.perf_counter()
                spent["policy"] += t1 - t0
                ended = []
                for i, (env, action) in enumerate(zip(envs, actions)):
                    obs[i], done, _ = env.step(action)
                    ended += [i] if done else []
                total += time.perf_counter() - t0
                done_steps += len(envs)
                for i in ended:
                    t2 = time.perf_counter()
                    restart(i)
                    total -= time.perf_counter() - t2
    finally:
        for owner, name, original in saved:
            if original is None:
                delattr(owner, name)  # an instance attribute we added: the class's method again
            else:
                setattr(owner, name, original)
    out = {part: 1000 * t / done_steps for part, t in spent.items()}
    out["other"] = 1000 * total / done_steps - sum(out.values())
    out["total"] = 1000 * total / done_steps
    return out


def policy_steps_per_s(envs: list, runner, task: int, steps: int) -> float:
    """Uninstrumented fast `state` episode steps/s with the policy choosing every action, `len(envs)`
    envs side by side (resets not counted)."""
    import torch

    states = [runner.start(task) for _ in envs]
    obs = [env.reset(i + 1) for i, env in enumerate(envs)]
    elapsed, done_steps = 0.0, 0
    with torch.inference_mode():
        while done_steps < steps:
            t0 = time.perf_counter()
            for st, o in zip(states, obs):
                runner.observe(st, o)
            ended = []
            for i, (env, action) in enumerate(zip(envs, runner.actions(states))):
                obs[i], done, _ = env.step(action)
                ended += [i] if done else []
            elapsed += time.perf_counter() - t0
            done_steps += len(envs)
            for i in ended:
                states[i], obs[i] = runner.start(task), envs[i].reset(i + 1)
    return done_steps / elapsed


def policy_rows(env, side: list, runner, task: int, steps: int, rounds: int) -> dict:
    """The policy-in-the-loop figures, one env (`..._batch1`) and `side` envs side by side: `rounds`
    rounds alternating the two (a shared machine's speed changes hit both alike), each component the
    median over the rounds; `policy_share` = policy / total of the medians."""
    runs: dict[str, list] = {"_batch1": [], "": []}
    rates: dict[str, list] = {"_batch1": [], "": []}
    for group in ([env], side):  # warm-up, not measured: traces the forward pass at each batch size
        policy_steps_per_s(group, runner, task, steps * max(1, len(group) // 2))
    for _ in range(rounds):
        for label, group in (("_batch1", [env]), ("", side)):
            n = steps * max(1, len(group) // 2)  # a batch: more episode steps, as many passes or more
            runs[label].append(step_breakdown(group, runner, task, n))
            rates[label].append(policy_steps_per_s(group, runner, task, n))
    row = {}
    for label in runs:
        b = {k: float(np.median([r[k] for r in runs[label]])) for k in runs[label][0]}
        row[f"breakdown_ms_per_step{label}"] = b
        row[f"policy_steps_per_s{label}"] = float(np.median(rates[label]))
        row[f"policy_share{label}"] = b["policy"] / b["total"]
        row[f"policy_share{label}_rounds"] = [r["policy"] / r["total"] for r in runs[label]]
        print(f"  {len(side) if label == '' else 1} env(s) side by side: median breakdown {b}", flush=True)
    return row


def worker_memory_mb(suite: str, task: int, ckpt: str, env_batch: int = 1) -> dict:
    """The memory of a pool worker after evaluation-style episodes: policy loaded, no rendering,
    the scenes built without textures (seil_core.evaluate's jobs in `state` mode), `env_batch` of
    them side by side (their envs sharing one compiled scene). VmRSS counts the
    shared libraries' resident pages in full in every worker; USS is what the worker alone holds
    (what each more worker adds), Pss its fair share of the shared pages; `libraries`: the resident
    MB of some telling shared libraries (bench/memory.py)."""
    from memory import mapped_libraries, read_memory

    from envs.workers import NO_GL, Job
    from seil_core.actors import resolve_policy
    from seil_core.rollout import EpisodeSpec, batch_key, policy_pool

    res = resolve_policy(ckpt, suite)
    spec = EpisodeSpec(res.spec, horizon=50, record=False)
    with policy_pool(1, env_batch, timeout_s=600, mujoco_gl=NO_GL) as pool:  # as seil_core.evaluate's pools
        jobs = [
            Job(suite, task, init_state=i, payload=spec, textures=False, batch_key=batch_key(res.spec))
            for i in range(env_batch)
        ]
        results = pool.run(jobs)
        assert all(r.ok for r in results), [r.error for r in results]
        r = results[0]
        m = read_memory(r.worker_pid)
        keys = ("VmRSS", "RssAnon", "RssFile", "USS", "Pss", "VmHWM")
        libraries = mapped_libraries(r.worker_pid, ("libtorch", "llvmlite", "libLLVM", "cv2", "libEGL", "dri"))
        return {k: round(m[k], 1) for k in keys} | {"libraries": libraries}


def worker_rss_mb(suite: str, task: int, ckpt: str, env_batch: int = 1) -> float:
    """VmRSS of a pool worker after evaluation-style episodes (`worker_memory_mb`)."""
    return worker_memory_mb(suite, task, ckpt, env_batch)["VmRSS"]


def memory_only(suites: list[str], task: int, out: str | None, env_batch: int = 1) -> dict:
    """`--memory-only`: each suite's `worker_memory_mb`, nothing timed (so a busy machine gives the
    same figures), and the memory one worker per core would take on a 16-core machine: 16 x USS +
    the shared libraries' pages once (RssFile: an upper bound of what the workers share)."""
    workdir = tempfile.mkdtemp(prefix="seil-bench-memory-")
    per_suite = {}
    for suite in suites:
        ckpt, _ = suite_policy(suite, task, workdir)
        m = worker_memory_mb(suite, task, ckpt, env_batch)
        m["env_batch"] = env_batch
        m["workers_16_mb"] = round(16 * m["USS"] + m["RssFile"], 1)
        per_suite[suite] = m
        print(
            f"  {suite}: worker VmRSS {m['VmRSS']:.0f} MB (anonymous {m['RssAnon']:.0f}, file-backed "
            f"{m['RssFile']:.0f}), USS {m['USS']:.0f}, PSS {m['Pss']:.0f}; libraries {m['libraries']}; "
            f"16 workers about {m['workers_16_mb'] / 1024:.1f} GB",
            flush=True,
        )
    result = {"worker_memory_mb": per_suite, "task": task}
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=1))
    return result


def policy_only(args) -> dict:
    """`--policy-only`: per suite, `policy_rows` and the forward pass by batch size."""
    from envs.libero_env import make

    workdir = tempfile.mkdtemp(prefix="seil-bench-policy-")
    per_suite = {}
    for suite in args.suites:
        env = make(suite, args.task, textures=False)
        side = [env] + [make(suite, args.task, textures=False, like=env) for _ in range(args.env_batch - 1)]
        _, runner = suite_policy(suite, args.task, workdir)
        print(f"{suite}:", flush=True)
        row = per_suite[suite] = {"env_batch": args.env_batch}
        row.update(policy_rows(env, side, runner, args.task, args.steps, args.rounds))
        row["policy_forward_ms_per_obs"] = policy_forward_ms(runner, env.reset(1), args.task)
        for e in reversed(side):
            e.close()
    parts = (*COMPONENTS, "other")
    print("\n| suite, envs side by side | " + " | ".join(parts) + " | total | policy share (rounds) |")
    print("|---|" + "---|" * (len(parts) + 2))
    for suite, r in per_suite.items():
        for label, n in (("_batch1", 1), ("", r["env_batch"])):
            b = r[f"breakdown_ms_per_step{label}"]
            rounds = ", ".join(f"{100 * x:.1f}" for x in r[f"policy_share{label}_rounds"])
            cells = " | ".join(f"{b[p]:.2f}" for p in parts)
            print(f"| {suite}, {n} | {cells} | {b['total']:.2f} | {100 * r[f'policy_share{label}']:.1f}% ({rounds}) |")
    result = {"policy": per_suite, "task": args.task, "steps": args.steps, "rounds": args.rounds}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1))
    return result


def suite_policy(suite: str, task: int, workdir: str):
    from memory import make_checkpoint

    from seil_core.actors import load_runner, resolve_policy

    ckpt = make_checkpoint(os.path.join(workdir, suite), [task], steps=5, suite=suite)
    res = resolve_policy(ckpt, suite)
    return ckpt, load_runner(res.spec.policy, res.spec.ema, res.spec.mtime_ns)


def main(argv=None) -> dict:
    from envs.eaug import EAug
    from envs.libero_env import make
    from envs.suites import SUITES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suites", nargs="+", default=list(SUITES), choices=SUITES, help="sim-mode rows per suite")
    ap.add_argument("--task", type=int, default=0)
    ap.add_argument("--steps", type=int, default=300, help="env steps per single-process mode")
    ap.add_argument("--resets", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=8, help="episodes per worker-pool run")
    ap.add_argument("--length", type=int, default=100, help="steps per worker episode")
    ap.add_argument("--physics-s", type=float, default=5.0, help="seconds of mj_step per process, 1 vs 2")
    ap.add_argument("--out", help="also write the figures as JSON here")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds of the policy-in-the-loop rows (medians)")
    ap.add_argument(
        "--policy-only",
        action="store_true",
        help="only each suite's policy-in-the-loop rows (1 env and --env-batch side by side) and forward pass",
    )
    ap.add_argument(
        "--env-batch",
        type=int,
        default=ENV_BATCH,
        help="episodes a worker steps side by side for the policy and memory rows (default: the runs' %(default)s)",
    )
    ap.add_argument(
        "--memory-only", action="store_true", help="only each suite's worker memory (VmRSS, USS, PSS; nothing timed)"
    )
    args = ap.parse_args(argv)
    args.suite = args.suites[0]
    if args.memory_only:
        return memory_only(args.suites, args.task, args.out, args.env_batch)
    if args.policy_only:
        return policy_only(args)

    rows = []  # (what, value, unit, is_rate, raw mj_step/s around it)
    per_suite = {}
    workdir = tempfile.mkdtemp(prefix="seil-bench-simulator-")
    for suite in args.suites:
        envs = {sim: make(suite, args.task, sim=sim) for sim in ("fast", "exact")}
        env = envs["fast"]
        substeps = int(round(env.raw.control_timestep / env.raw.model_timestep))
        n_raw = 200 * substeps
        env_steps_per_s(env, 5)  # compiles (or loads) the fast path's numba kernel
        rates = {"limit": []}
        for sim in ("fast", "exact"):
            rates[sim] = []
        # Alternate the modes (3 rounds), each between two measurements of the raw rate on the same
        # model: a shared machine's load changes hit both modes and the limit alike.
        for _ in range(3):
            for sim, e in envs.items():
                before = raw_mj_steps_per_s(env, n_raw)
                rates[sim].append(env_steps_per_s(e, args.steps))
                rates["limit"].append((before + raw_mj_steps_per_s(env, n_raw)) / 2 / substeps)
        fast, exact, limit = (float(np.median(rates[k])) for k in ("fast", "exact", "limit"))
        per_suite[suite] = {
            "fast_steps_per_s": fast,
            "exact_steps_per_s": exact,
            "limit_steps_per_s": limit,
            "fast_over_exact": fast / exact,
            "fast_over_limit": fast / limit,
            "exact_over_limit": exact / limit,
            "substeps": substeps,
        }
        print(f"  {suite}: fast {fast:.0f}, exact {exact:.0f}, limit {limit:.0f} steps/s", flush=True)
        envs["exact"].close()
        ckpt, runner = suite_policy(suite, args.task, workdir)
        row = per_suite[suite]
        row["env_batch"] = args.env_batch
        side = [env] + [make(suite, args.task, like=env) for _ in range(args.env_batch - 1)]
        row.update(policy_rows(env, side, runner, args.task, args.steps, args.rounds))
        row["policy_forward_ms_per_obs"] = policy_forward_ms(runner, env.reset(1), args.task)
        for e in reversed(side):
            e.close()
        for n in (1, 2):
            row[f"workers_{n}_steps_per_s"] = workers_steps_per_s(
                suite, args.task, n, args.episodes, args.length, "fast"
            )
        row["workers_speedup"] = row["workers_2_steps_per_s"] / row["workers_1_steps_per_s"]
        for n in (1, 2):
            row[f"physics_procs_{n}_mj_steps_per_s"] = physics_procs_steps_per_s(suite, args.task, n, args.physics_s)
        row["physics_procs_speedup"] = row["physics_procs_2_mj_steps_per_s"] / row["physics_procs_1_mj_steps_per_s"]
        row["workers_speedup_of_ceiling"] = row["workers_speedup"] / row["physics_procs_speedup"]
        row["worker_memory_mb"] = worker_memory_mb(suite, args.task, ckpt, args.env_batch)
        row["worker_rss_mb"] = row["worker_memory_mb"]["VmRSS"]
        # the names for the same figures
        row["physics_limit_steps_per_s"] = limit
        row["state_steps_per_s"] = {"fast": fast, "exact": exact}
        print(
            f"  {suite}: workers 1 {row['workers_1_steps_per_s']:.0f}, 2 {row['workers_2_steps_per_s']:.0f} "
            f"steps/s ({row['workers_speedup']:.2f}x; raw physics in 2 processes {row['physics_procs_speedup']:.2f}x "
            f"one); worker RSS {row['worker_rss_mb']:.0f} MB",
            flush=True,
        )
    env = make(args.suite, args.task)
    substeps = per_suite[args.suite]["substeps"]
    n_raw = 200 * substeps

    def measure(what, unit, fn, is_rate=True):
        # The machine is shared: the raw rate is re-measured around every row, and each ratio
        # uses the mean of the two.
        before = raw_mj_steps_per_s(env, n_raw)
        value = fn()
        raw = (before + raw_mj_steps_per_s(env, n_raw)) / 2
        rows.append((what, value, unit, is_rate, raw))
        print(f"  {what}: {value:.3g} {unit} (raw {raw:.0f} mj_step/s)", flush=True)
        return value

    measure("raw mujoco mj_step", "mj_step/s", lambda: raw_mj_steps_per_s(env, 10 * n_raw), False)

    def build_seconds(textures: bool, cache: str) -> float:
        # an env built (envs/model_cache.py): compiled from XML (cache off), or loaded from a
        # fresh cache folder that the first of two builds fills
        before = os.environ.get("SEIL_MODEL_CACHE")
        os.environ["SEIL_MODEL_CACHE"] = cache
        try:
            if cache != "off":
                make(args.suite, args.task, textures=textures).close()
            t0 = time.perf_counter()
            make(args.suite, args.task, textures=textures).close()
            return time.perf_counter() - t0
        finally:
            if before is None:
                os.environ.pop("SEIL_MODEL_CACHE")
            else:
                os.environ["SEIL_MODEL_CACHE"] = before

    for textures in (False, True):
        label = "with textures" if textures else "without textures"
        folder = os.path.join(workdir, f"models-{textures}")
        measure(f"env build {label}, compiled", "s", lambda: build_seconds(textures, "off"), False)  # noqa: B023
        measure(f"env build {label}, model cache", "s", lambda: build_seconds(textures, folder), False)  # noqa: B023
    measure("env `state`, sim fast", "steps/s", lambda: env_steps_per_s(env, args.steps))
    measure("reset (official init state + 5 settle steps)", "s", lambda: reset_seconds(env, args.resets), False)
    measure("reset with E_aug 3 cm, new init states", "s", lambda: reset_seconds(env, args.resets, EAug()), False)
    measure(
        "reset with E_aug 3 cm, init states seen before (reference settle cached)",
        "s",
        lambda: reset_seconds(env, args.resets, EAug()),
        False,
    )

    def first_frame_seconds():
        env.reset(0)
        t0 = time.perf_counter()
        env.first_frame(128)
        return time.perf_counter() - t0

    measure("first_frame(128) in `state` mode, first call (builds the GL context)", "s", first_frame_seconds, False)
    measure("first_frame(128) in `state` mode, later calls", "s", first_frame_seconds, False)
    for antialias in (True, False):
        cam = make(args.suite, args.task, obs="rgb", image_size=128, antialias=antialias)
        cam.reset(0)  # builds the renderer
        label = "env `rgb` 128 px, 2 cameras" + ("" if antialias else ", anti-aliasing off")
        measure(label, "steps/s", lambda: env_steps_per_s(cam, max(30, args.steps // 5)))  # noqa: B023 (called here)
        cam.close()
    one = measure(
        "1 worker process, `state`, sim fast, episodes incl. resets",
        "steps/s",
        lambda: workers_steps_per_s(args.suite, args.task, 1, args.episodes, args.length, "fast"),
    )
    two = measure(
        "2 worker processes, `state`, sim fast, episodes incl. resets (total)",
        "steps/s",
        lambda: workers_steps_per_s(args.suite, args.task, 2, args.episodes, args.length, "fast"),
    )
    env.close()

    load = os.getloadavg()
    print(
        f"\n{args.suite} task {args.task}; {substeps} MuJoCo substeps per env step; ratio = env "
        f"steps/s / (mj_step/s / {substeps}), mj_step/s measured around each row on the same "
        f"model (single process: 1.0 = physics only; 2 workers could reach 2x one worker's). "
        f"{os.cpu_count()} cores, load average {load[0]:.1f} at the end.\n"
    )
    print("| suite | fast steps/s | exact steps/s | limit steps/s | fast / exact | fast / limit | exact / limit |")
    print("|---|---|---|---|---|---|---|")
    for suite, r in per_suite.items():
        print(
            f"| {suite} | {r['fast_steps_per_s']:.0f} | {r['exact_steps_per_s']:.0f} | {r['limit_steps_per_s']:.0f} "
            f"| {r['fast_over_exact']:.2f}x | {r['fast_over_limit']:.2f} | {r['exact_over_limit']:.2f} |"
        )
    print(
        f"\n(limit = mj_step/s / substeps on the same model, measured around each of 3 alternating runs of "
        f"{args.steps} random-action steps per mode; medians.)\n"
    )
    print(
        "| suite | 1 worker steps/s | 2 workers steps/s | 2 / 1 | raw physics, 2 processes / 1 "
        "| workers' 2 / 1 of that | worker RSS MB | policy in loop steps/s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for suite, r in per_suite.items():
        print(
            f"| {suite} | {r['workers_1_steps_per_s']:.0f} | {r['workers_2_steps_per_s']:.0f} "
            f"| {r['workers_speedup']:.2f}x | {r['physics_procs_speedup']:.2f}x "
            f"| {r['workers_speedup_of_ceiling']:.2f} "
            f"| {r['worker_rss_mb']:.0f} | {r['policy_steps_per_s']:.0f} |"
        )
    sizes = next(iter(per_suite.values()))["policy_forward_ms_per_obs"]
    print("\nThe policy's forward pass, ms per observation, by batch size (one pass over several envs):\n")
    print("| suite | " + " | ".join(f"batch {b}" for b in sizes) + " |")
    print("|---|" + "---|" * len(sizes))
    for suite, r in per_suite.items():
        print(f"| {suite} | " + " | ".join(f"{v:.2f}" for v in r["policy_forward_ms_per_obs"].values()) + " |")
    parts = (*COMPONENTS, "other")
    print("\nms per fast `state` step, policy in the loop (each call wrapped in a timer):\n")
    print("| suite | " + " | ".join(parts) + " | total (instrumented) | total (plain) |")
    print("|---|" + "---|" * (len(parts) + 2))
    for suite, r in per_suite.items():
        for label, envs_side in (("_batch1", 1), ("", r["env_batch"])):
            b = r[f"breakdown_ms_per_step{label}"]
            cells = " | ".join(f"{b[p]:.2f} ({100 * b[p] / b['total']:.0f}%)" for p in parts)
            plain = 1000 / r[f"policy_steps_per_s{label}"]
            print(f"| {suite}, {envs_side} side by side | {cells} | {b['total']:.2f} | {plain:.2f} |")
    print()
    print("| measurement | value | unit | raw mj_step/s around it | ratio to raw sim |")
    print("|---|---|---|---|---|")
    figures = {}
    for what, value, unit, is_rate, raw in rows:
        ratio = value / (raw / substeps) if is_rate else None
        print(f"| {what} | {value:.3g} | {unit} | {raw:.0f} | {'' if ratio is None else f'{ratio:.3f}'} |")
        figures[what] = {"value": value, "unit": unit, "raw_mj_step_per_s": raw, "ratio_to_raw_sim": ratio}
    print(f"\n2 workers / 1 worker: {two / one:.2f}x")
    out = {
        "suite": args.suite,
        "task": args.task,
        "substeps": substeps,
        "sim_modes": per_suite,
        "figures": figures,
        "workers_speedup": two / one,
        "cpu_count": os.cpu_count(),
        "loadavg": load,
    }
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    shutil.rmtree(workdir, ignore_errors=True)
    return out


if __name__ == "__main__":
    main()
