"""What the three exporters share: the source store, an episode's provenance as flat columns and
back, and the notes that tell the user what a format could not hold."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from seil_core.store import EpisodeMeta, TrajectoryStore, open_finished

# The provenance every exported episode carries, as (column, type): what EpisodeMeta holds, flat.
# 'model' is the policy that recorded a rollout (extra.policy), or the expert's origin.
PROVENANCE: dict[str, str] = {
    "source": "str",
    "round": "int",
    "model": "str",
    "task_index": "int",
    "task_name": "str",
    "instruction": "str",
    "success": "bool",
    "failure_reason": "str",
    "confidence": "float",  # NaN: not scored
    "seed": "int",  # -1: not seeded
    "init_state_index": "int",  # -1: no benchmark initial state
    "eaug_offsets": "json",  # object name -> [dx, dy] in metres
    "provenance": "json",  # {store, fingerprint, episode} it was first copied from
    "extra": "json",
}


@dataclass
class ExportResult:
    """What an export or import wrote, and what the format could not hold of the store (`notes`)."""

    path: str
    episodes: int
    steps: int
    notes: list[str] = field(default_factory=list)


def open_source(path: str | Path) -> TrajectoryStore:
    """The store to export: finished (every byte read is checked against its manifest) and not empty."""
    store = open_finished(path)
    if not len(store):
        from seil_core.store import StoreError

        raise StoreError(f"{path}: holds no episodes; nothing to export")
    return store


def provenance_row(meta: EpisodeMeta) -> dict[str, Any]:
    """One episode's PROVENANCE columns (None as -1 / NaN, mappings as JSON)."""
    model = meta.extra.get("policy") or meta.extra.get("origin") or meta.source
    row: dict[str, Any] = {}
    for name, kind in PROVENANCE.items():
        v = model if name == "model" else getattr(meta, name)
        if kind == "json":
            v = json.dumps(v, sort_keys=True)
        elif kind == "int" and v is None:
            v = -1
        elif kind == "float":
            v = math.nan if v is None else float(v)
        row[name] = v
    return row


def meta_from_row(row: dict[str, Any], length: int) -> EpisodeMeta:
    """The EpisodeMeta a provenance row was made from (`provenance_row`'s inverse; 'model' is in extra)."""
    d = {k: row[k] for k in PROVENANCE if k != "model" and k in row}
    for name, kind in PROVENANCE.items():
        if name in d and kind == "json":
            d[name] = json.loads(d[name]) if isinstance(d[name], str) else d[name]
    if "seed" in d:
        d["seed"] = None if d["seed"] is None or int(d["seed"]) < 0 else int(d["seed"])
    if "confidence" in d:
        c = d["confidence"]
        d["confidence"] = None if c is None or math.isnan(float(c)) else float(c)
    return EpisodeMeta(**d, length=length)
