"""The trajectory selector: which task does a trajectory look like it performs?

Trained once on the few-shot expert demos, then frozen. Input: the trajectory's FIRST frame and its
whole action sequence (not the video). The first frame goes through a ResNet-18 (f_image, 512-d),
every action through an MLP (f_action_t); [f_image; f_action_t] at each step feeds a 2-layer LSTM
(hidden 256) whose last hidden state (read at each sequence's own last step, so padding never
enters it) goes through an MLP to task logits. Cross-entropy on the demos' task labels, Adam
lr 1e-3, 80 epochs (the paper, "Trajectory selector"). The `sequence` variant (the paper's
ablation) drops the image. Confidence = the softmax probability of the trajectory's OWN task.

On disk a selector is a folder: `selector.pt` (weights, config, known tasks, action normalisation)
and `selector.json` (the same minus weights, plus training time and accuracies), readable alone.
"""

from __future__ import annotations

import json
import pickle
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pydantic
import torch
import torch.nn.functional as F
from torch import nn

from seil_core.errors import SeilError
from seil_core.store import TrajectoryStore, atomic_output, open_finished, write_subset

FORMAT = "seil-selector"
FORMAT_VERSION = 1
_IMAGENET_MEAN = (0.485, 0.456, 0.406)  # normalisation torchvision's pretrained ResNet-18 expects
_IMAGENET_STD = (0.229, 0.224, 0.225)


class SelectorError(SeilError):
    """A selector or its input is not what was expected; the message names the file and the value."""


class SelectorConfig(pydantic.BaseModel):
    """How the selector is built and trained (paper values where it gives them)."""

    model_config = pydantic.ConfigDict(extra="forbid")

    variant: Literal["image", "sequence"] = "image"  # image: first frame + actions; sequence: actions only (ablation)
    image_size: int = pydantic.Field(128, ge=32)  # first frames are resized to this square size (px); LIBERO: 128
    pretrained_path: Path | None = (
        None  # local torchvision-style resnet18 state_dict; None = from scratch (never downloaded)
    )
    action_hidden: int = pydantic.Field(128, ge=1)  # action MLP 7 -> h -> h, ReLU (paper: "MLP", size unstated)
    lstm_hidden: int = pydantic.Field(256, ge=1)  # LSTM hidden size (paper: 256)
    lstm_layers: int = pydantic.Field(2, ge=1)  # stacked LSTM layers (paper: 2)
    head_hidden: int = pydantic.Field(256, ge=1)  # task head MLP lstm_hidden -> h -> n_tasks
    lr: float = pydantic.Field(1e-3, gt=0)  # Adam learning rate (paper: 1e-3)
    epochs: int = pydantic.Field(80, ge=1)  # passes over the demos (paper: 80)
    batch_size: int = pydantic.Field(16, ge=1)  # trajectories per step (paper: unstated)
    grad_clip: float | None = pydantic.Field(1.0, gt=0)  # max global gradient norm (usual for LSTMs; ours, None = off)
    holdout_per_task: int = pydantic.Field(0, ge=0)  # demos per task held out for validation when no val store is given
    seed: int = pydantic.Field(0, ge=0)  # initialisation and batch order

    @pydantic.model_validator(mode="after")
    def _pretrained_needs_image(self) -> SelectorConfig:
        if self.pretrained_path is not None and self.variant != "image":
            raise ValueError("pretrained_path is for the image encoder; the sequence variant has none")
        return self


# -------------------------------------------------------------------- model
class BasicBlock(nn.Module):
    """ResNet's two 3x3 convolutions with a residual connection (names as in torchvision)."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.downsample is None else self.downsample(x)))


class ResNet18(nn.Module):
    """ResNet-18 up to global average pooling (512-d), parameter names as torchvision's, no `fc`."""

    out_dim = 512

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        widths = [(64, 64, 1), (64, 128, 2), (128, 256, 2), (256, 512, 2)]
        for i, (c_in, c_out, stride) in enumerate(widths, 1):
            setattr(self, f"layer{i}", nn.Sequential(BasicBlock(c_in, c_out, stride), BasicBlock(c_out, c_out, 1)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return x.mean(dim=(2, 3))

    def load_torchvision(self, path: Path) -> None:
        """Load a torchvision resnet18 state_dict (a plain dict, or under 'state_dict'/'model');
        `fc.*` is dropped and a 'module.' prefix (DataParallel) stripped."""
        if not Path(path).is_file():
            raise SelectorError(
                f"{path}: no such file (pretrained ResNet-18 weights, selector.pretrained_path); nothing is "
                "downloaded: give a torchvision resnet18 state_dict you have, or null to train from scratch"
            )
        try:
            sd = torch.load(path, map_location="cpu", weights_only=True)
        except (OSError, RuntimeError, ValueError) as e:
            raise SelectorError(f"{path}: cannot read pretrained weights ({e})") from None
        for key in ("state_dict", "model"):
            if isinstance(sd, dict) and isinstance(sd.get(key), dict):
                sd = sd[key]
        if not isinstance(sd, dict):
            raise SelectorError(f"{path}: expected a state_dict, got {type(sd).__name__}")
        sd = {k.removeprefix("module."): v for k, v in sd.items() if not k.removeprefix("module.").startswith("fc.")}
        own = self.state_dict()
        missing, unexpected = sorted(set(own) - set(sd)), sorted(set(sd) - set(own))
        wrong = sorted(k for k in set(own) & set(sd) if tuple(getattr(sd[k], "shape", ())) != tuple(own[k].shape))
        if missing or unexpected or wrong:

            def few(keys: list[str]) -> str:
                return f"{keys[:4]}{' ...' if len(keys) > 4 else ''}"

            raise SelectorError(
                f"{path}: not a torchvision resnet18 state_dict: missing {few(missing)}, "
                f"unexpected {few(unexpected)}, wrong shape {few(wrong)}"
            )
        self.load_state_dict(sd)


class TrajectorySelector(nn.Module):
    """First frame + action sequence -> task logits (module docstring)."""

    def __init__(self, config: SelectorConfig, n_tasks: int, action_dim: int = 7):
        super().__init__()
        self.config = config
        h = config.action_hidden
        self.action_mlp = nn.Sequential(nn.Linear(action_dim, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU())
        self.image_encoder = ResNet18() if config.variant == "image" else None
        lstm_in = h + (ResNet18.out_dim if self.image_encoder is not None else 0)
        self.lstm = nn.LSTM(lstm_in, config.lstm_hidden, num_layers=config.lstm_layers, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(config.lstm_hidden, config.head_hidden), nn.ReLU(), nn.Linear(config.head_hidden, n_tasks)
        )
        self.register_buffer("pixel_mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("pixel_std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1))

    def forward(self, actions: torch.Tensor, lengths: torch.Tensor, images: torch.Tensor | None) -> torch.Tensor:
        """actions (B, T_max, A) normalised and zero-padded, lengths (B,), images (B, 3, S, S) in [0, 1]."""
        f = self.action_mlp(actions)
        if self.image_encoder is not None:
            f_image = self.image_encoder((images - self.pixel_mean) / self.pixel_std)
            f = torch.cat([f_image[:, None].expand(-1, f.shape[1], -1), f], dim=-1)
        # The LSTM runs over the zero-padded batch and each sequence's state is read at its own
        # last step: the LSTM is causal, so that state never saw the padding (the same as
        # pack_padded_sequence, whose backward pass is ~8x slower on CPU).
        out, _ = self.lstm(f)
        return self.head(out[torch.arange(len(lengths)), lengths - 1])


# -------------------------------------------------------------------- data
@dataclass
class _Trajectories:
    """What the selector reads of a store: actions per episode, first frames, task names."""

    actions: list[np.ndarray]  # (T_i, A) float32, raw
    frames: np.ndarray | None  # (N, H, W, 3) uint8
    task_names: list[str]


def _read(store: TrajectoryStore, indices: list[int], need_frames: bool) -> _Trajectories:
    """Only 'action' and the first frames are read (a rollout store's per-step images are not)."""
    if need_frames and store.first_frame_shape is None:
        raise SelectorError(
            f"{store.path}: the store has no first frames; the image selector needs one per "
            "episode (record them, or use --variant sequence)"
        )
    ends = store.episode_ends
    actions_all = store.read_key("action").astype(np.float32)
    starts = np.concatenate([[0], ends[:-1]])
    metas = store.metas()
    frames = store.first_frames()[indices] if need_frames and indices else None
    return _Trajectories(
        actions=[actions_all[starts[i] : ends[i]] for i in indices],
        frames=frames,
        task_names=[metas[i].task_name for i in indices],
    )


def _images(frames: np.ndarray, image_size: int) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, S, S) float in [0, 1], resized with antialiasing."""
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
    if x.shape[-2:] != (image_size, image_size):
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", antialias=True, align_corners=False)
    return x


def _batch(
    trajs: _Trajectories, idx: np.ndarray, mean: np.ndarray, std: np.ndarray, image_size: int | None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    seqs = [(trajs.actions[i] - mean) / std for i in idx]
    lengths = torch.tensor([len(s) for s in seqs])
    actions = torch.zeros(len(seqs), int(lengths.max()), seqs[0].shape[1])
    for j, s in enumerate(seqs):
        actions[j, : len(s)] = torch.from_numpy(s)
    images = None
    if image_size is not None:
        images = _images(trajs.frames[idx], image_size)
    return actions, lengths, images


# -------------------------------------------------------------------- train / load / score
@dataclass
class Selector:
    """A trained selector in memory: the model in eval mode and what it was trained on."""

    model: TrajectorySelector
    config: SelectorConfig
    task_names: list[str]  # class c of the logits is task_names[c]
    task_indices: list[int]  # the suite's index of each known task
    action_mean: np.ndarray
    action_std: np.ndarray
    path: Path

    @torch.no_grad()
    def probabilities(self, trajs: _Trajectories, batch_size: int = 64) -> np.ndarray:
        """(N, n_tasks) softmax probabilities."""
        size = self.config.image_size if self.config.variant == "image" else None
        out = []
        for lo in range(0, len(trajs.actions), batch_size):
            idx = np.arange(lo, min(lo + batch_size, len(trajs.actions)))
            out.append(F.softmax(self.model(*_batch(trajs, idx, self.action_mean, self.action_std, size)), -1))
        return torch.cat(out).numpy() if out else np.zeros((0, len(self.task_names)))


def _labels(names: list[str], known: list[str], where: str) -> np.ndarray:
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise SelectorError(
            f"{where}: task(s) {unknown} are not among the {len(known)} tasks the selector was trained on ({known})"
        )
    pos = {n: c for c, n in enumerate(known)}
    return np.array([pos[n] for n in names])


def _accuracy(sel: Selector, trajs: _Trajectories, labels: np.ndarray) -> float:
    return float((sel.probabilities(trajs).argmax(-1) == labels).mean())


@torch.no_grad()
def _recompute_batchnorm(encoder: ResNet18, trajs: _Trajectories, image_size: int, batch_size: int) -> None:
    """Set BatchNorm's running statistics to the exact average over the training first frames.
    With few demos training takes few steps (10 demos, 80 epochs: 80), too few for the running
    averages (momentum 0.1) to forget their initial values, and eval mode would then see other
    statistics than training did."""
    bns = [m for m in encoder.modules() if isinstance(m, nn.BatchNorm2d)]
    for bn in bns:
        bn.reset_running_stats()
        bn.momentum = None  # cumulative average over the batches below
    encoder.train()
    mean, std = torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1)
    for lo in range(0, len(trajs.actions), batch_size):
        idx = np.arange(lo, min(lo + batch_size, len(trajs.actions)))
        encoder((_images(trajs.frames[idx], image_size) - mean) / std)
    for bn in bns:
        bn.momentum = 0.1


def _fit(
    model: TrajectorySelector,
    train: _Trajectories,
    y: torch.Tensor,
    mean: np.ndarray,
    std: np.ndarray,
    config: SelectorConfig,
    progress,
) -> list[dict]:
    """Cross-entropy on the task labels with Adam; returns the loss and accuracy of each epoch."""
    rng = np.random.default_rng(config.seed)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    size = config.image_size if config.variant == "image" else None
    history = []
    for epoch in range(config.epochs):
        model.train()
        order = rng.permutation(len(y))
        total, correct = 0.0, 0
        for lo in range(0, len(order), config.batch_size):
            idx = order[lo : lo + config.batch_size]
            logits = model(*_batch(train, idx, mean, std, size))
            loss = F.cross_entropy(logits, y[idx])
            opt.zero_grad()
            loss.backward()
            if config.grad_clip is not None:
                nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            total += float(loss.detach()) * len(idx)
            correct += int((logits.argmax(-1) == y[idx]).sum())
        history.append({"epoch": epoch + 1, "loss": total / len(order), "train_accuracy": correct / len(order)})
        if progress:
            progress(f"epoch {epoch + 1}/{config.epochs}: loss {history[-1]['loss']:.4f}")
    if model.image_encoder is not None:
        _recompute_batchnorm(model.image_encoder, train, size, config.batch_size)
    return history


def _split(metas: list, holdout: int, where) -> tuple[list[int], list[int]]:
    """(train, held out) episode indices: the last `holdout` demos of each task are held out."""
    by_task: dict[str, list[int]] = {}
    for i, m in enumerate(metas):
        by_task.setdefault(m.task_name, []).append(i)
    if not holdout:
        return list(range(len(metas))), []
    short = {n: len(ix) for n, ix in by_task.items() if len(ix) <= holdout}
    if short:
        raise SelectorError(
            f"{where}: holdout_per_task={holdout} leaves no training demo for {short} "
            "(demos per task); lower it or pass a validation store"
        )
    held = sorted(i for ix in by_task.values() for i in ix[-holdout:])
    return sorted(set(range(len(metas))) - set(held)), held


def train_selector(
    demos_path: str | Path,
    out_dir: str | Path,
    config: SelectorConfig | None = None,
    *,
    val_path: str | Path | None = None,
    progress=None,
) -> Path:
    """Train a selector on the expert demos at `demos_path` and save it to the folder `out_dir`.

    Validation: on the store `val_path` if given, else on `config.holdout_per_task` demos per task
    held out of the training set (the last ones of each task), else none. Returns `out_dir`.
    """
    config = config or SelectorConfig()
    demos = open_finished(demos_path)
    metas = demos.metas()
    if not metas:
        raise SelectorError(f"{demos_path}: no episodes to train the selector on")
    tasks = sorted({(m.task_index, m.task_name) for m in metas})
    if len({n for _, n in tasks}) != len(tasks):
        raise SelectorError(f"{demos_path}: a task name appears under two task indices ({tasks})")
    if len(tasks) < 2:
        raise SelectorError(f"{demos_path}: demos of {len(tasks)} task; the selector needs at least 2 to tell apart")
    task_names = [n for _, n in tasks]
    train_idx, held_idx = _split(metas, 0 if val_path is not None else config.holdout_per_task, demos_path)
    image = config.variant == "image"
    train = _read(demos, train_idx, image)
    val, val_source = None, None
    if val_path is not None:
        vs = open_finished(val_path)
        val, val_source = _read(vs, list(range(len(vs))), image), str(val_path)
        _labels(val.task_names, task_names, str(val_path))
    elif held_idx:
        val, val_source = _read(demos, held_idx, image), f"{config.holdout_per_task} held-out demo(s) per task"
    y = torch.from_numpy(_labels(train.task_names, task_names, str(demos_path)))

    steps = np.concatenate(train.actions)
    mean, std = steps.mean(0), steps.std(0)
    std = np.where(std < 1e-6, 1.0, std).astype(np.float32)  # a constant action dimension stays 0
    torch.manual_seed(config.seed)
    model = TrajectorySelector(config, len(task_names), action_dim=steps.shape[1])
    if config.pretrained_path is not None:
        model.image_encoder.load_torchvision(config.pretrained_path)
    t0 = time.perf_counter()
    history = _fit(model, train, y, mean, std, config, progress)
    seconds = time.perf_counter() - t0
    model.eval()
    sel = Selector(model, config, task_names, [i for i, _ in tasks], mean.astype(np.float32), std, Path(out_dir))
    train_acc = _accuracy(sel, train, y.numpy())
    val_acc = _accuracy(sel, val, _labels(val.task_names, task_names, val_source)) if val is not None else None

    summary = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": config.model_dump(mode="json"),
        "task_names": task_names,
        "task_indices": sel.task_indices,
        "demos": {
            "path": str(demos_path),
            "fingerprint": demos.fingerprint,
            "episodes": len(train_idx),
            "per_task": {n: sum(1 for t in train.task_names if t == n) for n in task_names},
        },
        "train_seconds": seconds,
        "train_accuracy": train_acc,
        "val_accuracy": val_acc,
        "val_source": val_source,
        "val_episodes": len(val.actions) if val else 0,
        "history": history,
    }
    out_dir = Path(out_dir)
    with atomic_output(out_dir) as tmp:
        Path(tmp).mkdir(parents=True)
        torch.save(
            {
                "summary": summary,
                "state_dict": model.state_dict(),
                "action_mean": torch.from_numpy(sel.action_mean),
                "action_std": torch.from_numpy(sel.action_std),
            },
            Path(tmp) / "selector.pt",
        )
        (Path(tmp) / "selector.json").write_text(json.dumps(summary, indent=2))
    return out_dir


def load_selector(selector_dir: str | Path) -> Selector:
    """The selector saved by `train_selector` in `selector_dir`, in eval mode."""
    path = Path(selector_dir) / "selector.pt"
    if not path.is_file():
        raise SelectorError(
            f"{selector_dir}: no selector here (missing selector.pt; train one with `seil selector train`)"
        )
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        summary = ckpt["summary"]
    except (OSError, RuntimeError, KeyError, TypeError, EOFError, pickle.UnpicklingError) as e:
        raise SelectorError(f"{path}: unreadable selector checkpoint ({e})") from None
    if summary.get("format") != FORMAT or summary.get("format_version") != FORMAT_VERSION:
        raise SelectorError(
            f"{path}: format {summary.get('format')!r} v{summary.get('format_version')}; "
            f"this code reads {FORMAT!r} v{FORMAT_VERSION}"
        )
    config = SelectorConfig.model_validate(summary["config"])
    model = TrajectorySelector(config, len(summary["task_names"]), action_dim=len(ckpt["action_mean"]))
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return Selector(
        model,
        config,
        summary["task_names"],
        summary["task_indices"],
        ckpt["action_mean"].numpy(),
        ckpt["action_std"].numpy(),
        Path(selector_dir),
    )


def score(selector_dir: str | Path, rollouts_path: str | Path, out_path: str | Path) -> TrajectoryStore:
    """A copy of the rollouts store at `out_path` with every episode's `confidence` set to the
    selector's probability of the episode's own task and `extra["selector_task"]` to the task it
    finds most probable (its classification). Refuses tasks the selector does not know."""
    sel = load_selector(selector_dir)
    rollouts = open_finished(rollouts_path)
    indices = list(range(len(rollouts)))
    if indices and rollouts.keys["action"][0] != (len(sel.action_mean),):
        raise SelectorError(
            f"{rollouts_path}: actions have per-step shape {rollouts.keys['action'][0]}; the "
            f"selector was trained on {len(sel.action_mean)}-dimensional actions"
        )
    trajs = _read(rollouts, indices, sel.config.variant == "image")
    own = _labels(trajs.task_names, sel.task_names, f"{rollouts_path} (scored with {selector_dir})")
    probs = sel.probabilities(trajs)
    confidence = probs[np.arange(len(indices)), own] if indices else np.zeros(0)
    if not np.isfinite(confidence).all():
        raise SelectorError(f"{rollouts_path}: the selector produced non-finite confidences")
    metas = rollouts.metas()
    extra = [{**m.extra, "selector_task": sel.task_names[int(c)]} for m, c in zip(metas, probs.argmax(-1))]
    return write_subset(rollouts, indices, out_path, confidence=[float(c) for c in confidence], extra=extra)


def accuracy(selector_dir: str | Path, store_path: str | Path) -> float:
    """Fraction of the store's episodes (e.g. held-out expert demos) whose most probable task is their own."""
    sel, store = load_selector(selector_dir), open_finished(store_path)
    if not len(store):
        raise SelectorError(f"{store_path}: no episodes to measure accuracy on")
    trajs = _read(store, list(range(len(store))), sel.config.variant == "image")
    return _accuracy(sel, trajs, _labels(trajs.task_names, sel.task_names, str(store_path)))


def describe(selector_dir: str | Path) -> dict:
    """The selector's summary (selector.json) without loading the weights."""
    path = Path(selector_dir) / "selector.json"
    if not path.is_file():
        raise SelectorError(f"{selector_dir}: no selector.json here")
    return json.loads(path.read_text())


__all__ = [
    "SelectorConfig",
    "SelectorError",
    "Selector",
    "TrajectorySelector",
    "ResNet18",
    "train_selector",
    "load_selector",
    "score",
    "accuracy",
    "describe",
]
