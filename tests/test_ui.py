"""Browser test of the served Prefect UI: `seil serve` on a free loopback port, one real (tiny)
`seil-demos/demos` run triggered with `prefect deployment run`, then headless Chromium renders the
UI's deployments page and the run's page and the test looks for the deployment and the finished run
in the rendered DOM (the UI is a single-page app: --dump-dom after a virtual-time budget sees it).

Chromium comes from the project's set-up (scripts/setup.sh installs Debian's chromium)."""
from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
BIN = Path(sys.executable).parent

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240),
              pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                 reason=f"{CHROMIUM} absent (scripts/setup.sh installs Debian's chromium)")]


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
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--virtual-time-budget=15000",
           *extra, url]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def _text(dom: str) -> str:
    """Visible-ish text of a dumped DOM (tags and scripts stripped, whitespace collapsed)."""
    dom = re.sub(r"<(script|style)\b.*?</\1>", " ", dom, flags=re.S | re.I)
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", dom))


def test_served_ui_shows_deployment_and_finished_run(tmp_path):
    t0 = time.monotonic()
    port = _free_port()
    api = f"http://127.0.0.1:{port}/api"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env |= {"PREFECT_HOME": str(tmp_path / "prefect"), "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
            "PREFECT_LOGGING_LEVEL": "WARNING", "OMP_NUM_THREADS": "1"}
    log = tmp_path / "serve.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen([str(BIN / "seil"), "serve", "--port", str(port), "--root", str(tmp_path / "root")],
                                cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        _wait_for(lambda: "deployments are being served" in log.read_text(), 120, "the served deployments", proc, log)
        t_served = time.monotonic() - t0

        out = tmp_path / "demos.zarr"
        run = subprocess.run(
            [str(BIN / "prefect"), "deployment", "run", "seil-demos/demos", "--param", "suite=libero_object",
             "--param", "shots=1", "--param", "tasks=[0]", "--param", "workers=1", "--param", f"out={out}",
             "--watch", "--watch-timeout", "150"],
            cwd=REPO, env=env | {"PREFECT_API_URL": api}, capture_output=True, text=True, timeout=180)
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
        _chromium(f"http://127.0.0.1:{port}/runs/flow-run/{run_id}", profile, f"--screenshot={shot}",
                  "--window-size=1280,900")
        assert shot.stat().st_size > 10_000
        if os.environ.get("SEIL_UI_SCREENSHOT"):
            shutil.copy(shot, os.environ["SEIL_UI_SCREENSHOT"])
        print(f"served after {t_served:.0f} s, run finished after {t_run:.0f} s, lists after {t_lists:.0f} s, "
              f"browser checks done after {time.monotonic() - t0:.0f} s")
    finally:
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
