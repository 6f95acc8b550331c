"""The trajectory selector: it learns task identity from scripted demos; scoring; bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from seil_core.selector import ResNet18, SelectorConfig, SelectorError, describe, load_selector, score, train_selector
from seil_core.store import Episode, EpisodeMeta, TrajectoryStore

FAST = dict(image_size=32, action_hidden=16, lstm_hidden=32, head_hidden=32, epochs=3, batch_size=4)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # faster than 2 on a shared 2-core machine
    yield
    torch.set_num_threads(n)


def _synthetic(path, per_task: int, *, tasks=(0, 1, 2), frames: bool = True, seed: int = 0) -> TrajectoryStore:
    """Task t pushes action dimension t; first frames are tinted by task; lengths vary."""
    rng = np.random.default_rng(seed)
    store = TrajectoryStore.create(path)
    for t in tasks:
        for _ in range(per_task):
            T = int(rng.integers(5, 30))
            a = rng.normal(0, 0.3, (T, 7)).astype(np.float32)
            a[:, t] += 1.0
            frame = np.clip(rng.normal(40 * t, 10, (40, 40, 3)), 0, 255).astype(np.uint8) if frames else None
            meta = EpisodeMeta(task_index=t, task_name=f"task-{t}", instruction="", source="expert", success=True)
            store.append(Episode(data={"action": a}, meta=meta, first_frame=frame))
    store.finalize()
    return TrajectoryStore.open(path)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("trained")
    demos = _synthetic(tmp / "demos.zarr", 3)
    out = train_selector(demos.path, tmp / "sel", SelectorConfig(**FAST, holdout_per_task=1))
    return demos, out


def test_train_saves_model_and_known_tasks(trained):
    demos, out = trained
    d = describe(out)
    assert d["task_names"] == ["task-0", "task-1", "task-2"] and d["task_indices"] == [0, 1, 2]
    assert d["demos"]["episodes"] == 6 and d["val_episodes"] == 3  # holdout: the last demo of each task
    assert 0 <= d["val_accuracy"] <= 1 and len(d["history"]) == 3
    assert json.loads((out / "selector.json").read_text()) == d
    sel = load_selector(out)
    assert sel.task_names == d["task_names"] and not sel.model.training


def test_score_is_own_task_probability_and_padding_free(trained, tmp_path):
    demos, out = trained
    scored = score(out, demos.path, tmp_path / "scored.zarr")
    conf = np.array([m.confidence for m in scored.metas()])
    assert len(conf) == len(demos) and ((conf > 0) & (conf < 1)).all()
    sel = load_selector(out)
    from seil_core.selector import _read

    trajs = _read(demos, list(range(len(demos))), True)
    probs = sel.probabilities(trajs)
    np.testing.assert_allclose(probs.sum(1), 1, rtol=1e-5)
    np.testing.assert_allclose(conf, probs[np.arange(len(demos)), [m.task_index for m in demos.metas()]], rtol=1e-5)
    # one at a time (no padding at all) gives what the padded batch gave
    alone = np.concatenate([sel.probabilities(_read(demos, [i], True)) for i in range(len(demos))])
    np.testing.assert_allclose(alone, probs, atol=1e-5)
    assert scored.metas()[0].provenance["fingerprint"] == demos.fingerprint
    # its classification: the most probable task, which the round's selector accuracy counts
    assert [m.extra["selector_task"] for m in scored.metas()] == [sel.task_names[c] for c in probs.argmax(1)]


def test_sequence_variant_needs_no_frames(tmp_path):
    demos = _synthetic(tmp_path / "noframes.zarr", 2, frames=False)
    with pytest.raises(SelectorError, match="no first frames.*--variant sequence"):
        train_selector(demos.path, tmp_path / "img", SelectorConfig(**FAST))
    out = train_selector(demos.path, tmp_path / "seq", SelectorConfig(**FAST, variant="sequence"))
    assert load_selector(out).model.image_encoder is None
    assert len(score(out, demos.path, tmp_path / "s.zarr")) == 6


def test_bad_input(trained, tmp_path):
    demos, out = trained
    other = _synthetic(tmp_path / "other.zarr", 1, tasks=(1, 5))
    with pytest.raises(SelectorError, match=r"\['task-5'\] are not among the 3 tasks"):
        score(out, other.path, tmp_path / "x.zarr")
    no_frames = _synthetic(tmp_path / "noframes.zarr", 1, frames=False)
    with pytest.raises(SelectorError, match="no first frames"):
        score(out, no_frames.path, tmp_path / "x.zarr")
    with pytest.raises(SelectorError, match="no selector here"):
        score(tmp_path, demos.path, tmp_path / "x.zarr")
    with pytest.raises(SelectorError, match="holdout_per_task=3 leaves no training demo"):
        train_selector(demos.path, tmp_path / "y", SelectorConfig(**FAST, holdout_per_task=3))
    with pytest.raises(SelectorError, match="task-5.*not among"):
        train_selector(demos.path, tmp_path / "y", SelectorConfig(**FAST), val_path=other.path)
    with pytest.raises(ValueError, match="sequence variant has none"):
        SelectorConfig(variant="sequence", pretrained_path="r18.pt")
    assert not (tmp_path / "x.zarr").exists() and not (tmp_path / "y").exists()


def test_pretrained_torchvision_state_dict(tmp_path):
    src = ResNet18()
    for p in src.parameters():
        torch.nn.init.normal_(p)
    sd = {**src.state_dict(), "fc.weight": torch.zeros(1000, 512), "fc.bias": torch.zeros(1000)}
    torch.save(sd, tmp_path / "r18.pt")
    dst = ResNet18()
    dst.load_torchvision(tmp_path / "r18.pt")
    for k, v in src.state_dict().items():
        torch.testing.assert_close(dst.state_dict()[k], v)
    torch.save({"conv1.weight": torch.zeros(3)}, tmp_path / "bad.pt")
    with pytest.raises(SelectorError, match="not a torchvision resnet18 state_dict"):
        ResNet18().load_torchvision(tmp_path / "bad.pt")


def test_cli(trained, tmp_path):
    from flows.cli import app

    demos, _ = trained
    runner = CliRunner()
    r = runner.invoke(
        app,
        [
            "selector",
            "train",
            "--demos",
            demos.path,
            "--out",
            str(tmp_path / "cli_sel"),
            "--variant",
            "sequence",
            "--epochs",
            "2",
            "--holdout",
            "1",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "sequence selector over 3 tasks, 6 demos" in r.output and "val accuracy" in r.output
    r = runner.invoke(
        app,
        [
            "selector",
            "score",
            "--selector",
            str(tmp_path / "cli_sel"),
            "--rollouts",
            demos.path,
            "--out",
            str(tmp_path / "scored.zarr"),
        ],
    )
    assert r.exit_code == 0 and "scored 9 episodes" in r.output, r.output
    r = runner.invoke(
        app, ["selector", "train", "--demos", demos.path, "--out", str(tmp_path / "z"), "--variant", "video"]
    )
    assert r.exit_code == 2 and r.output.startswith("error:") and r.output.strip().count("\n") == 0, r.output


# 5 libero_object tasks the scripted experts solve reliably under E_aug (alphabet soup, ketchup,
# butter, milk, chocolate pudding); 3 demos each from E_aug-perturbed initial states
LEARN = dict(suite="libero_object", shots=3, tasks=[0, 4, 6, 7, 8], eaug=0.02, seed=1, first_frame_size=64)


@pytest.fixture(scope="module")
def scripted_demos(request, tmp_path_factory) -> TrajectoryStore:
    """Generated once per version of envs/ and seil_core/demos.py and kept in pytest's cache: the 15
    episodes take 1-4 min of simulation on 2 cores, the test itself well under a minute."""
    import hashlib
    from pathlib import Path

    import envs
    import seil_core.demos
    from envs.eaug import EAug
    from seil_core.demos import generate_demos

    h = hashlib.sha256(json.dumps(LEARN, sort_keys=True).encode())
    for f in [*sorted(Path(envs.__file__).parent.glob("*.py")), Path(seil_core.demos.__file__)]:
        h.update(f.read_bytes())
    cache = getattr(request.config, "cache", None)
    folder = (
        cache.mkdir(f"seil-selector-demos-{h.hexdigest()[:16]}")
        if cache is not None
        else tmp_path_factory.mktemp("demos")
    )
    path = folder / "demos.zarr"
    if not path.exists():  # generate_demos moves the store into place only once it is complete
        kw = {k: v for k, v in LEARN.items() if k not in ("suite", "shots", "eaug")}
        generate_demos(LEARN["suite"], LEARN["shots"], path, eaug=EAug(magnitude=LEARN["eaug"]), workers=1, **kw)
    return TrajectoryStore.open(path)


@pytest.mark.slow
def test_selector_learns_task_identity_from_scripted_demos(scripted_demos, tmp_path):
    """Trained on 2 demos per task, tested on a third from another perturbed initial state."""
    from seil_core.store import write_subset

    by_task = [scripted_demos.select(task=t) for t in LEARN["tasks"]]
    train = write_subset(scripted_demos, [i for ix in by_task for i in ix[:2]], tmp_path / "train.zarr")
    val = write_subset(scripted_demos, [ix[2] for ix in by_task], tmp_path / "val.zarr")
    assert {m.extra["start_digest"] for m in val.metas()}.isdisjoint(m.extra["start_digest"] for m in train.metas())
    assert all(m.eaug_offsets for m in scripted_demos.metas())
    config = SelectorConfig(image_size=64, epochs=20)
    d = describe(train_selector(train.path, tmp_path / "sel", config, val_path=val.path))
    assert d["train_accuracy"] == 1.0
    assert d["val_accuracy"] >= 0.8, d["val_accuracy"]  # chance: 0.2 (5 tasks); P(>= 4 of 5 by chance) < 1%


def test_held_out_accuracy_is_measured_on_demos_it_never_trained_on(tmp_path):
    """The last demo of each task is held out, and made to act like the NEXT task: a selector that
    trained on it would call it by its label, one that never saw it calls it the next task. So the
    held-out accuracy is 0 while the training accuracy is 1."""
    rng = np.random.default_rng(0)
    store = TrajectoryStore.create(tmp_path / "demos.zarr")
    for t in range(3):
        for i in range(4):
            a = rng.normal(0, 0.1, (12, 7)).astype(np.float32)
            a[:, (t + 1) % 3 if i == 3 else t] += 2.0
            meta = EpisodeMeta(task_index=t, task_name=f"task-{t}", instruction="", source="expert", success=True)
            store.append(Episode(data={"action": a}, meta=meta))
    store.finalize()
    cfg = SelectorConfig(**{**FAST, "epochs": 30}, variant="sequence", holdout_per_task=1)
    d = describe(train_selector(tmp_path / "demos.zarr", tmp_path / "sel", cfg))
    assert d["demos"]["episodes"] == 9 and d["val_episodes"] == 3
    assert d["train_accuracy"] == 1.0 and d["val_accuracy"] == 0.0


def test_the_run_configs_selector_fields_reach_the_stage(tmp_path):
    """selector.holdout_per_task and selector.pretrained_path of a run config: the train-selector
    stage holds out the demos and reports its accuracy on them; a missing or misfit weights file is
    an error naming the path, before anything trains."""
    from types import SimpleNamespace

    from flows.evolve import pretrained_digest
    from flows.stages import selector_body
    from seil_core.config import ConfigError, RunConfig

    demos = _synthetic(tmp_path / "demos.zarr", 3)
    cfg = RunConfig.model_validate(
        {"demos": {"shots": 3}, "selector": {"variant": "sequence", "epochs": 2, "holdout_per_task": 1}}
    )
    info = selector_body(cfg, str(tmp_path / "sel"), SimpleNamespace(path=demos.path))
    assert info["val_episodes"] == 3 and 0 <= info["val_accuracy"] <= 1
    assert describe(tmp_path / "sel")["demos"]["episodes"] == 6

    missing = tmp_path / "nowhere" / "resnet18.pth"
    image = RunConfig.model_validate({"selector": {"epochs": 1, "pretrained_path": str(missing)}})
    with pytest.raises(ConfigError, match=f"selector.pretrained_path: {missing}: no such file"):
        pretrained_digest(image.selector.pretrained_path)
    with pytest.raises(SelectorError, match=f"{missing}: no such file"):
        selector_body(image, str(tmp_path / "sel2"), SimpleNamespace(path=demos.path))
    torch.save({"conv1.weight": torch.zeros(3)}, tmp_path / "bad.pt")
    misfit = RunConfig.model_validate({"selector": {"epochs": 1, "pretrained_path": str(tmp_path / "bad.pt")}})
    with pytest.raises(SelectorError, match=f"{tmp_path / 'bad.pt'}: not a torchvision resnet18"):
        selector_body(misfit, str(tmp_path / "sel3"), SimpleNamespace(path=demos.path))
    assert len(pretrained_digest(str(tmp_path / "bad.pt"))) == 64 and pretrained_digest(None) is None
