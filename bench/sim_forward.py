"""The env step without robosuite's two full `mj_forward` calls per physics substep: what it saves
and what it changes, on scripted-expert episodes.

    python bench/sim_forward.py [--suite libero_spatial ...] [--tasks 0 1 ...] [--init-states 2]
                                [--profile 300] [--out bench/out/sim_forward.json]

robosuite's step runs 25 substeps per 20 Hz control step; each calls `sim.forward()` and then the
OSC controller's `update()` calls it again, before `mj_step` (which runs its own forward). The
controller reads only site poses, site velocities, Jacobians, the mass matrix and the bias forces,
so `light_forward` computes just those (kinematics, COM positions, composite inertia, COM
velocities, RNE without acceleration): no collision detection and no constraint solve. The only
effect on the trajectory is through the constraint solver's warm start, which the full forwards
update.

Each scripted-expert episode (envs.experts, no recording) runs twice from the same initial state,
with robosuite's step and with the light forward, and the bench reports, per suite: steps/s of
each, the success of each (LIBERO's own check), episode lengths, and the largest difference of any
position entry (qpos of `get_state()`: joint angles, object positions and quaternions) over the
steps both episodes ran. One process, OMP_NUM_THREADS=1; the
two variants alternate episode by episode, so load changes hit both alike. A candidate for
envs/libero_env.py (a stage-key module: landing it changes every stage key).
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)
import mujoco  # noqa: E402
import numpy as np  # noqa: E402


def light_forward(m, d) -> None:
    """What robosuite's OSC controller reads of the sim, and nothing else."""
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_crb(m, d)
    mujoco.mj_comVel(m, d)
    mujoco.mj_rne(m, d, 0, d.qfrc_bias)


@contextmanager
def light_substeps(env):
    """Within `env.raw.step` (the substep loop) only, `sim.forward()` is `light_forward`; resets and
    the env's own end-of-step `mj_forward` stay full."""
    sim, raw_step, m, d = env.raw.sim, env.raw.step, env._model, env._data

    def step(action):
        sim.forward = lambda: light_forward(m, d)
        try:
            return raw_step(action)
        finally:
            del sim.forward

    env.raw.step = step
    try:
        yield env
    finally:
        del env.raw.step


def episode(env, init_state: int, light: bool) -> dict:
    from envs.experts import run_expert_episode

    states = []
    step = env.step

    def recording_step(action):
        out = step(action)
        states.append(env.get_state())
        return out

    env.step = recording_step
    try:
        t0 = time.perf_counter()
        if light:
            with light_substeps(env):
                _, _, success, info = run_expert_episode(env, init_state, record=False)
        else:
            _, _, success, info = run_expert_episode(env, init_state, record=False)
        wall = time.perf_counter() - t0
    finally:
        del env.step
    return {"success": bool(success), "steps": int(info["steps"]), "wall_s": wall, "states": np.array(states)}


def profile(suite: str, steps: int) -> dict:
    """cProfile `steps` random-action control steps of task 0 (robosuite's own step): the calls and
    seconds of `mj_forward` and `mj_step` against the whole."""
    import cProfile
    import pstats

    from envs.libero_env import make

    env, rng = make(suite, 0), np.random.default_rng(0)
    env.reset(0)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(steps):
        action = np.zeros(7)
        action[:3], action[6] = rng.normal(0, 0.3, 3), -1.0
        if env.step(action)[1]:
            env.reset(0)
    prof.disable()
    env.close()
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (calls, primitive calls, tottime, cumtime, callers)
    out = {"suite": suite, "steps": steps, "total_s": sum(v[2] for v in stats.values())}
    for (_, _, name), v in stats.items():  # builtins are named "<built-in method mujoco._functions.mj_step>"
        for fn in ("mj_forward", "mj_step"):
            if name.endswith(f".{fn}>"):
                out[fn] = {"calls": v[0], "s": v[2]}
    return out


def main(argv: list[str] | None = None) -> dict:
    from envs.libero_env import make
    from envs.suites import list_tasks

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", nargs="+", default=["libero_object", "libero_spatial"])
    p.add_argument("--tasks", nargs="*", type=int, default=None, help="task indices (default: all)")
    p.add_argument("--init-states", type=int, default=2, help="the first N official initial states")
    p.add_argument(
        "--profile",
        type=int,
        default=300,
        metavar="STEPS",
        help="first profile STEPS random-action steps of each suite's task 0 (0: skip)",
    )
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    command = "python bench/sim_forward.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    result = {"command": command, "load_avg_start": os.getloadavg()[0], "suites": {}, "profile": {}}
    for suite in args.suite if args.profile else []:
        prof = result["profile"][suite] = profile(suite, args.profile)
        print(
            f"profile, {suite} task 0, {args.profile} steps: "
            + ", ".join(f"{k} {v['calls']} calls {v['s']:.2f} s" for k, v in prof.items() if isinstance(v, dict))
            + f", all {prof['total_s']:.2f} s",
            file=sys.stderr,
            flush=True,
        )
    for suite in args.suite:
        tasks = [t for t in list_tasks(suite) if args.tasks is None or t.index in args.tasks]
        rows = []
        for t in tasks:
            env = make(suite, t.index)
            try:
                for i in range(min(args.init_states, t.n_init_states)):
                    full, light = episode(env, i, False), episode(env, i, True)
                    n = min(len(full["states"]), len(light["states"]))
                    qpos = slice(1, 1 + env._model.nq)  # [time, qpos, qvel]: positions only
                    diff = float(np.abs(full["states"][:n, qpos] - light["states"][:n, qpos]).max()) if n else 0.0
                    rows.append(
                        {
                            "task": t.index,
                            "init_state": i,
                            "diff_max": diff,
                            **{
                                f"{k}_{name}": v[k]
                                for name, v in (("full", full), ("light", light))
                                for k in ("success", "steps", "wall_s")
                            },
                        }
                    )
                    print(
                        f"{suite} task {t.index} init {i}: success {full['success']}/{light['success']}, "
                        f"steps {full['steps']}/{light['steps']}, max |qpos diff| {diff:.1e}, "
                        f"{full['steps'] / full['wall_s']:.1f} / {light['steps'] / light['wall_s']:.1f} steps/s",
                        file=sys.stderr,
                        flush=True,
                    )
            finally:
                env.close()
        steps = {k: sum(r[f"steps_{k}"] for r in rows) for k in ("full", "light")}
        wall = {k: sum(r[f"wall_s_{k}"] for r in rows) for k in ("full", "light")}
        result["suites"][suite] = {
            "episodes": len(rows),
            "successes_full": sum(r["success_full"] for r in rows),
            "successes_light": sum(r["success_light"] for r in rows),
            "same_outcome": sum(r["success_full"] == r["success_light"] for r in rows),
            "same_length": sum(r["steps_full"] == r["steps_light"] for r in rows),
            "diff_max": max((r["diff_max"] for r in rows), default=0.0),
            "steps_per_s_full": steps["full"] / wall["full"],
            "steps_per_s_light": steps["light"] / wall["light"],
            "speedup": (steps["light"] / wall["light"]) / (steps["full"] / wall["full"]),
            "episodes_detail": rows,
        }
    result["load_avg_end"] = os.getloadavg()[0]
    print(f"`{command}` (load {result['load_avg_start']:.1f} -> {result['load_avg_end']:.1f})\n")
    print(
        "| suite | episodes | success full / light | same outcome | same length | max qpos diff "
        "| steps/s full | steps/s light | speedup |\n|---|---|---|---|---|---|---|---|---|"
    )
    for suite, s in result["suites"].items():
        print(
            f"| {suite} | {s['episodes']} | {s['successes_full']} / {s['successes_light']} | {s['same_outcome']} "
            f"| {s['same_length']} | {s['diff_max']:.1e} | {s['steps_per_s_full']:.1f} "
            f"| {s['steps_per_s_light']:.1f} | {s['speedup']:.2f}x |"
        )
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
