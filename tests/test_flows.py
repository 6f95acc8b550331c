"""The round DAG resumes: SIGKILL mid-stage, re-run, only unfinished stages run; a stale artifact
re-runs its producer and what follows instead of being served from the cache."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import TINY_RUN as TINY
from conftest import prefect_home

from seil_core.store import Episode, EpisodeMeta, TrajectoryStore

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _evolve(tmp_path, env, **popen):
    cmd = [
        str(Path(sys.executable).with_name("seil")),
        "evolve",
        "--config",
        str(tmp_path / "tiny.yaml"),
        "--name",
        "tiny",
        "--root",
        str(tmp_path / "art"),
    ]
    return subprocess.Popen(
        cmd,
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        # SIGINT as a terminal's shell leaves it: pytest-xdist's workers ignore it, and Python then
        # installs no KeyboardInterrupt handler in the children they start
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        **popen,
    )


def _cached(run_dir: Path) -> dict[str, bool]:
    summary = json.loads((run_dir / "summary.json").read_text())
    out = {name: s["cached"] for name, s in summary["run_stages"].items()}
    for r in summary["rounds"]:
        out |= {f"r{r['round']}:{name}": s["cached"] for name, s in r["stages"].items()}
    return out


def _assert_starts_disjoint(run_dir: Path) -> None:
    """The run's manifest lists every start: demos and rollouts from fresh placements, evaluation
    from official states, and none of the first two is one of the last (by the start's digest)."""
    manifest = json.loads((run_dir / "init_states.json").read_text())
    demos = [e for rows in manifest["demos"].values() for e in rows]
    rollouts = [e for rows in manifest["rollouts"].values() for e in rows]
    evals = [e for rows in manifest["evaluation"].values() for e in rows]
    assert demos and rollouts and evals, manifest.keys()
    assert {e["init_source"] for e in demos + rollouts} == {"sampled"}
    assert {e["init_source"] for e in evals} == {"official"}
    train = {e["start_digest"] for e in demos + rollouts}
    assert None not in train and train.isdisjoint(e["start_digest"] for e in evals)
    assert manifest["check"]["disjoint"] is True and manifest["check"]["overlaps"] == []
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["initial_states"]["disjoint"] is True
    # which machine finished the run (float results can differ across CPUs)
    import torch

    assert summary["host"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert summary["host"]["cpu"] and summary["host"]["torch"] == torch.__version__


def test_kill_resume_and_stale_artifact(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY)
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    run_dir = tmp_path / "art" / "runs" / "tiny"
    r0 = run_dir / "round-000"

    # 1. Kill the whole process group while round 0 records rollouts (after its evaluations).
    proc = _evolve(tmp_path, env)
    deadline = time.monotonic() + 600
    while not ((r0 / "eval-base.json.stage.json").exists() and (r0 / "eval-ema.json.stage.json").exists()):
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "round 0 evaluations never finished"
        time.sleep(0.2)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (r0 / "selected.zarr.stage.json").exists()

    # 2. The same command again: what finished comes back cached, the rest runs.
    out, _ = _evolve(tmp_path, env).communicate(timeout=900)
    assert "round 1: SR base" in out, out
    cached = _cached(run_dir)
    for stage in ("expert-demos", "train-selector", "r0:train-policy", "r0:evaluate-base", "r0:evaluate-ema"):
        assert cached[stage], (stage, cached)
    for stage in ("r0:select", "r0:merge-pool", "r1:train-policy", "r1:evaluate-base"):
        assert not cached[stage], (stage, cached)
    _assert_starts_disjoint(run_dir)

    # 3. Overwrite round 0's selected demos with a foreign store (as another run writing to the
    #    same path would): the cache must not serve it. select re-runs and restores its artifact;
    #    merge-pool then sees the right input (identical bytes: cached, else it re-runs).
    selected = r0 / "selected.zarr"
    original = TrajectoryStore.open(selected).fingerprint
    fake = TrajectoryStore.create(selected, overwrite=True)
    src = TrajectoryStore.open(run_dir / "demos.zarr")
    ep = src.episode(0)
    fake.append(
        Episode(
            data=ep.data,
            first_frame=ep.first_frame,
            meta=EpisodeMeta(**{**ep.meta.model_dump(), "source": "base", "round": 0}),
        )
    )
    fake_fp = fake.finalize()
    out, _ = _evolve(tmp_path, env).communicate(timeout=900)
    assert "round 1: SR base" in out, out
    cached = _cached(run_dir)
    for stage in ("expert-demos", "r0:train-policy", "r0:record-base", "r0:record-ema"):
        assert cached[stage], (stage, cached)
    assert not cached["r0:select"], cached
    restored = TrajectoryStore.open(selected)
    assert restored.fingerprint != fake_fp and restored.verify()
    if restored.fingerprint != original:
        assert not cached["r0:merge-pool"], cached

    # 4. Delete round 1's policy: it is retrained, and its evaluations re-run on the new file.
    import shutil

    shutil.rmtree(run_dir / "round-001" / "policy")
    out, _ = _evolve(tmp_path, env).communicate(timeout=900)
    cached = _cached(run_dir)
    assert not cached["r1:train-policy"] and cached["r0:merge-pool"], cached

    # 5. Prefect's records lost (as when a kill lands between a stage's manifest and Prefect's
    #    result): every output is still valid, so nothing is recomputed, and the summary says cached.
    before = json.loads((run_dir / "summary.json").read_text())
    shutil.rmtree(Path(env["PREFECT_HOME"]) / "storage")
    out, _ = _evolve(tmp_path, env).communicate(timeout=900)
    cached = _cached(run_dir)
    assert all(cached.values()), cached
    after = json.loads((run_dir / "summary.json").read_text())
    for r_before, r_after in zip(before["rounds"], after["rounds"], strict=True):
        for name, s in r_after["stages"].items():
            assert s["started"] == r_before["stages"][name]["started"], (name, s, r_before["stages"][name])


def test_control_retrains_the_unchanged_pool_with_the_next_seed(tmp_path):
    """grow_pool off (the control row): no round records, selects or merges; round 1 trains on the
    expert demos again, with its own training seed, and is evaluated like any round."""
    (tmp_path / "tiny.yaml").write_text(
        TINY.replace("evolution: {rounds: 1}", "evolution: {rounds: 1, grow_pool: false}")
    )
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    proc = _evolve(tmp_path, env)
    out, _ = proc.communicate(timeout=900)
    assert proc.returncode == 0, out
    run_dir = tmp_path / "art" / "runs" / "tiny"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert list(summary["run_stages"]) == ["expert-demos"]  # no selector: nothing is selected
    assert [sorted(r["stages"]) for r in summary["rounds"]] == [
        ["evaluate-base", "evaluate-ema", "train-policy"]
    ] * 2, summary["rounds"]
    assert "round 0:" in out and "pool -> 2 episodes" in out, out  # the 2 expert demos, unchanged
    assert not list(run_dir.glob("round-*/rollouts-*")) and not list(run_dir.glob("round-*/pool.zarr"))
    weights = [sorted((run_dir / f"round-{k:03d}" / "policy").rglob("*.pt")) for k in (0, 1)]
    assert weights[0] and weights[1]
    assert weights[0][0].read_bytes() != weights[1][0].read_bytes()  # seed + 1: another policy


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _servers_of(pid: int) -> list[int]:
    """The Prefect API servers (uvicorn) that process `pid` started: its children running one."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (entry / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and b"uvicorn" in cmd and b"prefect.server" in cmd:
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead: it only waits for its parent to reap it
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"


def _kill_leftovers(pgid: int, servers: list[int]) -> None:
    """What a failed test would leave running: the run's process group and its servers."""
    if _group_alive(pgid):
        os.killpg(pgid, signal.SIGKILL)
    for s in servers:
        if _alive(s):
            os.kill(s, signal.SIGKILL)


@pytest.mark.parametrize(
    "how",
    [
        # `kill PID`: the command exits with 143; the next run resumes as after a crash
        (signal.SIGTERM, "process", 143),
        # a terminal's Ctrl-C: SIGINT to the whole group. The server used to be in that group: it
        # died at once and the run retried its reports to it for minutes (README, known bug, before)
        (signal.SIGINT, "group", 130),
        (signal.SIGTERM, "group", 143),
    ],
    ids=["kill", "ctrl-c", "group-sigterm"],
)
def test_a_signal_stops_the_run_and_its_prefect_server(tmp_path, how):
    """A signal mid-stage: the command exits within 60 s with 128 + the signal and leaves nothing
    running, neither in its process group nor Prefect's temporary server (in a group of its own,
    so that the group's signal reaches the command only)."""
    sig, target, code = how
    (tmp_path / "tiny.yaml").write_text(TINY)
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    env.pop("PREFECT_API_URL", None)
    policy = tmp_path / "art" / "runs" / "tiny" / "round-000" / "policy.stage.json"
    proc = _evolve(tmp_path, env)
    deadline = time.monotonic() + 600
    while not policy.exists():
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "round 0's policy never finished"
        time.sleep(0.2)
    servers = _servers_of(proc.pid)
    try:
        (os.killpg if target == "group" else os.kill)(proc.pid, sig)
        start = time.monotonic()
        rc = proc.wait(120)
        took = time.monotonic() - start
        deadline = time.monotonic() + 30
        while (_group_alive(proc.pid) or any(map(_alive, servers))) and time.monotonic() < deadline:
            time.sleep(0.5)
        left = _group_alive(proc.pid)
        servers_left = [s for s in servers if _alive(s)]
    finally:
        _kill_leftovers(proc.pid, servers)
    out = proc.stdout.read()
    assert len(servers) == 1, f"the run's Prefect servers: {servers}"
    assert rc == code and took < 60, f"exit {rc} after {took:.0f} s\n{out}"
    assert not left, "processes of the stopped run were still running 30 s after it exited"
    assert not servers_left, f"its Prefect server {servers_left} was still running 30 s after it exited"
    if target == "process":
        out, _ = _evolve(tmp_path, env).communicate(timeout=900)
        assert "round 1: SR base" in out, out
        assert _cached(tmp_path / "art" / "runs" / "tiny")["r0:train-policy"]


def test_sigkill_takes_the_prefect_server_with_it(tmp_path):
    """SIGKILL to the command (no Python unwinds): its Prefect server, in a group of its own, still
    stops (the kernel signals it when its parent dies: flows.cli._die_with_parent)."""
    (tmp_path / "tiny.yaml").write_text(TINY)
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    env.pop("PREFECT_API_URL", None)
    proc = _evolve(tmp_path, env)
    deadline = time.monotonic() + 600
    while not (servers := _servers_of(proc.pid)):
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "no Prefect server started"
        time.sleep(0.2)
    try:
        proc.kill()
        proc.wait(30)
        deadline = time.monotonic() + 30
        while any(map(_alive, servers)) and time.monotonic() < deadline:
            time.sleep(0.5)
        left = [s for s in servers if _alive(s)]
    finally:
        _kill_leftovers(proc.pid, servers)
    assert not left, f"the Prefect server {left} outlived its SIGKILLed command by 30 s"


STUCK_EVALUATIONS = """\
import sys, time
sys.path.insert(0, sys.argv[3])
from flows.cli import exit_on_sigterm, prefect_env

prefect_env(sys.argv[2])
exit_on_sigterm()
import dataclasses
import flows.stages as stages
from envs.workers import Job, WorkerPool
from stuck import sleeper

def stuck(cfg, out, policy, model, round):  # base: a worker job that never ends; EMA: a Python loop
    if model == "base":
        with WorkerPool(1, sleeper) as pool:
            pool.run([Job(suite=None)])
    while True:
        time.sleep(0.05)

stages.STAGES["evaluate"] = dataclasses.replace(stages.STAGES["evaluate"], body=stuck)
from flows.evolve import evolve
from seil_core.config import RunConfig
evolve(RunConfig.from_yaml(sys.argv[1]), name="tiny", root=sys.argv[2])
"""


def test_sigterm_interrupts_the_stages_running_side_by_side(tmp_path):
    """SIGTERM while the base and EMA evaluations run in the round's two threads (one waiting on a
    worker process, one in Python): both are interrupted, the command exits with 143 in seconds and
    leaves no worker behind. Before, the process waited for both stages to finish."""
    (tmp_path / "tiny.yaml").write_text(TINY)
    (tmp_path / "stuck.py").write_text("import time\n\ndef sleeper(env, job):\n    time.sleep(3600)\n")
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    proc = subprocess.Popen(
        [sys.executable, "-c", STUCK_EVALUATIONS, str(tmp_path / "tiny.yaml"), str(tmp_path / "art"), str(tmp_path)],
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    seen, lines = set(), []
    try:
        for line in proc.stdout:  # the evolve's progress lines, until both evaluations have started
            lines.append(line)
            seen |= {m for m in ("evaluate-base r0: started", "evaluate-ema r0: started") if m in line}
            if len(seen) == 2:
                break
        assert len(seen) == 2, "".join(lines)
        time.sleep(3)  # the base evaluation's worker is up and running its job
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(60)
        deadline = time.monotonic() + 30
        while _group_alive(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.5)
        left = _group_alive(proc.pid)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 143, "".join(lines) + proc.stdout.read()
    assert not left, "a worker or server of the stopped run was still running 30 s after it exited"


def test_a_round_with_the_mix_all_fine_tuning_and_scaled_steps(tmp_path):
    """rollout.mix 'all' records three sets (base and EMA on the default scenes, EMA under E_aug);
    the round's summary holds the harvest (sets, Fig. 4 categories, disagreement) and the training
    (scaled steps, M_aug's action distance); round 1 fine-tunes round 0's policy; the selected
    episodes carry their category and the run's report shows the harvest columns."""
    text = TINY.replace(
        "policy: {train_steps: 20}",
        "policy: {train_steps: 20, steps_per_episode: 4, max_train_steps: 40, retrain: finetune}",
    ).replace("rollout: {per_model: 2}", "rollout: {per_model: 2, mix: all}")
    (tmp_path / "tiny.yaml").write_text(text)
    env = {**os.environ, "PREFECT_HOME": prefect_home(tmp_path), "PREFECT_LOGGING_LEVEL": "WARNING"}
    proc = _evolve(tmp_path, env)
    out, _ = proc.communicate(timeout=900)
    assert proc.returncode == 0, out
    run_dir = tmp_path / "art" / "runs" / "tiny"
    summary = json.loads((run_dir / "summary.json").read_text())
    r0, r1 = summary["rounds"]
    assert {"record-base", "record-ema-default", "record-ema-eaug"} <= set(r0["stages"]), r0["stages"]
    harvest = r0["harvest"]
    assert set(harvest["sets"]) == {"base-default", "ema-default", "ema-eaug"}
    assert all(v["episodes"] == 4 for v in harvest["sets"].values())  # 2 tasks x 2 per set
    wins = {k: v["successes"] for k, v in harvest["sets"].items()}
    cats = harvest["categories"]
    assert cats.get("P1", 0) + cats.get("P2", 0) == wins["base-default"]
    assert cats.get("P3", 0) + cats.get("P4", 0) == wins["ema-default"] and cats.get("P5", 0) == wins["ema-eaug"]
    assert cats.get("P2", 0) == cats.get("P3", 0)
    assert harvest["disagreement"]["scenes"] == "default/default" and harvest["disagreement"]["pairs"] == 4
    assert harvest["pool"] == 2 + harvest["selected"]
    assert "round 0 harvest: successes base-default " in out and "exactly one of base/EMA on " in out, out
    selected = TrajectoryStore.open(run_dir / "round-000" / "selected.zarr").metas()
    assert all(m.extra["category"] in (None, "P1", "P2", "P3", "P4", "P5") for m in selected)
    assert r0["training"]["steps"] == 20 and not r0["training"]["finetuned"]  # max(20, 4 x 2)
    assert r1["training"]["steps"] == min(40, max(20, 4 * harvest["pool"])) and r1["training"]["finetuned"]
    assert r0["training"]["ema_action_distance"] >= 0
    from seil_core.policy import read_checkpoint

    init = read_checkpoint(run_dir / "round-001" / "policy" / "checkpoint-latest.pt")["init_from"]
    assert init["checkpoint"].startswith(str(run_dir / "round-000" / "policy")), init
    from flows.report import report

    per_round = report(run_dir, tmp_path / "report").split("## Per round")[1]
    assert "M_aug exactly one (%)" in per_round and "/4, default/default)" in per_round
    # round 0 has nothing to fine-tune: a from-scratch run of the same config shares its round 0
    (tmp_path / "scratch.yaml").write_text(
        text.replace("retrain: finetune", "retrain: scratch").replace("rounds: 1", "rounds: 0")
    )
    cmd = [*proc.args[:3], str(tmp_path / "scratch.yaml"), "--name", "scratch", *proc.args[6:]]
    done = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    (s0,) = json.loads((tmp_path / "art" / "runs" / "scratch" / "summary.json").read_text())["rounds"]
    assert s0["stages"]["train-policy"]["reused_from"] == "../tiny/round-000/policy", s0["stages"]
