"""E_aug offsets are a function of (task, initial state, seed, E_aug settings) alone, the same in
every process: not of the process's string-hash randomisation (PYTHONHASHSEED), which once decided
which object got which redrawn offset, so that a round's base and EMA evaluations, run by different
worker processes, saw different perturbed scenes for the same seed (issue 15).

The cases are episodes whose first placement is rejected and redrawn for several objects at once;
PYTHONHASHSEED 0 and 2 ordered those objects differently (offsets and tries differed) before the fix.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envs.eaug import EAug
from envs.workers import WorkerPool
from seil_core.actors import ZeroActor
from seil_core.evaluate import evaluate
from seil_core.rollout import policy_episode

SUITE, TASK = "libero_goal", 0  # "open the middle drawer of the cabinet": 4 movable objects
HASH_SEEDS = ("0", "2")
EAUG = EAug(magnitude=0.03)
# (init state, seed): episode 1 of a committed evaluation (eval seed 1) whose base and EMA offsets
# differed; another that needs a multi-object redraw; one accepted at the first try.
CASES = [(1, 6871704), (5, 1005), (0, 1000)]
REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow  # each test starts two simulator processes: ~50-90 s

_CHILD = """
import json, sys
from envs.eaug import EAug
from envs.libero_env import make
suite, task, magnitude, cases = json.loads(sys.argv[1])
env = make(suite, task)
out = {"object_names": env.object_names, "task_objects": env.task_objects, "episodes": []}
for init_state, seed in cases:
    obs = env.reset(init_state, eaug=EAug(magnitude=magnitude), seed=seed)
    info = env.last_reset_info
    out["episodes"].append({"offsets": info["eaug_offsets"], "tries": info["eaug_tries"],
                            "init_state_index": info["init_state_index"], "seed": info["seed"],
                            "obs": {k: v.tolist() for k, v in obs.items()},
                            "state": env.get_state().tolist()})
print("RESULT " + json.dumps(out))
"""


def _perturb_in_subprocesses() -> list[dict]:
    arg = json.dumps([SUITE, TASK, EAUG.magnitude, CASES])
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _CHILD, arg],
            cwd=REPO,
            text=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env={
                **os.environ,
                "PYTHONHASHSEED": h,
                "OMP_NUM_THREADS": "1",
                "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            },
        )
        for h in HASH_SEEDS
    ]  # run side by side
    out = []
    for h, p in zip(HASH_SEEDS, procs):
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, f"PYTHONHASHSEED={h}: {stderr[-3000:]}"
        line = [x for x in stdout.splitlines() if x.startswith("RESULT ")][-1]
        out.append(json.loads(line[len("RESULT ") :]))
    return out


def test_offsets_and_observations_do_not_depend_on_the_process_hash_seed():
    a, b = _perturb_in_subprocesses()
    assert a["object_names"] == b["object_names"] and a["task_objects"] == b["task_objects"]
    assert max(e["tries"] for e in a["episodes"]) >= 2  # the redraw path is exercised
    for (init_state, seed), ea, eb in zip(CASES, a["episodes"], b["episodes"]):
        where = f"init state {init_state} seed {seed}"
        assert (ea["init_state_index"], ea["seed"]) == (eb["init_state_index"], eb["seed"]) == (init_state, seed)
        assert ea["offsets"] == eb["offsets"], where  # per object, bit for bit
        assert list(ea["offsets"]) == a["object_names"], where
        assert ea["tries"] == eb["tries"], where
        assert ea["obs"].keys() == eb["obs"].keys() and "object_states" in ea["obs"]
        for k in ea["obs"]:
            np.testing.assert_array_equal(ea["obs"][k], eb["obs"][k], err_msg=f"{where}: {k}")
        np.testing.assert_array_equal(ea["state"], eb["state"], err_msg=where)
        assert np.abs([v for o in ea["offsets"].values() for v in o]).max() <= EAUG.magnitude


def _starts(result: dict) -> list[tuple]:
    return [
        (e["task_index"], e["episode"], e["init_state_index"], e["seed"], e["eaug_offsets"]) for e in result["episodes"]
    ]


def test_base_and_ema_evaluations_in_different_worker_processes_get_the_same_offsets(monkeypatch):
    """As a round evaluates base and EMA: two evaluations, each with its own worker process (spawned
    with its own hash seed), the same eval seed. Eval seed 1 gives episode 1 the first case above."""
    results = {}
    for h, ema in zip(HASH_SEEDS, (False, True)):
        monkeypatch.setenv("PYTHONHASHSEED", h)  # inherited by the worker spawned on first use
        with WorkerPool(1, policy_episode) as pool:
            kw = dict(tasks=[TASK], episodes=2, horizon=1, pool=pool, ema=ema)
            results[ema] = (evaluate(ZeroActor, SUITE, eaug=EAUG, seed=1, **kw), evaluate(ZeroActor, SUITE, **kw))
    (base, base_official), (ema, ema_official) = results[False], results[True]
    assert not any(e["lost"] for r in (base, ema) for e in r["episodes"])
    assert _starts(base) == _starts(ema)
    assert [s[2:4] for s in _starts(base)] == [(0, base["episodes"][0]["seed"]), (1, 6871704)]
    assert all(s[4] and list(s[4]) == list(base["episodes"][0]["eaug_offsets"]) for s in _starts(base))
    # the official view: the same states, no seed, no offsets
    for r in (base_official, ema_official):
        assert [s[2:] for s in _starts(r)] == [(0, None, {}), (1, None, {})]
