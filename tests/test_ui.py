"""Browser test of the served Prefect UI: `seil serve` on a free loopback port, one real (tiny)
`seil-demos/demos` run triggered with `prefect deployment run`, then headless Chromium renders the
UI's deployments page and the run's page and the test looks for the deployment and the finished run
in the rendered DOM (the UI is a single-page app: --dump-dom after a virtual-time budget sees it).
And the UI's Retry on a crashed evolve run, through the API call the UI's button makes.

Chromium comes from the project's set-up (scripts/setup.sh installs Debian's chromium)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import yaml
from conftest import prefect_home

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
BIN = Path(sys.executable).parent

pytestmark = [pytest.mark.slow]
needs_chromium = pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} absent (scripts/setup.sh installs Debian's chromium)"
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(predicate, timeout_s: float, what: str, proc: subprocess.Popen, log: Path):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"seil serve exited ({proc.returncode}) while waiting for {what}:\n{log.read_text()[-3000:]}")
        value = predicate()
        if value:
            return value
        time.sleep(0.5)
    pytest.fail(f"timed out waiting for {what}:\n{log.read_text()[-3000:]}")


def _chromium(url: str, profile: Path, *extra: str) -> str:
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=15000",
        *extra,
        url,
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def _text(dom: str) -> str:
    """Visible-ish text of a dumped DOM (tags and scripts stripped, whitespace collapsed)."""
    dom = re.sub(r"<(script|style)\b.*?</\1>", " ", dom, flags=re.S | re.I)
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", dom))


def _serve(tmp_path: Path) -> tuple[subprocess.Popen, int, dict, Path]:
    """`seil serve` on a free loopback port with its own PREFECT_HOME (artifact root tmp/root)."""
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env |= {
        "PREFECT_HOME": prefect_home(tmp_path),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
        "PREFECT_LOGGING_LEVEL": "WARNING",
        "OMP_NUM_THREADS": "1",
    }
    log = tmp_path / "serve.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [str(BIN / "seil"), "serve", "--port", str(port), "--root", str(tmp_path / "root")],
            cwd=REPO,
            env=env,
            stdout=fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    return proc, port, env, log


def _stop(proc: subprocess.Popen) -> None:
    # `seil serve` stops its server child on SIGTERM; then clear anything left in its group.
    proc.terminate()
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(10)


@needs_chromium
@pytest.mark.timeout(240)
def test_served_ui_shows_deployment_and_finished_run(tmp_path):
    t0 = time.monotonic()
    proc, port, env, log = _serve(tmp_path)
    api = f"http://127.0.0.1:{port}/api"
    try:
        _wait_for(lambda: "deployments are being served" in log.read_text(), 120, "the served deployments", proc, log)
        t_served = time.monotonic() - t0

        out = tmp_path / "demos.zarr"
        run = subprocess.run(
            [
                str(BIN / "prefect"),
                "deployment",
                "run",
                "seil-demos/demos",
                "--param",
                "suite=libero_object",
                "--param",
                "shots=1",
                "--param",
                "tasks=[0]",
                "--param",
                "workers=1",
                "--param",
                f"out={out}",
                "--watch",
                "--watch-timeout",
                "150",
            ],
            cwd=REPO,
            env=env | {"PREFECT_API_URL": api},
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert run.returncode == 0 and "Completed" in run.stdout, run.stdout[-3000:] + run.stderr[-3000:]
        run_name = re.search(r"Created flow run '([^']+)'", run.stdout).group(1)
        run_id = re.search(r"UUID: ([0-9a-f-]{36})", run.stdout).group(1)
        assert (out / "zarr.json").exists() or any(out.iterdir())
        t_run = time.monotonic() - t0

        profile = tmp_path / "chromium"
        deployments = _text(_chromium(f"http://127.0.0.1:{port}/deployments", profile, "--dump-dom"))
        assert "seil-demos" in deployments and "demos" in deployments, deployments[:3000]
        assert "seil-evolve" in deployments and "seil-eval" in deployments, deployments[:3000]
        assert "seil-sweep" in deployments, deployments[:3000]

        # The runs list: its count and filters render within the budget (its rows come later).
        runs = _text(_chromium(f"http://127.0.0.1:{port}/runs", profile, "--dump-dom"))
        assert "1 run" in runs and "seil-demos" in runs, runs[:3000]
        t_lists = time.monotonic() - t0

        page = _text(_chromium(f"http://127.0.0.1:{port}/runs/flow-run/{run_id}", profile, "--dump-dom"))
        assert run_name in page and "Completed" in page, page[:3000]

        shot = tmp_path / "run.png"
        _chromium(
            f"http://127.0.0.1:{port}/runs/flow-run/{run_id}", profile, f"--screenshot={shot}", "--window-size=1280,900"
        )
        assert shot.stat().st_size > 10_000
        if os.environ.get("SEIL_UI_SCREENSHOT"):
            shutil.copy(shot, os.environ["SEIL_UI_SCREENSHOT"])
        print(
            f"served after {t_served:.0f} s, run finished after {t_run:.0f} s, lists after {t_lists:.0f} s, "
            f"browser checks done after {time.monotonic() - t0:.0f} s"
        )
    finally:
        _stop(proc)


def _api(api: str, method: str, path: str, body: dict | None = None) -> dict:
    req = urllib.request.Request(
        f"{api}{path}",
        method=method,
        data=None if body is None else json.dumps(body).encode(),
        headers={"Content-Type": "application/json"},
    )
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read() or b"null")


def _processes_of_flow_run(run_id: str) -> list[int]:
    """The flow run's process and its children: the runner starts it with PREFECT__FLOW_RUN_ID set."""
    mark = f"PREFECT__FLOW_RUN_ID={run_id}".encode()
    pids = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and mark in (proc / "environ").read_bytes().split(b"\0"):
                pids.append(int(proc.name))
        except OSError:
            pass
    return pids


@pytest.mark.timeout(600)
def test_ui_retry_of_a_crashed_evolve_resumes_from_its_finished_stages(tmp_path):
    """The UI's Retry on a crashed SEIL run: the served evolve deployment is triggered, its process
    killed during round 0's rollouts (the run goes Crashed), then the flow run is set to the state the
    UI's Retry button sets (Scheduled "AwaitingRetry", not forced: the UI bundle's retryFlowRun). The
    serving process runs it again, and the stages that had finished come back cached."""
    from conftest import TINY_RUN

    from seil_core.config import RunConfig

    proc, port, env, log = _serve(tmp_path)
    api = f"http://127.0.0.1:{port}/api"
    cfg = RunConfig.model_validate(yaml.safe_load(TINY_RUN))
    params = {"config": json.loads(cfg.model_dump_json()), "name": "retried"}
    r0 = tmp_path / "root" / "runs" / "retried" / "round-000"
    try:
        _wait_for(lambda: "deployments are being served" in log.read_text(), 120, "the served deployments", proc, log)
        run = subprocess.run(
            [str(BIN / "prefect"), "deployment", "run", "seil-evolve/evolve", "--params", json.dumps(params)],
            cwd=REPO,
            env=env | {"PREFECT_API_URL": api},
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        run_id = re.search(r"UUID: ([0-9a-f-]{36})", run.stdout).group(1)

        def state() -> dict:
            return _api(api, "GET", f"/flow_runs/{run_id}")["state"]

        # Kill the run's processes once round 0 has evaluated both models (its rollouts come next).
        _wait_for(
            lambda: (r0 / "eval-base.json.stage.json").exists() and (r0 / "eval-ema.json.stage.json").exists(),
            300,
            "round 0's evaluations",
            proc,
            log,
        )
        assert not (r0 / "selected.zarr.stage.json").exists()
        pids = _wait_for(lambda: _processes_of_flow_run(run_id), 30, "the flow run's process", proc, log)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        crashed = _wait_for(lambda: (s := state())["type"] in ("CRASHED", "FAILED") and s, 120, "the crash", proc, log)
        assert not (tmp_path / "root" / "runs" / "retried" / "summary.json").exists()

        # The UI's Retry (prefect/server/ui: retryFlowRun -> set_state, force false)
        answer = _api(
            api,
            "POST",
            f"/flow_runs/{run_id}/set_state",
            {"state": {"type": "SCHEDULED", "name": "AwaitingRetry", "message": "Retry from the UI"}, "force": False},
        )
        assert answer["status"] == "ACCEPT", (crashed, answer)
        done = _wait_for(
            lambda: (s := state())["type"] in ("COMPLETED", "FAILED", "CRASHED") and s,
            400,
            "the retried run",
            proc,
            log,
        )
        assert done["type"] == "COMPLETED", done
        summary = json.loads((tmp_path / "root" / "runs" / "retried" / "summary.json").read_text())
        r0_stages = summary["rounds"][0]["stages"]
        for name in ("train-policy", "evaluate-base", "evaluate-ema"):
            assert r0_stages[name]["cached"], (name, r0_stages[name])
        assert summary["run_stages"]["expert-demos"]["cached"]
        assert not r0_stages["select"]["cached"] and not summary["rounds"][1]["stages"]["train-policy"]["cached"]
        assert _api(api, "GET", f"/flow_runs/{run_id}")["run_count"] >= 2
    finally:
        _stop(proc)
