"""Shared test helpers: small deterministic episodes (the content is a function of the index).

Plain functions, no pytest import: the kill test's child process imports this module too."""

from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

# Tests that start Prefect's temporary API do so on a loaded machine (see scripts/env.sh).
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "600")
# As the CLI (flows/cli.py prefect_env): Prefect logs WARNING and up. Flows run in the test process
# start Prefect's temporary server, whose INFO "Stopping temporary server" line comes at exit,
# after pytest has closed the stream it captured ("--- Logging error ---" after the summary).
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
# Compiled scenes (envs/model_cache.py): one folder for every test of a session and the processes
# they start (a scene compiles once per session, ~3-6 s), never the user's own cache unless
# SEIL_MODEL_CACHE names it; removed when the session ends.
_SESSION_MODELS: str | None = None
if "SEIL_MODEL_CACHE" not in os.environ:
    os.environ["SEIL_MODEL_CACHE"] = _SESSION_MODELS = tempfile.mkdtemp(prefix="seil-test-models-")


from seil_core.store import Episode, EpisodeMeta  # noqa: E402  (after the environment above)


def pytest_sessionfinish(session, exitstatus):
    for folder in (_SESSION_MODELS, _PREFECT_TEMPLATE[0]):
        if folder:
            shutil.rmtree(folder, ignore_errors=True)


_PREFECT_TEMPLATE: list[str | None] = [None]


def prefect_home(tmp_path) -> str:
    """A fresh PREFECT_HOME for one test (`tmp_path/prefect`), holding a copy of a database that is
    already migrated: Prefect's temporary server migrates an empty SQLite database on its first
    start, which costs every test 5-25 s (more on a loaded machine). The template is made once per
    session, by Prefect's own `prefect server database upgrade`."""
    import subprocess
    import sys

    if _PREFECT_TEMPLATE[0] is None:
        template = tempfile.mkdtemp(prefix="seil-test-prefect-")
        env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
        env |= {"PREFECT_HOME": template, "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1"}
        subprocess.run(
            [sys.executable, "-m", "prefect", "server", "database", "upgrade", "-y"],
            env=env,
            check=True,
            capture_output=True,
            timeout=600,
        )
        _PREFECT_TEMPLATE[0] = template
    home = os.path.join(str(tmp_path), "prefect")
    shutil.copytree(_PREFECT_TEMPLATE[0], home)
    return home


def make_episode(i: int, *, T: int | None = None, img: int = 16, frame: bool = True) -> Episode:
    """Episode `i`: same index, same arrays and metadata, every time (also in another process)."""
    rng = np.random.default_rng(i)
    T = T if T is not None else 5 + (i * 7) % 41
    data = {
        "action": rng.uniform(-1, 1, (T, 7)).astype(np.float32),
        "joint_states": rng.normal(size=(T, 7)).astype(np.float32),
        "agentview_rgb": rng.integers(0, 256, (T, img, img, 3), dtype=np.uint8),
    }
    meta = EpisodeMeta(
        task_index=i % 3,
        task_name=f"task-{i % 3}",
        instruction=f"do task {i % 3}",
        source=("expert", "base", "ema")[i % 3],
        round=i % 2,
        init_state_index=i % 5,
        seed=i,
        success=i % 4 != 0,
        failure_reason="" if i % 4 else "timeout",
        eaug_offsets={"bowl": [0.01 * (i % 3), -0.02]},
        extra={"i": i},
    )
    return Episode(data=data, meta=meta, first_frame=data["agentview_rgb"][0].copy() if frame else None)


def assert_same_episode(got: Episode, want: Episode) -> None:
    assert sorted(got.data) == sorted(want.data)
    for k in want.data:
        np.testing.assert_array_equal(got.data[k], want.data[k], err_msg=k)
        assert got.data[k].dtype == want.data[k].dtype
    if want.first_frame is None:
        assert got.first_frame is None
    else:
        np.testing.assert_array_equal(got.first_frame, want.first_frame)
    skip = {"length", "provenance", "confidence"}
    assert got.meta.model_dump(exclude=skip) == want.meta.model_dump(exclude=skip)
    assert got.meta.length == len(want.data["action"])


# A run small enough for a test: 2 tasks, 20 training steps, 1 round, 30-step episodes.
TINY_RUN = """\
suite: libero_object
tasks: [0, 1]
horizon: 30
workers: 2
demos: {shots: 1}
policy: {train_steps: 20}
evolution: {rounds: 1}
rollout: {per_model: 2}
selector: {epochs: 1}
selection: {k: 2}
eval: {episodes: 1}
"""
