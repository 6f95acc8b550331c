"""`seil serve`: a Prefect server on 127.0.0.1 plus the SEIL deployments, so runs can be triggered,
retried and scheduled from the UI.

Deployments (flow/deployment):
  seil-evolve/evolve   a SEIL evolution; the parameter form is RunConfig (defaults: configs/demo.yaml)
  seil-eval/eval       evaluate a checkpoint on a suite (LIBERO protocol)
  seil-demos/demos     scripted-expert demos into a store

The process serving them runs each triggered flow run in a subprocess (Prefect's `serve`), so a
crashed run never takes the server down, and a UI "Retry" resumes from the cached stages.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from prefect import flow

from seil_core.config import RunConfig

REPO = Path(__file__).resolve().parents[1]


@flow(name="seil-eval", log_prints=True)
def eval_flow(
    policy: str,
    suite: str = "libero_object",
    ema: bool = False,
    tasks: list[int] | None = None,
    episodes: int = 50,
    eaug_magnitude: float = 0.0,
    workers: int = 2,
    out: str | None = None,
    env_batch: int = 8,
) -> dict:
    """Success rate of a checkpoint on a suite's official initial states (optionally E_aug-perturbed);
    `env_batch` episodes per worker stepped side by side (seil_core.rollout.ENV_BATCH)."""
    from envs.eaug import EAug
    from seil_core.evaluate import evaluate, write_results

    result = evaluate(
        policy,
        suite,
        ema=ema,
        tasks=tasks,
        episodes=episodes,
        eaug=EAug(magnitude=eaug_magnitude) if eaug_magnitude > 0 else None,
        workers=workers,
        env_batch=env_batch,
    )
    if out:
        write_results(result, out)
    print(f"{suite}: mean success rate {100 * result['mean_success_rate']:.1f}%")
    return {
        "mean_success_rate": result["mean_success_rate"],
        "tasks": {t["task_name"]: t["success_rate"] for t in result["tasks"]},
    }


@flow(name="seil-demos", log_prints=True)
def demos_flow(
    suite: str = "libero_object",
    shots: int = 1,
    out: str = "artifacts/demos/libero_object-1shot",
    tasks: list[int] | None = None,
    obs: str = "state",
    workers: int = 2,
) -> dict:
    """N successful scripted-expert demos per task into a trajectory store."""
    from seil_core.demos import generate_demos

    store = generate_demos(suite, shots, out, tasks=tasks, obs=obs, workers=workers, overwrite=True, progress=print)
    return {"episodes": len(store), "steps": store.n_steps, "path": out}


def wait_healthy(api_url: str, timeout_s: float = 120.0, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"prefect server exited with code {proc.returncode} before it was healthy")
        try:
            with urllib.request.urlopen(f"{api_url}/health", timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.5)
    raise RuntimeError(f"prefect server at {api_url} not healthy after {timeout_s:.0f} s")


def port_free(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket() as s:
        return s.connect_ex((host, port)) != 0


def start_server(port: int, log_path: Path) -> subprocess.Popen:
    """`prefect server start` on 127.0.0.1:port in a child process (its log in `log_path`)."""
    if not port_free(port):
        # Otherwise the health check would pass against whatever already listens there.
        raise RuntimeError(f"port {port} on 127.0.0.1 is in use (another Prefect server?); pick another with --port")
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log = open(log_path, "ab")
    prefect_bin = Path(sys.executable).with_name("prefect")
    proc = subprocess.Popen(
        [str(prefect_bin), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=os.environ.copy(),
    )
    wait_healthy(f"http://127.0.0.1:{port}/api", proc=proc)
    return proc


def deployments(default_config: RunConfig, cron: str | None = None, root: str = "artifacts"):
    """The deployments (evolve, sweep, eval, demos); `cron` schedules the evolve deployment (e.g.
    nightly); `root` is the evolve and sweep deployments' default artifact root (made absolute: runs
    start in their own process)."""
    from prefect.schedules import Cron

    from flows.evolve import evolve
    from flows.sweep import sweep

    if "://" not in root:
        root = str(Path(root).resolve())
    evolve_params = {"config": default_config.dump(), "name": "ui-demo", "root": root}
    return [
        evolve.to_deployment(
            name="evolve",
            parameters=evolve_params,
            schedules=[Cron(cron)] if cron else None,
            description="A SEIL evolution (Prefect form: the run config).",
        ),
        sweep.to_deployment(
            name="sweep",
            parameters={
                "config_path": str(Path(__file__).resolve().parents[1] / "configs" / "sweeps" / "cpu-table1.yaml"),
                "root": root,
            },
            description="A sweep of evolve runs (a config from configs/sweeps/).",
        ),
        eval_flow.to_deployment(name="eval", description="Evaluate a checkpoint (LIBERO protocol)."),
        demos_flow.to_deployment(name="demos", description="Scripted-expert demos into a store."),
    ]
