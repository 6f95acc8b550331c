"""The episode schema: `Episode` and its metadata `EpisodeMeta`, how the metadata is stored as meta/
columns (`_COLUMNS`, `_encode`, `_decode`), the format constants, `StoreError`, and the check of one
episode against a store's keys (`_validate_episode`)."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pydantic

from seil_core.errors import SeilError

FORMAT = "seil-trajectories"
FORMAT_VERSION = 2  # 2: the checksum manifest of a finished store (version 1 had only a fingerprint)
CHUNK_BYTES = 1 << 20  # target uncompressed chunk size for data/ and first frames
META_CHUNK = 1024  # episodes per chunk of a meta/ column
_KEY_RE = re.compile(r"[A-Za-z0-9_.-]+")


class StoreError(SeilError):
    """A store or an episode is not what was expected; the message names the path, key or episode."""


class EpisodeMeta(pydantic.BaseModel):
    """What is known about one episode besides its arrays."""

    model_config = pydantic.ConfigDict(extra="forbid")

    task_index: int = pydantic.Field(ge=0)  # index of the task in its suite
    task_name: str  # the suite's task name
    instruction: str  # the language instruction given to the policy
    source: Literal["expert", "base", "ema"]  # expert demo, or a rollout of the base / EMA policy
    round: int = pydantic.Field(0, ge=0)  # evolution round that produced it (experts: 0)
    init_state_index: int = pydantic.Field(-1, ge=-1)  # benchmark initial state used; -1 = none
    eaug_offsets: dict[str, list[float]] = {}  # E_aug: object name -> [dx, dy] offset in metres
    seed: int | None = pydantic.Field(None, ge=0)  # rollout seed; None = not seeded
    success: bool  # the simulator's success flag at the end of the episode
    failure_reason: str = ""  # why it failed ('' if it succeeded or nobody said)
    length: int = 0  # number of steps; set by append
    confidence: float | None = None  # selector's probability of the episode's own task; None = unscored
    provenance: dict[str, Any] = {}  # {store, fingerprint, episode} it was first copied from
    extra: dict[str, Any] = {}  # anything else, JSON-serialisable

    @pydantic.field_validator("confidence")
    @classmethod
    def _nan_is_unscored(cls, v: float | None) -> float | None:
        return None if v is None or math.isnan(v) else v


@dataclass
class Episode:
    data: dict[str, np.ndarray]  # every key incl. 'action', same length T > 0 along axis 0
    meta: EpisodeMeta
    first_frame: np.ndarray | None = None  # (H, W, 3) uint8

    def __len__(self) -> int:
        return len(next(iter(self.data.values())))


# meta/ column -> (dtype, how a value is stored); -1 stands for None in int columns, NaN in floats.
_COLUMNS: dict[str, tuple[str, str]] = {
    "task_index": ("int64", "int"),
    "round": ("int64", "int"),
    "init_state_index": ("int64", "int"),
    "seed": ("int64", "int"),
    "length": ("int64", "int"),
    "success": ("bool", "bool"),
    "confidence": ("float64", "float"),
    "task_name": ("str", "str"),
    "instruction": ("str", "str"),
    "source": ("str", "str"),
    "failure_reason": ("str", "str"),
    "eaug_offsets": ("str", "json"),
    "provenance": ("str", "json"),
    "extra": ("str", "json"),
}


def _encode(meta: EpisodeMeta, where: str) -> dict[str, Any]:
    out = {}
    for name, (_, kind) in _COLUMNS.items():
        v = getattr(meta, name)
        if kind == "json":
            try:
                v = json.dumps(v, sort_keys=True)
            except (TypeError, ValueError) as e:
                raise StoreError(f"{where}: meta.{name} is not JSON-serialisable: {e}") from None
        elif name == "seed" and v is None:
            v = -1
        elif kind == "float" and v is None:
            v = math.nan
        out[name] = v
    return out


def _decode(columns: dict[str, list]) -> list[EpisodeMeta]:
    metas = []
    for row in zip(*columns.values()):
        d = dict(zip(columns, row))
        for name, (_, kind) in _COLUMNS.items():
            if kind == "json":
                d[name] = json.loads(d[name])
        d["seed"] = None if d["seed"] < 0 else d["seed"]
        d["confidence"] = None if math.isnan(d["confidence"]) else d["confidence"]
        metas.append(EpisodeMeta.model_construct(**d))  # validated when appended
    return metas


def _errors(e: pydantic.ValidationError) -> str:
    return "; ".join(
        f"{'.'.join(map(str, err['loc'])) or 'meta'}: {err['msg']} (got {err['input']!r})" for err in e.errors()
    )


def _validate_episode(
    ep: Episode, where: str, schema: dict | None, frames: tuple | bool | None
) -> tuple[dict[str, np.ndarray], EpisodeMeta, np.ndarray | None]:
    """Check one episode against the store's keys and first frames (`frames`: the required shape,
    False for none, None if not yet decided)."""
    if not isinstance(ep, Episode):
        raise StoreError(f"{where}: expected an Episode, got {type(ep).__name__}")
    if not isinstance(ep.data, dict) or "action" not in ep.data:
        raise StoreError(f"{where}: data must be a dict of arrays including 'action'")
    data, lengths = {}, {}
    for k in sorted(ep.data):
        if not isinstance(k, str) or not _KEY_RE.fullmatch(k):
            raise StoreError(f"{where}: key {k!r} is not a valid name (letters, digits, _ . -)")
        x = np.asarray(ep.data[k])
        if not x.dtype.isnative:
            x = x.astype(x.dtype.newbyteorder("="))
        if x.ndim < 1 or x.dtype.kind not in "biuf":
            raise StoreError(
                f"{where}: key {k!r} must be a numeric array with time on axis 0, "
                f"got dtype {x.dtype} and shape {x.shape}"
            )
        data[k], lengths[k] = x, x.shape[0]
    if len(set(lengths.values())) > 1:
        raise StoreError(f"{where}: keys have different lengths along time: {lengths}")
    T = lengths["action"]
    if T == 0:
        raise StoreError(f"{where}: empty episode (T=0)")
    if schema is not None:
        if set(data) != set(schema):
            raise StoreError(
                f"{where}: keys differ from the store's: missing {sorted(set(schema) - set(data))}, "
                f"unexpected {sorted(set(data) - set(schema))}"
            )
        for k, x in data.items():
            shape, dtype = schema[k]
            if x.shape[1:] != shape or x.dtype != dtype:
                raise StoreError(
                    f"{where}: key {k!r} has per-step shape {x.shape[1:]} dtype {x.dtype}; "
                    f"the store holds shape {shape} dtype {dtype}"
                )
    for k, x in data.items():
        if x.dtype.kind == "f":
            bad = ~np.isfinite(x.reshape(T, -1)).all(axis=1)
            if bad.any():
                raise StoreError(
                    f"{where}: key {k!r} has non-finite values (NaN or inf) at step "
                    f"{int(np.argmax(bad))}; actions and float observations must be finite"
                )
    try:
        meta = EpisodeMeta.model_validate(ep.meta.model_dump() if isinstance(ep.meta, EpisodeMeta) else ep.meta)
    except pydantic.ValidationError as e:
        raise StoreError(f"{where}: invalid metadata: {_errors(e)}") from None
    meta = meta.model_copy(update={"length": T})
    _encode(meta, where)
    frame = ep.first_frame
    if frame is None:
        if frames:
            raise StoreError(f"{where}: the store has a first frame for every episode; this one has none")
    else:
        frame = np.asarray(frame)
        if frames is False:
            raise StoreError(
                f"{where}: the store has no first frames (its first episode had none); this one brings one"
            )
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3 or (frames and frame.shape != frames):
            raise StoreError(
                f"{where}: first_frame has shape {frame.shape} dtype {frame.dtype}; expected "
                f"{frames or '(H, W, 3)'} uint8"
            )
    return data, meta, frame
