"""Progress of long stages (flows/progress.py): the terminal line (rewritten in place on a TTY, a
few lines elsewhere), and in the Prefect UI the stage's progress artifact and the run's logs."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import prefect_home

from flows.progress import Progress, StageProgress, say

REPO = Path(__file__).resolve().parents[1]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


class _Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(autouse=True)
def wide_terminal(monkeypatch):
    """The live line is cut to the terminal's width (shutil.get_terminal_size, which reads COLUMNS
    first): these tests' lines fit a 200-column one, whatever terminal pytest runs in."""
    monkeypatch.setenv("COLUMNS", "200")


def _progress(label, total, stream, clock, **kw) -> Progress:
    timed = type("TimedProgress", (Progress,), {"clock": staticmethod(clock)})
    return timed(label, total, stream=stream, prefect=False, **kw)


def test_tty_one_line_rewritten_in_place_then_a_last_line():
    out, clock = _Tty(), _Clock()
    p = _progress("evaluate-base r0", 4, out, clock)
    for i in range(1, 5):
        clock.t += 1
        p.episode(i, 4, i != 2)
    text = out.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n"), repr(text)  # only the last line ends one
    assert text.count("\r") >= 3, repr(text)
    assert "evaluate-base r0: 1/4 episodes, 1 successes (100%)" in text
    assert "evaluate-base r0: 3/4 episodes, 2 successes (67%)" in text
    assert text.splitlines()[-1].endswith("evaluate-base r0: 4/4 episodes, 3 successes (75%) in 4 s")


def test_tty_side_by_side_stages_share_the_live_line_and_say_goes_above_it():
    out, clock = _Tty(), _Clock()
    base, ema = _progress("evaluate-base r0", 2, out, clock), _progress("evaluate-ema r0", 2, out, clock)
    clock.t += 1
    base.episode(1, 2, True)
    ema.episode(1, 2, False)
    assert (
        "evaluate-base r0: 1/2 episodes, 1 successes (100%) | evaluate-ema r0: 1/2 episodes, 0 successes (0%)"
        in out.getvalue()
    )
    say("record-base r0: started", stream=out)
    after = out.getvalue().rsplit("record-base r0: started\n", 1)[1]
    assert after.startswith("evaluate-base r0: 1/2"), repr(after)  # the live line drawn again below it
    base.close(), ema.close()
    assert out.getvalue().count("\n") == 3  # say's line and one last line per stage


def test_not_a_tty_a_line_per_10_percent_at_most_every_10_s_and_the_last():
    out, clock = io.StringIO(), _Clock()
    p = _progress("record-ema r1", 100, out, clock)
    for i in range(1, 101):  # an episode a second: a line every 10 episodes
        clock.t += 1
        p.episode(i, 100, True)
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert len(lines) == 10, lines
    assert lines[0].endswith("record-ema r1: 10/100 episodes, 10 successes (100%)")
    assert lines[-1].endswith("record-ema r1: 100/100 episodes, 100 successes (100%) in 100 s")

    out, clock = io.StringIO(), _Clock()
    p = _progress("evaluate-ema r0", 24, out, clock)
    for i in range(1, 25):  # fast episodes, all in under 10 s: 10 % each 2.4 episodes, but at most a line per 10 s
        clock.t += 0.4
        p.episode(i, 24, False)
    assert len(out.getvalue().splitlines()) == 1  # the last one only: never a line per episode

    out, clock = io.StringIO(), _Clock()
    p = _progress("train-policy r0", 2000, out, clock, unit="steps")
    for step in range(50, 451, 50):  # slow, 2.5 % a call every 20 s: a line once 30 s went by
        clock.t += 20
        p.step(step, 2000, 0.5 / step)
    lines = out.getvalue().splitlines()
    assert [ln.split(" ", 1)[1] for ln in lines] == [
        f"train-policy r0: {s}/2000 steps, loss {0.5 / s:.4f}" for s in (100, 200, 300, 400)
    ], lines


def test_a_loop_past_its_total_comes_back_and_a_stage_closes_what_is_left():
    out, clock = io.StringIO(), _Clock()
    p = _progress("expert-demos", 2, out, clock, unit="expert episodes")
    p.episode(1, 2, True)
    p.episode(2, 2, False)  # the first wave's end: its last line
    p.episode(3, 3, True)  # a second wave for the failed task
    lines = out.getvalue().splitlines()
    assert [ln.split(" ", 1)[1] for ln in lines] == [
        "expert-demos: 2/2 expert episodes, 1 successes (50%) in 0 s",
        "expert-demos: 3/3 expert episodes, 2 successes (67%) in 0 s",
    ]
    p.episode(4, 4, True)
    p.close()
    p.episode(5, 5, True)  # after close: nothing
    assert len(out.getvalue().splitlines()) == 3

    out = _Tty()
    stage = StageProgress("evaluate-base r0", stream=out)
    hook = stage.callback("episodes", "official")
    hook(1, 4, True)  # the stage fails here: closing it ends its line
    stage.close()
    assert out.getvalue().endswith("evaluate-base r0 (official): 1/4 episodes, 1 successes (100%) in 0 s\n")
    train = stage.callback("steps")
    train(10, 20, 1.5)
    assert stage.reporters[-1].status() == "evaluate-base r0: 10/20 steps, loss 1.5000"
    stage.close()


def test_outside_a_run_nothing_prefect_and_errors_never_reach_the_loop():
    p = Progress("x", 3, stream=io.StringIO())
    assert p._logger is None and p._artifact is None
    p.episode(1, 3, object())  # an outcome without .success counts as a failure
    p.update("not a number", 3)  # a bad value: ignored, the loop goes on
    assert p.successes == 0


# A flow run of one stage through the real stage task, with the CLI's Prefect settings; then the
# run's logs and artifacts as the UI reads them from the API (the temporary server of this process).
_FLOW = """
import json, sys
from pathlib import Path
from flows.cli import prefect_env
prefect_env(sys.argv[1])

import flows.stages as stages
from prefect import flow
from flows.evolve import evolve
from seil_core.config import RunConfig

def tiny(cfg, out, round):
    hook = stages._progress("episodes")
    for i in range(1, 6):
        hook(i, 5, i != 3)
    Path(out).write_text("{}")
    return {"episodes": 5}

stages.STAGES["tiny"] = stages.Stage("tiny", "json", tiny, (), ())

@flow(name="tiny", flow_run_name=evolve.flow_run_name)   # evolve's own run name
def tiny_flow(name: str, out: str):
    stages.say("round 0: starting")
    return stages.run_stage("tiny", RunConfig(), out, label="tiny r0", params={"round": 0}).result().info

info = tiny_flow("tiny", sys.argv[2])
from prefect.client.orchestration import get_client
from prefect.logging.handlers import APILogWorker
from prefect.client.schemas.filters import (ArtifactFilter, ArtifactFilterFlowRunId, FlowRunFilter,
                                            FlowRunFilterName, LogFilter, LogFilterFlowRunId)
APILogWorker.drain_all(timeout=60)
with get_client(sync_client=True) as client:
    [run] = client.read_flow_runs(flow_run_filter=FlowRunFilter(name=FlowRunFilterName(any_=["evolve-tiny"])))
    logs = client.read_logs(log_filter=LogFilter(flow_run_id=LogFilterFlowRunId(any_=[run.id])))
    by_run = ArtifactFilter(flow_run_id=ArtifactFilterFlowRunId(any_=[run.id]))
    artifacts = client.read_artifacts(artifact_filter=by_run)
print("RESULT " + json.dumps({
    "info": info, "logs": [[log.level, log.task_run_id is not None, log.message] for log in logs],
    "artifacts": [[a.type, a.data, a.description, a.task_run_id is not None] for a in artifacts]}))
"""


@pytest.mark.slow
def test_logs_and_progress_artifact_reach_the_prefect_api(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_LOGGING")}
    env["PREFECT_HOME"] = prefect_home(tmp_path)
    p = subprocess.run(
        [sys.executable, "-c", _FLOW, str(tmp_path / "art"), str(tmp_path / "tiny.json")],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    result = json.loads(p.stdout.split("RESULT ", 1)[1])
    assert result["info"] == {"episodes": 5}
    messages = {m: (level, in_task) for level, in_task, m in result["logs"]}
    assert messages["round 0: starting"] == (20, False)  # the flow's say()
    assert messages["tiny r0: started"] == (20, True)  # the stage task's
    assert any(m.startswith("tiny r0: done in") for m in messages)
    assert "tiny r0: 5/5 episodes, 4 successes (80%) in 0 s" in messages  # its progress
    assert "Finished in state Completed()" in messages  # Prefect's own INFO records
    assert result["artifacts"] == [["progress", 100, "tiny r0: 5/5 episodes, 4 successes (80%)", True]]
    # The console shows each line once (Prefect's console handler stays at WARNING).
    console = p.stdout.split("RESULT ", 1)[0] + p.stderr
    assert console.count("tiny r0: started") == 1 and console.count("tiny r0: 5/5 episodes") == 1, console
    assert "| INFO" not in console, console
