"""SIGKILL a process while it appends episodes, at random moments, and check the store after each kill:
it opens, holds every episode whose append had returned, each equal to what was written, and takes
appends again. Run as a script, this file is the appending child."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import zarr
from conftest import make_episode

from seil_core.store import TrajectoryStore

pytestmark = pytest.mark.slow  # 24 child processes killed one after another: ~70 s

KILLS = 24
_expected: dict[int, object] = {}


def expected(i: int):
    if i not in _expected:
        _expected[i] = make_episode(i)
    return _expected[i]


def child(path: str, log: str) -> None:
    """Append episodes 0, 1, 2, ... forever; after each append returns, record its index durably."""
    store = TrajectoryStore.open(path, "a")
    i = len(store)
    print("ready", flush=True)
    with open(log, "a") as f:
        while True:
            assert store.append(make_episode(i)) == i
            f.write(f"{i}\n")
            f.flush()
            os.fsync(f.fileno())
            i += 1


def check(path: Path, completed: list[int]) -> tuple[int, bool]:
    """The store holds every completed episode, each exactly as written, and at most one more (an
    append that returned just before the kill, not yet logged). Returns its length and whether the
    kill tore an append."""
    store = TrajectoryStore.open(path)
    n, last = len(store), max(completed, default=-1)
    assert last < n <= last + 2, (n, last)
    eps = [expected(i) for i in range(n)]
    for k in ("action", "joint_states", "agentview_rgb"):
        np.testing.assert_array_equal(store.read_key(k), np.concatenate([e.data[k] for e in eps]), err_msg=k)
    np.testing.assert_array_equal(store.first_frames(), np.stack([e.first_frame for e in eps]))
    assert [m.model_dump(exclude={"length"}) for m in store.metas()] == [
        e.meta.model_dump(exclude={"length"}) for e in eps
    ]
    g = zarr.open_group(str(path), mode="r")
    torn = (
        g["meta/episode_ends"].shape[0] > n
        or any(g[f"data/{k}"].shape[0] > store.n_steps for k in store.keys)
        or any(g[f"meta/{k}"].shape[0] > n for k in g["meta"].array_keys())
    )
    return n, torn


def test_sigkill_at_random_moments_loses_no_completed_episode(tmp_path):
    rng = random.Random(20240611)
    path, log = tmp_path / "kill.zarr", tmp_path / "completed.log"
    TrajectoryStore.create(path)
    log.touch()
    torn_kills, t0 = 0, time.monotonic()
    for trial in range(KILLS):
        with open(tmp_path / "child.err", "ab") as err:
            p = subprocess.Popen([sys.executable, __file__, str(path), str(log)], stdout=subprocess.PIPE, stderr=err)
        before = len(log.read_text().split())
        try:
            assert p.stdout.readline() == b"ready\n", (tmp_path / "child.err").read_text()
            # at least one append completes in every trial, however loaded the machine is; then a
            # random moment (mid-append or between appends)
            deadline = time.monotonic() + 120
            while len(log.read_text().split()) == before:
                assert time.monotonic() < deadline and p.poll() is None, (tmp_path / "child.err").read_text()
                time.sleep(0.005)
            time.sleep(rng.uniform(0.02, 0.4))
        finally:
            p.kill()
            p.wait()
            p.stdout.close()
        n, torn = check(path, [int(x) for x in log.read_text().split()])
        torn_kills += torn
        if trial % 2:  # every other time the parent trims; otherwise the next child does
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "trimmed the torn tail ...", expected here
                TrajectoryStore.open(path, "a")
            assert check(path, list(range(n)))[1] is False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = TrajectoryStore.open(path, "a")
    n = len(store)
    store.append(make_episode(n))
    check(path, list(range(n + 1)))
    store.finalize()
    assert TrajectoryStore.open(path).verify()
    assert not list(path.rglob("*.partial"))
    print(f"{KILLS} kills, {torn_kills} mid-append, {n + 1} episodes, {time.monotonic() - t0:.1f} s")
    assert n >= KILLS and torn_kills >= KILLS // 4, (n, torn_kills)


if __name__ == "__main__":
    child(sys.argv[1], sys.argv[2])
