"""One round's rollouts on a local Dask cluster: the two record stages (base and EMA, side by side)
run as Prefect tasks under a DaskTaskRunner on a LocalCluster of two single-threaded, non-daemonic
worker processes, each stage starting its own simulator worker process there. Both rollout stores
must come out with the expected episodes and stage manifests."""

from __future__ import annotations

import os
import time

import pytest
from prefect import flow

from flows.caching import make_artifact, manifest_path
from flows.evolve import dask_cluster, round_task_runner
from flows.stages import run_stage
from seil_core.config import RunConfig
from seil_core.rollout import record_rollouts
from seil_core.store import TrajectoryStore
from seil_core.train import train

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]

TINY = dict(
    n_layer=1,
    n_head=2,
    n_embd=32,
    repr_dim=32,
    lang_hidden=32,
    lang_dim=16,
    batch_size=8,
    lang_encoder="learned",
    checkpoint_every=10,
    log_every=5,
)


def test_record_stages_on_local_dask_cluster(tmp_path):
    t0 = time.monotonic()
    # A tiny policy: 3 steps on one scripted-expert episode of task 0.
    demos = record_rollouts("expert", "libero_object", tasks=[0], episodes=1, workers=1, out=tmp_path / "demos.zarr")
    ckpt = train(demos.path, tmp_path / "policy", steps=3, overrides=TINY, progress=False)
    policy = make_artifact("checkpoint", tmp_path / "policy", time.time(), 0.0, checkpoint=str(ckpt))
    t_policy = time.monotonic() - t0

    # workers=2: each of the two side-by-side stages gets one simulator process of its own.
    cfg = RunConfig(
        suite="libero_object", tasks=[0], horizon=20, workers=2, rollout={"per_model": 2}, selector={"enabled": False}
    )
    rd = tmp_path / "round-000"

    with dask_cluster(None, local_workers=2) as address:
        assert os.environ["DASK_DISTRIBUTED__WORKER__DAEMON"] == "False"

        @flow(name="dask-rollouts", task_runner=round_task_runner(address))
        def rollouts() -> dict:
            futures = {
                m: run_stage(
                    "record",
                    cfg,
                    rd / f"rollouts-{m}.zarr",
                    label=f"record-{m} r0",
                    params={"model": m, "round": 0, "scenes": "eaug"},
                    inputs={"policy": policy},
                )
                for m in ("base", "ema")
            }
            return {m: f.result() for m, f in futures.items()}

        from distributed import Client

        recorded = rollouts()
        with Client(address) as client:
            prefixes = client.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.task_prefixes))
            workers = client.run(lambda: os.getpid())
    assert len(workers) == 2
    assert any("record" in p or "stage" in p for p in prefixes), prefixes  # the stages ran on Dask

    for model in ("base", "ema"):
        out = rd / f"rollouts-{model}.zarr"
        art = recorded[model]
        assert art.path == str(out) and art.info["episodes"] == 2, art
        assert manifest_path(out).exists()
        store = TrajectoryStore.open(out)
        assert store.verify() and len(store) == 2
        metas = store.metas()
        assert {m.source for m in metas} == {model}
        assert {m.task_index for m in metas} == {0}
        assert all(m.length <= 20 for m in metas)
    print(f"policy after {t_policy:.0f} s, Dask rollouts done after {time.monotonic() - t0:.0f} s")
