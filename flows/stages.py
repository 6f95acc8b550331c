"""The stages of a SEIL round as Prefect tasks: each wraps one `seil_core`/`envs` function from
artifact paths to an artifact path, and never passes arrays.

Every stage body is a plain function `body(cfg, out, **inputs) -> Artifact info`; `run_stage`
computes the stage's cache key, checks the artifact already at its output path, and submits the
Prefect task (refreshing Prefect's cache when that artifact is not exactly what the key promises).
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import hashlib
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefect import task
from prefect.futures import PrefectFuture

from flows import progress as _reporting
from flows.caching import (
    Artifact,
    Kind,
    StageKeyPolicy,
    code_closure,
    code_hash,
    copy_artifact,
    find_reusable,
    make_artifact,
    manifest_path,
    record_output,
    stage_key,
    valid_output,
    write_manifest,
)
from seil_core.artifacts import write_json
from seil_core.config import RunConfig


# ----------------------------------------------------------------------------- stage bodies
def demos_body(cfg: RunConfig, out: str) -> dict:
    """Round 0's pool: the user's demo store (copied, so the run owns it) or scripted experts'."""
    from seil_core.store import open_finished, write_subset

    if cfg.demos.store:
        src = open_finished(cfg.demos.store)
        indices = [
            i
            for i, m in enumerate(src.metas())
            if m.source == "expert" and m.success and (cfg.tasks is None or m.task_index in cfg.tasks)
        ]
        if not indices:
            raise ValueError(f"{cfg.demos.store}: no successful expert episodes for tasks {cfg.tasks or 'all'}")
        store = write_subset(src, indices, out)
    else:
        from seil_core.demos import generate_demos

        store = generate_demos(
            cfg.suite,
            cfg.demos.shots,
            out,
            tasks=cfg.tasks,
            obs=cfg.obs,
            seed=cfg.seed,
            workers=cfg.workers,
            starts=cfg.demos.starts,
            overwrite=True,
            on_episode=_progress("expert episodes"),
            sim=cfg.sim,
        )
    return {"episodes": len(store)}


def train_body(cfg: RunConfig, out: str, pool: Artifact, round: int, previous: Artifact | None = None) -> dict:
    """pi_k on the pool: from scratch, or (`policy.retrain: finetune`) from the `previous` round's
    weights; its steps fixed or scaled with the pool (`PolicySection.steps_for`). Also measures how
    far apart the base and EMA models act on the pool (M_aug's action distance)."""
    from seil_core.ema import checkpoint_action_distance
    from seil_core.store import open_finished
    from seil_core.train import train

    episodes = len(open_finished(pool.path))
    steps = cfg.policy.steps_for(episodes)
    ckpt = train(
        pool.path,
        out,
        preset=cfg.policy.preset,
        steps=steps,
        seed=cfg.seed + round,
        resume=True,
        progress=_progress("steps") or False,
        overrides={"obs_mode": cfg.obs, **cfg.policy.overrides()},
        threads=None if cfg.workers > 2 else 1,
        init_from=_checkpoint(previous) if previous is not None else None,
    )
    return {
        "checkpoint": str(ckpt),
        "pool_episodes": episodes,
        "steps": read_step(ckpt),
        "finetuned": previous is not None,
        "ema_action_distance": round_sr(checkpoint_action_distance(ckpt, pool.path)),
    }


def read_step(checkpoint: str | Path) -> int:
    from seil_core.policy import read_checkpoint

    return int(read_checkpoint(checkpoint)["step"])


def record_body(cfg: RunConfig, out: str, policy: Artifact, model: str, round: int, scenes: str) -> dict:
    """One rollout set of the round's plan (`RolloutSection.plan`): `model` on the round's start
    scenes as they are (`scenes` 'default') or under E_aug ('eaug')."""
    from envs.eaug import EAug
    from seil_core.rollout import record_rollouts

    store = record_rollouts(
        _checkpoint(policy),
        cfg.suite,
        ema=model == "ema",
        tasks=cfg.tasks,
        episodes=cfg.rollout.per_model,
        eaug=EAug(magnitude=cfg.rollout.eaug_magnitude) if scenes == "eaug" else None,
        round=round,
        workers=_side_by_side_workers(cfg) if cfg.rollout.maug else cfg.workers,
        seed=cfg.seed * 1000 + round * 10 + (model == "ema"),
        # the same start scenes for every model and set; E_aug's offsets differ (their seeds do)
        starts=cfg.rollout.starts,
        placement_seed=cfg.seed * 1000 + round * 10,
        out=out,
        horizon=cfg.horizon,
        overwrite=True,
        progress=_progress("episodes"),
        sim=cfg.sim,
        env_batch=cfg.env_batch,
    )
    metas = store.metas()
    return {"episodes": len(metas), "successes": sum(m.success for m in metas)}


def selector_body(cfg: RunConfig, out: str, demos: Artifact, pretrained_sha256: str | None = None) -> dict:
    """The selector on the expert demos (less `selector.holdout_per_task` per task, on which its
    accuracy is measured); `pretrained_sha256` keys the pretrained encoder's file content."""
    from seil_core.selector import SelectorConfig, describe, train_selector

    config = SelectorConfig(
        variant=cfg.selector.variant,
        epochs=cfg.selector.epochs,
        seed=cfg.seed,
        holdout_per_task=cfg.selector.holdout_per_task,
        pretrained_path=cfg.selector.pretrained_path,
    )
    train_selector(demos.path, out, config)
    summary = describe(out)
    return {
        "train_accuracy": summary["train_accuracy"],
        "val_accuracy": summary["val_accuracy"],
        "val_episodes": summary["val_episodes"],
    }


def select_body(cfg: RunConfig, out: str, round: int, selector: Artifact | None, **rollouts: Artifact) -> dict:
    """Recorded demos (successes of every rollout store) -> scored -> k per task by the scheme.
    Without the selector every success is kept. Every kept episode records its Fig. 4 category
    (`seil_core.selection.categories`); the info holds the round's harvest (`seil_core.selection.harvest`)
    and the selector's accuracy on the recorded successes, which it never trained on."""
    from seil_core.selection import categories, harvest
    from seil_core.store import concat, open_finished, write_subset

    stores = [open_finished(a.path) for _, a in sorted(rollouts.items())]
    work = Path(out).parent / f".{Path(out).name}.work"
    work.mkdir(parents=True, exist_ok=True)
    rd = concat(stores, work / "recorded.zarr") if len(stores) > 1 else stores[0]
    metas = rd.metas()
    category = categories(metas)
    info: dict[str, Any] = {}
    if selector is None:
        keep = [i for i, m in enumerate(metas) if m.success]
        store = write_subset(rd, keep, out, extra=[{**metas[i].extra, "category": category[i]} for i in keep])
    else:
        from seil_core.selection import select
        from seil_core.selector import score

        scored = score(selector.path, rd.path, work / "scored.zarr")
        wins = [m for m in scored.metas() if m.success]
        if wins:
            right = sum(m.extra["selector_task"] == m.task_name for m in wins)
            info["selector_accuracy"] = {
                "correct": right,
                "episodes": len(wins),
                "accuracy": round_sr(right / len(wins)),
            }
        store = select(
            scored.path,
            out,
            k=cfg.selection.k,
            scheme=cfg.selection.scheme,
            seed=cfg.seed + round,
            labels=[{"category": c} for c in category],
        )
    selected = store.metas()
    shutil.rmtree(work, ignore_errors=True)
    return {"selected": len(store), **harvest(metas, selected), **info}


def merge_body(cfg: RunConfig, out: str, pool: Artifact, selected: Artifact) -> dict:
    from seil_core.pool import merge

    store = merge(pool.path, selected.path, out)
    return {"episodes": len(store)}


def eval_body(cfg: RunConfig, out: str, policy: Artifact, model: str, round: int) -> dict:
    """LIBERO's protocol on the official initial states; with `eval.eaug_magnitude` also the
    robustness view (official states plus offsets)."""
    from envs.eaug import EAug
    from seil_core.evaluate import evaluate

    views = {"official": None}
    if cfg.eval.eaug_magnitude > 0:
        views["perturbed"] = EAug(magnitude=cfg.eval.eaug_magnitude)
    result = {
        view: evaluate(
            _checkpoint(policy),
            cfg.suite,
            ema=model == "ema",
            tasks=cfg.tasks,
            episodes=cfg.eval.episodes,
            eaug=eaug,
            workers=_side_by_side_workers(cfg),
            seed=cfg.seed,
            horizon=cfg.horizon,
            progress=_progress("episodes", view if len(views) > 1 else ""),
            sim=cfg.sim,
            env_batch=cfg.env_batch,
        )
        for view, eaug in views.items()
    }
    write_json(out, result)
    return {view: round_sr(r["mean_success_rate"]) for view, r in result.items()}


def robustness_body(cfg: RunConfig, out: str, policy: Artifact, model: str, round: int) -> dict:
    """The robustness view (`robustness.variants`): LIBERO's protocol on each LIBERO-PRO variant's
    own initial states; a variant the suite lacks or the policy cannot be scored on is skipped,
    with the reason in the output and the info."""
    from seil_core.robustness import evaluate_variants

    result = evaluate_variants(
        _checkpoint(policy),
        cfg.suite,
        cfg.robustness.variants,
        ema=model == "ema",
        tasks=cfg.tasks,
        episodes=cfg.robustness.episodes,
        workers=_side_by_side_workers(cfg),
        seed=cfg.seed,
        horizon=cfg.horizon,
        progress=lambda variant: _progress("episodes", variant),
        sim=cfg.sim,
    )
    write_json(out, result)
    return {
        "variants": {v: round_sr(r["mean_success_rate"]) for v, r in result["variants"].items()},
        "skipped": result["skipped"],
    }


def round_sr(x: float) -> float:
    return float(f"{x:.4f}")


def _checkpoint(policy: Artifact) -> str:
    return policy.info.get("checkpoint") or str(Path(policy.path) / "checkpoint-latest.pt")


def _side_by_side_workers(cfg: RunConfig) -> int:
    # Base and EMA stages run at the same time, each with its own worker processes (without M_aug
    # only the base model records, with all of them).
    return max(1, cfg.workers // 2)


# The running stage's reporters (flows.progress.StageProgress), set by stage_task for its body.
_PROGRESS: contextvars.ContextVar = contextvars.ContextVar("seil_stage_progress", default=None)


@contextlib.contextmanager
def _stage_progress(label: str):
    """The running stage's reporters, for `_progress`, while its body runs. A module-level function
    that stage_task calls rather than touching `_PROGRESS` itself: a stage task shipped to a Dask
    worker is pickled by value with the globals it names, and a ContextVar cannot be pickled."""
    reporters = _reporting.StageProgress(label)
    token = _PROGRESS.set(reporters)
    try:
        yield reporters
    finally:
        _PROGRESS.reset(token)
        reporters.close()


def _progress(unit: str, what: str = ""):
    """The progress hook of a core call in the running stage: done/total (and successes, or the
    loss) on the terminal line, the stage task's progress artifact and its log (flows/progress.py);
    None outside a stage task. Reached through a context variable, not an import, so the reporting
    code is no part of any stage key: it changes what a user sees, never what a stage computes."""
    stage = _PROGRESS.get()
    return None if stage is None else stage.callback(unit, what)


@dataclass(frozen=True)
class Stage:
    """One stage: its body, the kind of artifact it makes and the parts of the RunConfig it uses:
    top-level `scope` fields (suite, tasks, obs, seed, horizon, sim, env_batch) and whole `sections`, whose dumps
    (less their scheduling fields, `Section.key_dump`) go into its cache key. `workers` is in no key:
    it says how many processes compute a stage, never what it computes.

    Its cache key's code part is derived from the code, not listed here: `code` hashes the body's
    source, the helpers of flows/stages.py it names (recursively) and every project module it
    imports directly or transitively (`modules`, found by static analysis of the source files, see
    `flows.caching.code_closure`)."""

    name: str
    kind: Kind
    body: Callable[..., dict]
    scope: tuple[str, ...]  # top-level RunConfig fields it uses
    sections: tuple[str, ...]  # RunConfig sections it uses

    def config_key(self, cfg: RunConfig) -> dict[str, Any]:
        """The config part of the stage's cache key."""
        return {f: getattr(cfg, f) for f in self.scope} | {s: getattr(cfg, s).key_dump() for s in self.sections}

    @property
    def modules(self) -> tuple[str, ...]:
        """The project modules whose whole source is part of the stage's code (derived)."""
        return code_closure(self.body).modules

    @property
    def code(self) -> str:
        """The code part of the stage's cache key."""
        return code_hash(self.body)


_SIM = ("suite", "tasks", "seed", "horizon", "sim")  # what a stage that steps the simulator also depends on
# ... and one whose policy episodes a worker steps side by side (results differ at float precision)
_BATCHED_SIM = (*_SIM, "env_batch")
STAGES = {
    s.name: s
    for s in [
        Stage("expert-demos", "store", demos_body, ("suite", "tasks", "obs", "seed", "sim"), ("demos",)),
        Stage("train-policy", "checkpoint", train_body, ("obs", "seed"), ("policy",)),
        Stage("record", "store", record_body, _BATCHED_SIM, ("rollout",)),
        Stage("train-selector", "selector", selector_body, ("seed",), ("selector",)),
        # Whether the selector scores is its input (an artifact or None), already in the key.
        Stage("select", "store", select_body, ("seed",), ("selection",)),
        Stage("merge-pool", "store", merge_body, (), ()),
        Stage("evaluate", "json", eval_body, _BATCHED_SIM, ("eval",)),
        Stage("evaluate-robustness", "json", robustness_body, _SIM, ("robustness",)),
    ]
}


def stages_code() -> str:
    """One hash of the code of every stage (the code parts of all stage keys): a run finished by
    other code is not this code's run."""
    return hashlib.sha256("".join(f"{n}\0{s.code}\0" for n, s in sorted(STAGES.items())).encode()).hexdigest()[:16]


def stage_codes() -> dict[str, str]:
    """Each stage's code part, by stage name: what a run summary records, so that a stage added
    later (which the run's config did not use) does not make the run another code's run, while a
    changed or removed one does (`flows.sweep.finished`)."""
    return {n: s.code for n, s in sorted(STAGES.items())}


@task(cache_policy=StageKeyPolicy(), persist_result=True)
def stage_task(
    stage_name: str,
    key: str,
    cfg: RunConfig,
    out: str,
    params: dict,
    inputs: dict[str, Artifact | None],
    index: str | None = None,
    label: str = "",
) -> Artifact:
    """One stage run. Prefect caches it on `key`; the body re-checks the output artifact first, so a
    stage whose artifact survived a crash is not recomputed even without Prefect's record. With an
    `index` (the root's stage index), an output another run made with the same key is copied."""
    stage = STAGES[stage_name]
    done = valid_output(out, key)
    if done is not None:
        return done
    _clear_stale(Path(out), key)
    started, t0 = time.time(), time.perf_counter()
    src = find_reusable(index, key, out) if index else None
    if src is not None:
        artifact = copy_artifact(src, out, started, time.perf_counter() - t0)
        say(f"{label or stage_name}: copied from {src.path} (same stage key)")
    else:
        say(f"{label or stage_name}: started")
        _RUNNING[threading.get_ident()] = label or stage_name
        try:
            with _stage_progress(label or stage_name):
                info = stage.body(cfg, out, **params, **inputs)
        finally:
            _RUNNING.pop(threading.get_ident(), None)
        artifact = make_artifact(stage.kind, out, started, time.perf_counter() - t0, **info)
        say(f"{label or stage_name}: done in {artifact.seconds:.0f} s" + (f" {info}" if info else ""))
    write_manifest(artifact, key)
    if index:
        record_output(index, key, out)
    _pending(Path(out)).unlink(missing_ok=True)
    return artifact


_RUNNING: dict[int, str] = {}  # thread id -> label of every stage body running in this process


class StageInterrupted(BaseException):
    """Raised inside a stage body's thread by `interrupt_stages` (the process is stopping). A
    BaseException, as KeyboardInterrupt: Prefect records the stage as crashed, never retries it."""


def interrupt_stages() -> list[str]:
    """Stop every stage body running in another thread of this process: each gets StageInterrupted
    at its next Python bytecode (a training step, a worker pool's poll), unwinds like a crash
    (its partial output stays for the next run to resume or clear) and frees its thread. Without
    this, Ctrl-C or SIGTERM stops the flow's thread only, and the process waits for the stages
    running beside it to finish (minutes for a training or an evaluation). Returns their labels."""
    me = threading.get_ident()
    stopped = []
    for tid, label in list(_RUNNING.items()):
        if (
            tid != me
            and ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), ctypes.py_object(StageInterrupted)) == 1
        ):
            stopped.append(label)
    return stopped


@contextlib.contextmanager
def interrupt_stages_on_exit():
    """Around a flow body that waits for stages in other threads: when Ctrl-C or a stop signal
    (Prefect turns SIGTERM into its TerminationSignal, a BaseException) unwinds it, interrupt those
    stages before the task runner waits for its threads to end."""
    try:
        yield
    except BaseException as e:
        if not isinstance(e, Exception):
            interrupt_stages()
        raise


def say(message: str) -> None:
    """A line on the console (stdout, above a live progress line) and, inside a flow or task run, an
    INFO record of the run's log: the Prefect UI's Logs tab shows what the terminal shows. Not
    `print`: inside a flow with log_prints that becomes an INFO log record, which the CLI keeps off
    the console (flows/cli.py prefect_env: the console handler logs WARNING and up)."""
    _reporting.say(message)


def _pending(out: Path) -> Path:
    return out.parent / f"{out.name}.stage.pending"


def _clear_stale(out: Path, key: str) -> None:
    """Before a stage body runs: keep a partial output of this very stage run (same key: a killed
    training resumes from its checkpoint), remove anything else at the output path (another
    config's or input's output would be resumed from or mixed in)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    pending = _pending(out)
    same = pending.exists() and pending.read_text() == key
    manifest_path(out).unlink(missing_ok=True)
    if out.exists() and not same:
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    pending.write_text(key)


@dataclass
class StageRun:
    """A submitted stage: its Prefect future and whether its output was already there, valid for
    its key, when it was submitted (`found`). A found stage is not recomputed: Prefect answers
    `Cached`, or, when the run that wrote the output was killed before Prefect recorded its result,
    the task runs and its body returns the output as it is. So `found`, not Prefect's state name,
    says whether this run computed it."""

    future: PrefectFuture
    found: bool

    def result(self) -> Artifact:
        return self.future.result()

    @property
    def state(self):
        return self.future.state


def run_stage(
    stage_name: str,
    cfg: RunConfig,
    out: str | Path,
    *,
    label: str,
    params: dict | None = None,
    inputs: dict[str, Artifact | None] | None = None,
    result_storage: Path | None = None,
    index: str | Path | None = None,
) -> StageRun:
    """Submit one stage (`StageRun`: its future, and `found` when its output was already valid and
    so is not recomputed). `index`: the artifact root's stage index, to reuse other runs' outputs
    of the same key."""
    stage = STAGES[stage_name]
    params = params or {}
    inputs = inputs or {}
    config = stage.config_key(cfg) | {"params": params}
    key = stage_key(stage_name, stage.code, config, inputs)
    found = valid_output(out, key) is not None
    options: dict[str, Any] = {"name": stage_name, "task_run_name": label, "refresh_cache": not found}
    if result_storage is not None:
        options["result_storage"] = result_storage
    future = stage_task.with_options(**options).submit(
        stage_name, key, cfg, str(out), params, inputs, None if index is None else str(index), label
    )
    return StageRun(future, found)
