"""Issue 19's diagnosis: do demos and rollouts start from the distribution the evaluation's states
come from? The round-0 policies succeed on 88-93% of their base-model rollouts from fresh
placements, and on 60-75% of the official states. LIBERO's official initial states carry robosuite's
initialisation noise on the arm (gaussian, 0.02 rad per joint: BDDLBaseDomain's "default"); the
fresh placements (envs/placements.py) start the arm at its nominal pose, because LIBERO's env wrapper
builds the env with no such noise. This script runs one policy, base model, 10 episodes per task
(horizon 300, sim fast), from four kinds of start:

  official          official states 0-9 as they are (the evaluation's episodes: must equal them)
  official-nominal  the same states with the arm set to its nominal pose (the noise removed)
  sampled           fresh placements (seeds 900000 + 100 task + j) as the rollouts start them
  sampled-noisy     the same placements with the arm noise added (gaussian 0.02 rad, seeded)

    .venv/bin/python results/diagnose_start_pose.py [--policy CKPT] [--out results/diagnose/start_pose]

and prints each kind's success with its Wilson interval, and the paired differences (same scene,
arm noise on vs off). Also prints the arm joints' spread over the task's 50 official states.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_POLICY = "artifacts/runs/cpu-baseline-libero_object-1shot-baseline-seed0/round-000/policy/checkpoint-2000.pt"
KINDS = ("official", "official-nominal", "sampled", "sampled-noisy")
NOISE = 0.02  # rad: robosuite's "default" initialization_noise magnitude, gaussian


def _arm_qpos_columns(env) -> list[int]:
    robot = env.raw.robots[0]
    return [1 + int(i) for i in robot._ref_joint_pos_indexes]  # +1: the state's leading time


def start_pose_episode(env, job):
    """Worker side: policy_episode from the job's start, the arm's pose set as its kind says."""
    import numpy as np

    from seil_core.rollout import policy_episode

    kind, spec = job.payload
    cols = _arm_qpos_columns(env)
    nominal = np.asarray(env.raw.robots[0].init_qpos, dtype=np.float64)
    cache = env._eaug_cache
    if kind == "official-nominal":
        if "nominal_arm_states" not in cache:
            cache["official_states"] = env._init_states
            states = np.array(env._init_states, dtype=np.float64, copy=True)
            states[:, cols] = nominal
            cache["nominal_arm_states"] = states
        env._init_states = cache["nominal_arm_states"]
    elif "official_states" in cache:
        env._init_states = cache["official_states"]
    if kind.startswith("sampled"):
        from envs.placements import sample_placement

        key = ("placement", int(job.placement))
        base_key = ("placement-nominal", int(job.placement))
        if base_key not in cache:
            cache[base_key] = sample_placement(env, int(job.placement))
        state, info = cache[base_key]
        if kind == "sampled-noisy":
            state = state.copy()
            rng = np.random.default_rng([int(job.placement), 7])
            state[cols] = nominal + rng.standard_normal(len(cols)) * NOISE
        cache[key] = (state, info)
    return policy_episode(env, replace(job, payload=spec))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default=DEFAULT_POLICY)
    ap.add_argument("--suite", default="libero_object")
    ap.add_argument("--episodes", type=int, default=10, help="per task and kind")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--out", default="results/diagnose/start_pose")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    import numpy as np

    from envs.libero_env import make
    from envs.workers import Job, WorkerPool
    from seil_core.actors import resolve_policy
    from seil_core.rollout import EpisodeSpec
    from seil_core.stats import mcnemar_exact, wilson

    env = make(args.suite, 0)
    cols = _arm_qpos_columns(env)
    arm = np.asarray(env._init_states)[:, cols] - np.asarray(env.raw.robots[0].init_qpos)
    print(
        f"{args.suite} task 0, the arm's joints over its {len(arm)} official states minus the nominal pose: "
        f"sd {np.round(arm.std(axis=0), 4).tolist()} rad (robosuite's default noise: gaussian {NOISE})"
    )
    env.close()

    res = resolve_policy(str(ROOT / args.policy), args.suite)
    spec = EpisodeSpec(res.spec, horizon=300, record=False)
    out = ROOT / args.out
    out.mkdir(parents=True, exist_ok=True)
    outcomes = {}
    for kind in args.kinds.split(","):
        path = out / f"{kind}.json"
        if not path.exists():
            jobs = [
                Job(
                    suite=args.suite,
                    task=t.index,
                    init_state=None if kind.startswith("sampled") else j,
                    placement=900000 + 100 * t.index + j if kind.startswith("sampled") else None,
                    textures=False,
                    job_id=(t.index, j),
                    payload=(kind, spec),
                )
                for t in res.tasks
                for j in range(args.episodes)
            ]
            rows = []
            with WorkerPool(args.workers, start_pose_episode, timeout_s=600) as pool:
                for r in pool.map(jobs):
                    assert r.ok, r.error
                    rows.append(
                        {
                            "task_index": r.job_id[0],
                            "episode": r.job_id[1],
                            "success": r.value["success"],
                            "steps": r.value["steps"],
                            "start_digest": r.value["reset_info"].get("start_digest"),
                        }
                    )
            rows.sort(key=lambda e: (e["task_index"], e["episode"]))
            path.write_text(json.dumps({"kind": kind, "policy": args.policy, "episodes": rows}, indent=1))
        outcomes[kind] = json.loads(path.read_text())["episodes"]

    print(f"\npolicy {args.policy}, base model, {args.episodes} episodes per task, horizon 300\n")
    print("| start | success [95% Wilson] (n) |")
    print("|---|---|")
    for kind, rows in outcomes.items():
        k, n = sum(e["success"] for e in rows), len(rows)
        lo, hi = wilson(k, n)
        print(f"| {kind} | {100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] ({n}) |")
    from seil_core.stats import paired_difference

    for a, b in (("official-nominal", "official"), ("sampled", "sampled-noisy")):
        if a in outcomes and b in outcomes:
            x = np.array([e["success"] for e in outcomes[a]])
            y = np.array([e["success"] for e in outcomes[b]])
            d = paired_difference({0: (x, y)})
            print(
                f"\n{a} minus {b} (the same scenes, arm noise off vs on): {100 * d.mean:+.1f} "
                f"[{100 * d.lo:+.1f}, {100 * d.hi:+.1f}] ({d.n_pairs} pairs; McNemar p {mcnemar_exact(x, y):.2g})"
            )


if __name__ == "__main__":
    main()
