"""Evaluation by LIBERO's protocol against the real simulator: the scripted expert (the simulator's
own success rate), a failing all-zero actor, the E_aug robustness view, videos, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from envs.eaug import EAug
from seil_core.actors import PolicyError, ZeroActor
from seil_core.evaluate import evaluate
from seil_core.rollout import policy_pool

SUITE = "libero_object"


@pytest.fixture(scope="module")
def pool():
    with policy_pool(2) as p:  # the default batch: a worker steps its episodes side by side
        yield p


@pytest.mark.slow
def test_expert_succeeds_on_official_states(pool):
    r = evaluate("expert", SUITE, tasks=[0], episodes=2, pool=pool)
    assert r["protocol"] == "libero" and r["horizon"] == 600 and r["settle_steps"] == 5
    assert r["mean_success_rate"] == 1.0 and r["videos"] == []
    (task,) = r["tasks"]
    assert (task["task_index"], task["episodes"], task["successes"], task["failures"]) == (0, 2, 2, {})
    assert [e["init_state_index"] for e in r["episodes"]] == [0, 1]
    assert all(e["eaug_offsets"] == {} and e["seed"] is None and 0 < e["steps"] < 600 for e in r["episodes"])
    json.dumps(r)  # JSON-ready


@pytest.mark.slow
def test_videos_of_the_first_episodes_decode_right_way_up(pool, tmp_path):
    r = evaluate(
        ZeroActor, SUITE, tasks=[0], episodes=2, horizon=4, videos=1, video_dir=tmp_path / "v", video_size=64, pool=pool
    )
    # only the first episode has a video; it decodes, one frame per step plus the first
    assert [e["video"] is not None for e in r["episodes"]] == [True, False]
    assert [p.name for p in (tmp_path / "v").iterdir()] == [f"task00-{r['tasks'][0]['task_name']}-ep000.mp4"]
    import imageio.v3 as iio

    frames = iio.imread(r["videos"][0])
    assert frames.shape == (5, 64, 64, 3)
    gray = frames[0].astype(float).mean(axis=2)
    assert gray[-12:].mean() > gray[:12].mean() + 20  # lit floor at the bottom, backdrop at the top


def test_failing_actor_scores_zero_with_reason_horizon(pool):
    r = evaluate(ZeroActor, SUITE, tasks=[0], episodes=2, horizon=3, pool=pool)
    assert r["protocol"] == "custom" and r["mean_success_rate"] == 0.0
    assert r["tasks"][0]["failures"] == {"horizon": 2} and r["env_steps"] == 6


@pytest.mark.slow
def test_eaug_view_offsets_deterministic_and_same_for_base_and_ema(pool):
    kw = dict(tasks=[0], episodes=2, horizon=1, eaug=EAug(magnitude=0.02), pool=pool, seed=3)
    a = evaluate(ZeroActor, SUITE, **kw)
    b = evaluate(ZeroActor, SUITE, ema=True, **kw)
    assert a["initial_states"] == "official + E_aug offsets" and a["eaug"]["magnitude"] == 0.02
    assert [e["init_state_index"] for e in a["episodes"]] == [0, 1]
    offsets = [e["eaug_offsets"] for e in a["episodes"]]
    assert offsets == [e["eaug_offsets"] for e in b["episodes"]] and offsets[0] and offsets[0] != offsets[1]
    assert np.abs([v for o in offsets for v in o.values()]).max() <= 0.02


def test_bad_video_arguments(tmp_path):
    with pytest.raises(ValueError, match="needs a video_dir"):
        evaluate("expert", SUITE, videos=1)
    with pytest.raises(ValueError, match="multiple of 16"):
        evaluate("expert", SUITE, videos=1, video_dir=tmp_path, video_size=50)
    with pytest.raises(PolicyError, match="no such checkpoint"):
        evaluate(str(tmp_path / "missing.pt"), SUITE)


@pytest.mark.slow
def test_cli_eval_writes_json_and_refuses_to_overwrite(tmp_path):
    from flows.cli import app

    out = tmp_path / "eval.json"
    args = [
        "eval",
        "--policy",
        "expert",
        "--suite",
        SUITE,
        "--tasks",
        "0",
        "--episodes",
        "1",
        "--horizon",
        "2",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    r = json.loads(out.read_text())
    assert r["tasks"][0]["episodes"] == 1 and r["mean_success_rate"] == 0.0 and "mean" in result.output
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "already exists" in result.output
    assert json.loads(out.read_text()) == r
