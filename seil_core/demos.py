"""`seil demos`: N successful scripted-expert demos per task, from distinct initial states.

Where the demos start (`starts`):
- 'sampled' (the default): fresh placements LIBERO's sampler draws from the task's BDDL regions
  (envs/placements.py), never an official initial state, so an evaluation on the official states
  does not score replay. Placement i of a task has the seed `placement_seed(seed, 'demos', task, i)`:
  the run's seed chooses the demo set.
- 'official': the official initial states 0, 1, ... (the old protocol; evaluation on the
  official states then includes the demos' own scenes).
For each task, starts are tried in order, in waves of as many as are still needed; a wave's
successes are accepted in start order, so the demos chosen do not depend on the number of workers
or on which worker finished first. Episodes are appended to a store built
beside the output as they are accepted and the store is moved into place once every task has its N.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.eaug import EAug
from envs.suites import SIM_MODES, get_task, list_tasks
from envs.workers import Job, Result, WorkerPool
from seil_core.errors import SeilError


@dataclass(frozen=True)
class DemoSpec:
    """What one expert episode records (the payload of its Job)."""

    first_frame_size: int = 128


STARTS = ("sampled", "official")
_PURPOSE = {"demos": 0, "rollouts": 1}


def placement_seed(seed: int, purpose: str, task: int, index: int, *parts: int) -> int:
    """The seed of fresh placement `index` of `task` for `purpose` ('demos' or 'rollouts') in a
    run seeded `seed`: distinct purposes, tasks and indices draw distinct scenes."""
    return int(np.random.SeedSequence([seed, 7, _PURPOSE[purpose], task, index, *parts]).generate_state(1)[0] >> 1)


def start_record(reset_info: dict) -> dict:
    """Where an episode started, from the env's `last_reset_info`: init_source, placement_seed,
    start_digest (the store keeps them in each episode's `extra`, the run manifest lists them)."""
    return {k: reset_info.get(k) for k in ("init_source", "placement_seed", "start_digest")}


def expert_episode(env, job: Job) -> dict:
    """Worker-side: one expert episode, returned as arrays ready for the store."""
    from envs.experts import run_expert_episode

    spec: DemoSpec = job.payload
    observations, actions, success, info = run_expert_episode(
        env, job.init_state, eaug=job.eaug, seed=job.seed, stop_on_success=False, placement=job.placement
    )
    first_frame = None
    if success and observations:
        # The selector's input is the scene at the first recorded step; resets are deterministic,
        # so resetting with the same arguments reproduces it.
        env.reset(
            init_state=job.init_state,
            placement=job.placement,
            **({"eaug": job.eaug, "seed": job.seed} if job.eaug else {}),
        )
        first_frame = env.first_frame(spec.first_frame_size)
    data = episode_data(observations, actions) if success and observations else {}
    return {
        "success": success,
        "data": data,
        "first_frame": first_frame,
        "info": info,
        "reset_info": dict(env.last_reset_info),
    }


def episode_data(observations, actions) -> dict[str, np.ndarray]:
    """Per-step observations (observations[t] seen before actions[t]) and actions as the store's
    arrays, actions float32; shared by expert demos and recorded rollouts."""
    data = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    data["action"] = np.asarray(actions, dtype=np.float32).reshape(-1, 7)
    return data


def _failure(info: dict) -> str:
    if info.get("failure_reason"):
        return info["failure_reason"]
    if info.get("expert_finished"):
        return f"expert finished after {info.get('steps')} steps without success"
    return f"no success within {info.get('steps')} steps"


class DemoError(SeilError, RuntimeError):
    """Not enough successful expert demos for a task (the message names the task and how many), or
    an expert episode raised: a failed run, not bad input."""

    exit_code = 1


def generate_demos(
    suite: str,
    shots: int,
    out: str | Path,
    *,
    tasks: Sequence[int | str] | None = None,
    obs: str = "state",
    image_size: int = 128,
    first_frame_size: int = 128,
    eaug: EAug | None = None,
    seed: int = 0,
    workers: int = 2,
    max_init_states: int | None = None,
    starts: str = "sampled",
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
    on_episode: Callable[[int, int, bool], None] | None = None,
    sim: str = "fast",
):
    """Write `shots` successful expert demos per task of `suite` to the store at `out`.

    `progress(message)`: a line per expert episode tried, after its wave; `on_episode(done, total,
    success)`: as each episode finishes (done and total count every wave so far); `sim`: the physics
    stepping, 'fast' or 'exact' (envs/fast_sim.py), recorded on every episode; `starts`: 'sampled'
    or 'official' (module docstring); `max_init_states`: the most starts tried per task (None:
    the task's 50 official states, or 50 placements)."""
    from seil_core.store import Episode, EpisodeMeta, TrajectoryStore, atomic_output

    if shots < 1:
        raise ValueError(f"shots must be >= 1, got {shots}")
    if sim not in SIM_MODES:
        raise ValueError(f"sim must be one of {', '.join(SIM_MODES)} (envs/fast_sim.py), got {sim!r}")
    if starts not in STARTS:
        raise ValueError(f"starts must be one of {', '.join(STARTS)}, got {starts!r}")
    specs = [get_task(suite, t) for t in tasks] if tasks else list_tasks(suite)
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out}: already exists (pass --overwrite to replace it)")
    limit = {s.index: min(max_init_states or s.n_init_states, s.n_init_states) for s in specs}
    payload = DemoSpec(first_frame_size=first_frame_size)
    accepted = {s.index: 0 for s in specs}
    next_state = {s.index: 0 for s in specs}
    tried = {s.index: 0 for s in specs}
    by_index = {s.index: s for s in specs}

    def wave() -> list[Job]:
        jobs = []
        for s in specs:
            need = shots - accepted[s.index]
            for _ in range(max(0, min(need, limit[s.index] - next_state[s.index]))):
                i = next_state[s.index]
                next_state[s.index] += 1
                sampled = starts == "sampled"
                jobs.append(
                    Job(
                        suite=suite,
                        task=s.index,
                        init_state=None if sampled else i,
                        placement=placement_seed(seed, "demos", s.index, i) if sampled else None,
                        eaug=eaug,
                        seed=seed * 1000 + i if eaug else None,
                        obs=obs,
                        image_size=image_size,
                        sim=sim,
                        payload=payload,
                        job_id=(s.index, i),
                    )
                )
        return jobs

    with atomic_output(out) as tmp, WorkerPool(workers, expert_episode) as pool:
        store = TrajectoryStore.create(tmp, overwrite=True)
        ran = 0  # expert episodes of the earlier waves
        while jobs := wave():
            hook = (
                None
                if on_episode is None
                else (
                    lambda done, total, r, ran=ran: on_episode(
                        ran + done, ran + total, bool(r.ok and r.value["success"])
                    )
                )
            )
            results: list[Result] = list(pool.map(jobs, progress=hook))
            ran += len(results)
            for r in sorted(results, key=lambda r: r.job_id):
                task_index, init_state = r.job_id
                spec = by_index[task_index]
                tried[task_index] += 1
                if not r.ok and "Traceback" in r.error:
                    # A bug in the expert or env, not a failed demo: trying 49 more states won't help.
                    raise DemoError(f"expert episode {spec.name} init state {init_state} raised:\n{r.error}")
                ok = r.ok and r.value["success"] and accepted[task_index] < shots
                if progress:
                    why = "" if ok else (r.error.strip().splitlines()[-1] if not r.ok else _failure(r.value["info"]))
                    where = f"placement {init_state}" if starts == "sampled" else f"init {init_state}"
                    progress(f"{spec.name} {where}: {'ok' if ok else 'failed: ' + str(why)}")
                if not ok:
                    continue
                v = r.value
                meta = EpisodeMeta(
                    task_index=task_index,
                    task_name=spec.name,
                    instruction=spec.instruction,
                    source="expert",
                    round=0,
                    init_state_index=init_state if starts == "official" else -1,
                    eaug_offsets=v["reset_info"].get("eaug_offsets") or {},
                    seed=r.job.seed,
                    success=True,
                    extra={
                        "suite": suite,
                        "origin": "scripted-expert",
                        "obs_mode": obs,
                        "sim": sim,
                        "start_index": init_state,
                        **start_record(v["reset_info"]),
                    },
                )
                store.append(Episode(data=v["data"], meta=meta, first_frame=v["first_frame"]))
                accepted[task_index] += 1
        short = {by_index[t].name: (n, tried[t]) for t, n in accepted.items() if n < shots}
        if short:
            what = "placements" if starts == "sampled" else "initial states"
            detail = ", ".join(f"{name}: {n}/{shots} from {k} {what}" for name, (n, k) in short.items())
            raise DemoError(f"not enough successful expert demos ({detail}); nothing written to {out}")
        store.finalize()
    return TrajectoryStore.open(out)
