"""A run's per-episode evaluation records, as the report reads them for intervals and pairing.

Per round, view and model: the round record's own `episodes` ({model: {view: [episode rows]}})
where a summary.json holds them, else the evaluation JSON the round's evaluate stage wrote
(`stages["evaluate-<model>"]["path"]`, relative to the run folder, or absolute as older summaries
wrote it: then relative to the run_dir the summary recorded), else round-NNN/eval-<model>.json in
the run folder. Its `<view>.episodes` list is the view's records (seil_core/evaluate.py: one row
per episode with task_index, episode, init_state_index, seed, eaug_offsets, success, lost).
Where none of these holds them, `episodes` says why instead of guessing. A robustness view
(`summary.ROBUSTNESS` + variant) reads the round's robustness JSON the same way (the
`evaluate-robustness-<model>` stage's path, else round-NNN/robustness-<model>.json):
`variants.<variant>.episodes`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .runs import Run, shown_path
from .summary import LAST, ROBUSTNESS


@dataclass(frozen=True)
class Episodes:
    """One (run, round, view, model)'s per-episode records, or None and why there are none."""

    records: list[dict] | None
    why: str = ""

    @property
    def counts(self) -> tuple[int, int, int] | None:
        """(successes, episodes, lost) over the episodes not lost (a lost episode is a worker
        crash, not an outcome of the policy); None without records."""
        if self.records is None:
            return None
        kept = [e for e in self.records if not e.get("lost")]
        return sum(bool(e["success"]) for e in kept), len(kept), len(self.records) - len(kept)


def _round_record(summary: dict, round_: int | str) -> dict | None:
    rounds = summary["rounds"]
    if round_ == LAST:
        return rounds[-1] if rounds else None
    return next((r for r in rounds if r["round"] == round_), None)


@lru_cache(maxsize=4096)
def _read(path: str, mtime_ns: int, size: int) -> dict | None:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _eval_paths(run: Run, record: dict, model: str, robustness: bool = False) -> list[Path]:
    stage_name = f"evaluate-robustness-{model}" if robustness else f"evaluate-{model}"
    file = f"robustness-{model}.json" if robustness else f"eval-{model}.json"
    stage = (record.get("stages") or {}).get(stage_name) or {}
    paths = []
    if stage.get("path"):
        paths.append(run.folder / shown_path(stage["path"], run.folder, run.summary.get("run_dir")))
    paths.append(run.folder / f"round-{int(record['round']):03d}" / file)
    return list(dict.fromkeys(paths))


def _view_rows(data: dict | None, view: str):
    """The per-episode rows of `view` in an evaluation JSON: `<view>.episodes`, or for a robustness
    view (`ROBUSTNESS` + variant) `variants.<variant>.episodes` of the robustness JSON."""
    if view.startswith(ROBUSTNESS):
        return (((data or {}).get("variants") or {}).get(view.removeprefix(ROBUSTNESS)) or {}).get("episodes")
    return ((data or {}).get(view) or {}).get("episodes")


def episodes(run: Run, view: str, model: str, round_: int | str) -> Episodes:
    """The per-episode records of `run`'s round `round_` (a number or LAST) in `view` for `model`."""
    if run.summary is None:
        return Episodes(None, "no summary")
    record = _round_record(run.summary, round_)
    if record is None:
        return Episodes(None, f"no round {round_}")
    inline = ((record.get("episodes") or {}).get(model) or {}).get(view)
    if isinstance(inline, list):
        return Episodes(inline)
    name = f"round {record['round']}"
    robustness = view.startswith(ROBUSTNESS)
    paths = _eval_paths(run, record, model, robustness)
    for path in paths:
        if not path.is_file():
            continue
        st = path.stat()
        data = _read(str(path), st.st_mtime_ns, st.st_size)
        rows = _view_rows(data, view)
        if isinstance(rows, list):
            return Episodes(rows)
        return Episodes(None, f"{name}: {path.name} holds no per-episode records of the {view} view")
    return Episodes(None, f"{name}: no per-episode records (no {paths[-1].name} in the run folder)")
