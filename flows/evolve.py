"""SEIL's evolution as Prefect flows: `evolve` runs rounds as subflows until the round limit or
saturation; each `seil-round` is one resumable DAG:

    train-policy (+ EMA) -> evaluate base | evaluate EMA
                         -> evaluate-robustness base | EMA  (with robustness.variants: LIBERO-PRO)
                         -> record base | record EMA   (E_aug, worker processes, side by side)
                         -> select (selector scores, k per task by the scheme) -> merge-pool

Round k trains pi_k on pool_k (round 0: the expert demos), measures SR_k, and, unless it is the last
round, records demonstrations with pi_k and its EMA copy and grows pool_{k+1} (with `grow_pool` off,
the control, pool_{k+1} is pool_k). The selector is trained
once per run on the expert demos. Every artifact lives under `<root>/runs/<name>/`.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml
from prefect import flow, get_run_logger
from prefect.task_runners import ThreadPoolTaskRunner

from flows.caching import Artifact
from flows.stages import StageRun, interrupt_stages_on_exit, run_stage, say, stage_codes, stages_code
from seil_core.artifacts import ArtifactRoot
from seil_core.config import RunConfig
from seil_core.errors import SeilError

MODELS = ("base", "ema")


def saturated(history: list[float], patience: int) -> bool:
    """True when the last `patience` rounds did not beat the best success rate before them."""
    if len(history) <= patience:
        return False
    best_before = max(history[:-patience])
    return max(history[-patience:]) <= best_before


DASK_DAEMON_ENV = "DASK_DISTRIBUTED__WORKER__DAEMON"


def _no_daemon_workers() -> None:
    """Dask workers are daemonic processes by default, and a daemonic process cannot start the
    simulator worker processes a stage needs; this turns that off for workers started from here
    (the env var for their children, the config for the nanny in this process)."""
    os.environ[DASK_DAEMON_ENV] = "False"
    import dask

    dask.config.set({"distributed.worker.daemon": False})


@contextmanager
def dask_cluster(address: str | None = None, local_workers: int = 0) -> Iterator[str | None]:
    """The scheduler address the rounds' stages go to: `address` (a running cluster whose `dask
    worker`s were started with DASK_DISTRIBUTED__WORKER__DAEMON=False, see deploy/README.md), a
    LocalCluster of `local_workers` single-threaded worker processes for the whole run, or None
    (no Dask: the default thread runner)."""
    if address and local_workers:
        raise ValueError("give a Dask scheduler address or a local cluster size, not both")
    if not (address or local_workers):
        yield None
        return
    _no_daemon_workers()
    from distributed import Client, LocalCluster

    if address:
        with Client(address, timeout=30) as client:
            daemonic = {w: d for w, d in client.run(_is_daemon).items() if d}
        if daemonic:
            raise RuntimeError(
                f"Dask workers {sorted(daemonic)} are daemonic and cannot start simulator "
                f"processes: start them with {DASK_DAEMON_ENV}=False"
            )
        yield address
        return
    # The workers report their task runs to this process's API: without PREFECT_API_URL that is the
    # temporary local server (started now if need be), else each worker would start one of its own.
    from prefect.settings import PREFECT_API_URL

    saved = os.environ.get("PREFECT_API_URL")
    if not PREFECT_API_URL.value():
        from prefect.server.api.server import SubprocessASGIServer

        server = SubprocessASGIServer()
        server.start()
        os.environ["PREFECT_API_URL"] = server.api_url
    try:
        with LocalCluster(
            n_workers=local_workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            yield cluster.scheduler_address
    finally:
        if saved is None:
            os.environ.pop("PREFECT_API_URL", None)
        else:
            os.environ["PREFECT_API_URL"] = saved


def _is_daemon() -> bool:
    import multiprocessing

    return multiprocessing.current_process().daemon


def round_task_runner(dask_address: str | None = None):
    """The round flow's task runner: two threads (each stage starts its own worker processes), or
    Dask at `dask_address` (each stage task runs on a Dask worker and starts its processes there)."""
    if not dask_address:
        return ThreadPoolTaskRunner(max_workers=2)
    from prefect_dask import DaskTaskRunner

    return DaskTaskRunner(address=dask_address)


def _stage_record(artifact: Artifact, cached: bool) -> dict[str, Any]:
    """A stage's line in the run summary: cached (its output was found valid: not computed by this
    run), reused (copied from another run) or computed, with its body's start and duration and its
    output's fingerprint. Its paths (output, source of a copy, the info's checkpoint) are
    RecordPaths: summary.json holds them relative to the run folder."""
    recorded = artifact.recorded()
    return {
        "cached": cached,
        "reused_from": recorded["reused_from"],
        "seconds": artifact.seconds,
        "started": artifact.started,
        "info": recorded["info"],
        "path": recorded["path"],
        "fingerprint": artifact.fingerprint,  # the output's content: two runs' copies compare by it
    }


class RootError(SeilError, ValueError):
    """An artifact root that runs cannot live under."""


def run_root(root: str) -> ArtifactRoot:
    """The artifact root of runs and sweeps: a folder, made absolute (manifests and the stage index
    name their paths from it; with several workers it must be the same path on each, a shared
    mount). An object-store URL is refused: stores work under one (seil_core.artifacts), runs not
    yet (the stage index, the manifests beside each output and Prefect's results are local files)."""
    if "://" in root and not root.startswith("file://"):
        raise RootError(
            f"root {root}: runs need a folder (local or a shared mount at the same path on every "
            "worker); object-store roots work for single stores (seil_core.artifacts) but not yet for runs"
        )
    return ArtifactRoot(str(Path(root.removeprefix("file://")).resolve()))


def _result(run: StageRun) -> tuple[Artifact, bool]:
    """The stage's artifact and whether this run did not compute it (`StageRun.found`): the
    summary's `cached`, also when Prefect's record of it was lost to a kill."""
    return run.result(), run.found


@flow(name="seil-round", task_runner=ThreadPoolTaskRunner(max_workers=2), log_prints=True)
def round_flow(
    cfg: RunConfig,
    run_dir: str,
    round_index: int,
    pool: Artifact,
    selector: Artifact | None,
    history: list[float],
    index: str | None = None,
    previous: Artifact | None = None,
) -> dict[str, Any]:
    """One round: train (with `policy.retrain: finetune`, from the `previous` round's policy),
    evaluate, and (unless the run stops here) record, select and merge."""
    with interrupt_stages_on_exit():  # a stop must not wait for the stages running in the threads
        return _round(cfg, run_dir, round_index, pool, selector, history, index, previous)


def _round(
    cfg: RunConfig,
    run_dir: str,
    round_index: int,
    pool: Artifact,
    selector: Artifact | None,
    history: list[float],
    index: str | None,
    previous: Artifact | None,
) -> dict[str, Any]:
    logger = get_run_logger()
    rd = Path(run_dir) / f"round-{round_index:03d}"
    stages: dict[str, dict] = {}

    def note(name: str, artifact: Artifact, cached: bool) -> Artifact:
        stages[name] = _stage_record(artifact, cached)
        logger.info(
            f"round {round_index} {name}: {'cached' if cached else f'{artifact.seconds:.1f} s'} {artifact.info}"
            + (f" (copied from {artifact.reused_from})" if artifact.reused_from else "")
        )
        return artifact

    finetune = cfg.policy.retrain == "finetune"
    policy = note(
        "train-policy",
        *_result(
            run_stage(
                "train-policy",
                cfg,
                rd / "policy",
                label=f"train-policy r{round_index}",
                params={"round": round_index},
                # round 0 has no previous round: its key is the scratch row's, so the rows share it
                inputs={"pool": pool, **({"previous": previous} if finetune and previous is not None else {})},
                index=index,
            )
        ),
    )
    evals = {
        m: run_stage(
            "evaluate",
            cfg,
            rd / f"eval-{m}.json",
            label=f"evaluate-{m} r{round_index}",
            params={"model": m, "round": round_index},
            inputs={"policy": policy},
            index=index,
        )
        for m in MODELS
    }
    views = {m: note(f"evaluate-{m}", *_result(f)).info for m, f in evals.items()}
    sr = {m: v["official"] for m, v in views.items()}
    sr_perturbed = {m: v["perturbed"] for m, v in views.items()} if "perturbed" in views["base"] else None
    results = {m: json.loads(Path(rd / f"eval-{m}.json").read_text()) for m in MODELS}

    def per_task_of(view: str) -> dict[str, dict[str, float]]:
        return {m: {t["task_name"]: t["success_rate"] for t in r[view]["tasks"]} for m, r in results.items()}

    per_task = per_task_of("official")
    per_task_perturbed = per_task_of("perturbed") if sr_perturbed else None
    history = [*history, sr["base"]]
    stop = round_index >= cfg.evolution.rounds or saturated(history, cfg.evolution.patience)
    robustness = _robustness(cfg, rd, round_index, policy, index, note, last=stop)
    next_pool = selected = None
    if not stop and not cfg.evolution.grow_pool:  # the control: the next round retrains the same pool
        next_pool = pool
    elif not stop:
        plan = cfg.rollout.plan(round_index)
        models = [m for m, _ in plan]
        names = {(m, sc): m if models.count(m) == 1 else f"{m}-{sc}" for m, sc in plan}
        records = {
            names[m, sc]: run_stage(
                "record",
                cfg,
                rd / f"rollouts-{names[m, sc]}.zarr",
                label=f"record-{names[m, sc]} r{round_index}",
                params={"model": m, "round": round_index, "scenes": sc},
                inputs={"policy": policy},
                index=index,
            )
            for m, sc in plan
        }
        recorded = {f"rollouts_{n.replace('-', '_')}": note(f"record-{n}", *_result(f)) for n, f in records.items()}
        selected = note(
            "select",
            *_result(
                run_stage(
                    "select",
                    cfg,
                    rd / "selected.zarr",
                    label=f"select r{round_index}",
                    params={"round": round_index},
                    inputs={"selector": selector, **recorded},
                    index=index,
                )
            ),
        )
        next_pool = note(
            "merge-pool",
            *_result(
                run_stage(
                    "merge-pool",
                    cfg,
                    rd / "pool.zarr",
                    label=f"merge-pool r{round_index}",
                    inputs={"pool": pool, "selected": selected},
                    index=index,
                )
            ),
        )
    say(
        f"round {round_index}: success rate base {sr['base']:.1%}  EMA {sr['ema']:.1%}"
        + (
            ""
            if sr_perturbed is None
            else f"  (official states + offsets: base {sr_perturbed['base']:.1%}  EMA {sr_perturbed['ema']:.1%})"
        )
        + ("" if next_pool is None else f"  pool -> {next_pool.info.get('episodes')} episodes")
    )
    if robustness is not None:
        say(f"round {round_index} robustness: {describe_robustness(robustness)}")
        if round_index == 0:  # the same every round; said once, recorded in every measuring round's record
            for variant, why in robustness["robustness_skipped"].items():
                say(f"robustness: {variant} skipped: {why}")
    if selected is not None:
        say(f"round {round_index} harvest: {describe_harvest(selected.info)}")
    return {
        "round": round_index,
        "training": {k: v for k, v in policy.info.items() if k != "checkpoint"},
        "harvest": None if selected is None else {**selected.info, "pool": next_pool.info.get("episodes")},
        "success_rate": sr,
        "success_rate_perturbed": sr_perturbed,
        "per_task": per_task,
        "per_task_perturbed": per_task_perturbed,
        **({} if robustness is None else robustness),
        "pool": next_pool,
        "policy": policy,
        "stopped": stop,
        "stages": stages,
    }


def _robustness(cfg: RunConfig, rd: Path, round_index: int, policy: Artifact, index, note, last: bool) -> dict | None:
    """The round's robustness view (`robustness.variants`), base and EMA side by side: the round
    record's `success_rate_robustness` ({variant: {model: rate}}), `per_task_robustness` and
    `robustness_skipped` ({variant: why}); None when the view is off, or not this round's
    (`robustness.rounds: ends` and neither round 0 nor the `last` one)."""
    if not cfg.robustness.measures(round_index, last):
        return None
    futures = {
        m: run_stage(
            "evaluate-robustness",
            cfg,
            rd / f"robustness-{m}.json",
            label=f"evaluate-robustness-{m} r{round_index}",
            params={"model": m, "round": round_index},
            inputs={"policy": policy},
            index=index,
        )
        for m in MODELS
    }
    infos = {m: note(f"evaluate-robustness-{m}", *_result(f)).info for m, f in futures.items()}
    results = {m: json.loads((rd / f"robustness-{m}.json").read_text()) for m in MODELS}
    variants = list(infos["base"]["variants"])
    return {
        "success_rate_robustness": {v: {m: infos[m]["variants"][v] for m in MODELS} for v in variants},
        "per_task_robustness": {
            v: {m: {t["task_name"]: t["success_rate"] for t in results[m]["variants"][v]["tasks"]} for m in MODELS}
            for v in variants
        },
        "robustness_skipped": infos["base"]["skipped"],
    }


def describe_robustness(record: dict[str, Any]) -> str:
    """A round's robustness view in one line: base and EMA per variant, then the skipped ones."""
    rates = "; ".join(
        f"{v} base {sr['base']:.1%} EMA {sr['ema']:.1%}" for v, sr in record["success_rate_robustness"].items()
    )
    skipped = ", ".join(record["robustness_skipped"])
    return (rates or "no variant scored") + (f"  (skipped: {skipped})" if skipped else "")


@flow(name="seil-evolve", flow_run_name="evolve-{name}", log_prints=True)
def evolve(
    config: RunConfig,
    name: str = "demo",
    root: str = "artifacts",
    dask_address: str | None = None,
    dask_local: int = 0,
) -> dict[str, Any]:
    """A whole SEIL run: expert demos, the selector, then rounds until the limit or saturation.
    With `dask_address` (tcp://HOST:PORT) or `dask_local` (N worker processes) the rounds' stages
    run on a Dask cluster (every worker must see `root`); otherwise in threads here."""
    t0 = time.time()
    artifacts = run_root(root)
    run_dir = Path(artifacts.run_dir(name))
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config.dump(), sort_keys=False))
    # Outputs are shared across runs of this root through its stage index (flows/caching.py).
    index = artifacts.path("stage-index") if artifacts.is_local else None
    with interrupt_stages_on_exit():  # a stop must not wait for the stages running in the threads
        return _evolve(config, name, t0, run_dir, index, dask_address, dask_local)


def describe_harvest(info: dict[str, Any]) -> str:
    """The select stage's info in one line: successes per rollout set, per Fig. 4 category, M_aug's
    disagreement, the selected."""
    sets = ", ".join(f"{name} {v['successes']}/{v['episodes']}" for name, v in info.get("sets", {}).items())
    cats = " ".join(f"{c} {n}" for c, n in info.get("categories", {}).items())
    one = info.get("disagreement")
    return (
        f"successes {sets}"
        + (f"  ({cats})" if cats else "")
        + (f"; exactly one of base/EMA on {one['exactly_one']}/{one['pairs']} starts" if one else "")
        + f"; {info.get('selected', 0)} selected"
    )


def pretrained_digest(path: str | None) -> str | None:
    """The sha256 of the selector's pretrained weights (its stage key holds what the file holds, not
    only its name); a clear error for a file that is not there, before any stage runs."""
    if path is None:
        return None
    import hashlib

    from seil_core.config import ConfigError

    if not Path(path).is_file():
        raise ConfigError(
            f"selector.pretrained_path: {path}: no such file (a torchvision resnet18 state_dict you have; "
            "nothing is downloaded), or null to train the selector's encoder from scratch"
        )
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _evolve(
    config: RunConfig,
    name: str,
    t0: float,
    run_dir: Path,
    index: str | None,
    dask_address: str | None,
    dask_local: int,
) -> dict[str, Any]:
    stages: dict[str, dict] = {}
    # a missing weights file fails now, not after the demos
    pretrained = pretrained_digest(config.selector.pretrained_path) if config.selector.enabled else None
    demos, cached = _result(
        run_stage("expert-demos", config, run_dir / "demos.zarr", label="expert-demos", index=index)
    )
    stages["expert-demos"] = _stage_record(demos, cached)
    selector = None
    if config.selector.enabled and config.evolution.rounds > 0 and config.evolution.grow_pool:
        selector, cached = _result(
            run_stage(
                "train-selector",
                config,
                run_dir / "selector",
                label="train-selector",
                params={"pretrained_sha256": pretrained},
                inputs={"demos": demos},
                index=index,
            )
        )
        stages["train-selector"] = _stage_record(selector, cached)

    pool, previous, history, rounds = demos, None, [], []
    with dask_cluster(dask_address, dask_local) as address:
        for round_index in range(config.evolution.rounds + 1):
            result = round_flow.with_options(
                flow_run_name=f"{name}-round-{round_index:03d}", task_runner=round_task_runner(address)
            )(config, str(run_dir), round_index, pool, selector, history, index, previous)
            rounds.append(result)
            history.append(result["success_rate"]["base"])
            if result["stopped"]:
                break
            pool, previous = result["pool"], result["policy"]

    from seil_core import manifest

    starts = manifest.write(run_dir)
    say(manifest.describe(starts))
    summary = {
        "name": name,
        "run_dir": str(run_dir),
        "initial_states": starts,
        "config": config.dump(),
        "rounds": [{k: v for k, v in r.items() if k not in ("pool", "policy")} for r in rounds],
        "run_stages": stages,
        "started": t0,
        "wall_seconds": time.time() - t0,
        "code": stages_code(),
        "stage_codes": stage_codes(),
        "host": host(),
    }  # the stages' code: a sweep re-runs a run finished by other code (flows.sweep.finished)
    from flows.report import publish

    publish(summary, run_dir)
    return summary


def host() -> dict[str, Any]:
    """The machine that wrote a run's summary: its CPU and torch's kernel choice. Training repeats bit
    for bit on one machine, but the same round-0 training re-made in a later session on a fresh machine
    gave other weights (libero_object 1 shot seed 2: 27 -> 26 of 100; results/README.md), so a stage
    copied from an earlier run can be another machine's draw; this says which machine finished the run."""
    import platform

    import torch

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }
