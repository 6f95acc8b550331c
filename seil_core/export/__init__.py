"""Interop: a store out as a dataset other libraries open with their own loaders, and back in.

`export_store(store, fmt, out)` writes one of `FORMATS`: 'lerobot' (a LeRobotDataset v3.0 folder,
lerobot.py), 'robomimic' (an HDF5 file, robomimic.py), 'replay' (a diffusion_policy ReplayBuffer in
Zarr v2, replay.py). Each returns an `ExportResult` whose notes say what the format could not hold
of the store (printed by `seil export`). `import_lerobot` reads a LeRobotDataset v3.0 folder back;
the ReplayBuffer's import is `seil_core.store.import_replay_buffer` (`seil import-replay`).
"""

from __future__ import annotations

from pathlib import Path

from .common import ExportResult
from .lerobot import export_lerobot, import_lerobot
from .replay import export_replay
from .robomimic import export_robomimic

FORMATS = {"lerobot": export_lerobot, "robomimic": export_robomimic, "replay": export_replay}


def export_store(store: str | Path, fmt: str, out: str | Path, **options) -> ExportResult:
    """Export the finished store at `store` in format `fmt` (one of FORMATS) to `out`; `options` go
    to the format's exporter (robomimic: `states`, `progress`)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {sorted(FORMATS)}")
    return FORMATS[fmt](store, out, **options)


__all__ = [
    "FORMATS",
    "ExportResult",
    "export_store",
    "export_lerobot",
    "export_robomimic",
    "export_replay",
    "import_lerobot",
]
