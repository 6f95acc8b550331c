"""Reading finished runs back (`seil report`): a run folder or a sweep folder (sweep.json) as a
`Sweep` of `Run`s, each with its summary or why it is missing; `ReportError` for input it cannot use."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

from seil_core.artifacts import relative, resolve
from seil_core.config import nest
from seil_core.errors import SeilError


class ReportError(SeilError, ValueError):
    """Input `seil report` cannot use; the message names the file and what was expected."""


# sweep.json's status of a committed run made by other stage code, kept until its step re-makes it
# (flows.sweep.collect); the report lists such runs and says their numbers are that code's.
STALE = "finished by other stage code (kept until its step re-makes it)"


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its place in the tables, its summary (None: not finished, failed, or a
    summary of another setting) and, for a missing run, why (sweep.json's status, or the mismatch)."""

    name: str
    suite: str
    shots: int
    row: str
    seed: int
    folder: Path
    summary: dict | None
    why: str = ""


@dataclass(frozen=True)
class Sweep:
    """Runs sorted by suite, shots, row (in the sweep's order) and seed; `rows` in the sweep's order;
    `folder`: the sweep or run folder read (the report shows paths relative to it)."""

    name: str
    rows: list[str]
    runs: list[Run]
    folder: Path | None = None

    @property
    def finished(self) -> list[Run]:
        return [r for r in self.runs if r.summary is not None]

    @property
    def missing(self) -> list[Run]:
        return [r for r in self.runs if r.summary is None]

    @property
    def stale(self) -> list[Run]:
        """Finished runs made by other stage code than the current one (status STALE)."""
        return [r for r in self.finished if r.why == STALE]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ReportError(f"{path}: not readable as JSON ({e})") from e


def load(folder: Path) -> Sweep:
    """A sweep folder (sweep.json) or a run folder (summary.json: a sweep of that one run, row "run")."""
    if (folder / "sweep.json").is_file():
        return _load_sweep(folder)
    if (folder / "summary.json").is_file():
        return _load_run(folder)
    found = "no such folder" if not folder.is_dir() else "no sweep.json or summary.json in it"
    raise ReportError(
        f"{folder}: {found}; expected a sweep folder (ROOT/sweeps/NAME with sweep.json) "
        "or a finished run folder (ROOT/runs/NAME with summary.json)"
    )


def _load_run(folder: Path) -> Sweep:
    path = folder / "summary.json"
    summary = _read_json(path)
    try:
        cfg = nest(summary["config"])[0]  # recorded nested, or flat by runs made before the sections
        run = Run(summary["name"], cfg["suite"], int(cfg["demos"]["shots"]), "run", int(cfg["seed"]), folder, summary)
    except (KeyError, TypeError, ValueError) as e:
        raise ReportError(f"{path}: no usable name, config.suite, config.demos.shots, config.seed ({e!r})") from e
    return Sweep(run.name, ["run"], [run], folder)


def _load_sweep(folder: Path) -> Sweep:
    path = folder / "sweep.json"
    spec = _read_json(path)
    try:
        rows = [str(r) for r in spec["rows"]]
        runs = [_sweep_run(folder, entry) for entry in spec["runs"]]
        name = spec["name"]
    except (KeyError, TypeError, ValueError) as e:
        raise ReportError(
            f"{path}: expected name, rows and runs of {{run, run_dir, suite, shots, row, seed}} ({e!r})"
        ) from e
    strays = sorted({r.row for r in runs} - set(rows))
    if strays or not rows:
        raise ReportError(
            f"{path}: runs of rows {strays or '[]'} that are not in its rows {rows}; "
            "expected every run's row among the rows"
        )
    order = {row: i for i, row in enumerate(rows)}
    runs.sort(key=lambda r: (r.suite, r.shots, order[r.row], r.seed, r.name))
    return Sweep(name, rows, runs, folder)


def _sweep_run(sweep_folder: Path, entry: dict) -> Run:
    """A sweep.json entry with its summary; a summary of another suite, shots or seed (a folder
    reused by a different sweep) counts as missing rather than lending its numbers to this cell."""
    run = Run(
        entry["run"],
        entry["suite"],
        int(entry["shots"]),
        entry["row"],
        int(entry["seed"]),
        _run_folder(sweep_folder, entry),
        None,
        entry.get("status", ""),
    )
    path = run.folder / "summary.json"
    if not path.is_file():
        return run
    summary = _read_json(path)
    cfg = nest(summary.get("config") or {})[0]
    found = (cfg.get("suite"), (cfg.get("demos") or {}).get("shots"), cfg.get("seed"))
    if found != (run.suite, run.shots, run.seed):
        return replace(run, why=f"its summary.json is of suite {found[0]}, {found[1]} shots, seed {found[2]}")
    return replace(run, summary=summary, why=STALE if entry.get("status") == STALE else "")


def _run_folder(sweep_folder: Path, entry: dict) -> Path:
    """The run's folder: `run_dir` as sweep.json records it, relative to the sweep folder
    (../../runs/RUN); where that holds no summary, the run's place in the artifact layout beside the
    sweep, ROOT/runs/RUN (an absolute run_dir of a record written before paths were relative, on a
    root since moved or copied to another machine), then the recorded path read from the working
    directory (older `collect` copies: results/runs/RUN). A run with none of them is missing, at the
    first place it would be: its recorded place, or the layout's for an absolute one."""
    recorded = str(entry["run_dir"])
    layout = sweep_folder.parent.parent / "runs" / entry["run"]
    beside = Path(resolve(recorded, sweep_folder))
    for folder in (beside, layout, Path(recorded)):
        if (folder / "summary.json").is_file():
            return folder
    return layout if os.path.isabs(recorded) else beside


def shown_path(path: str | Path | None, folder: Path, recorded_in: str | Path | None = None) -> str:
    """A path as the report shows it: relative to `folder`, the run or sweep folder it reports, so
    the text is the same wherever the folder lies and wherever the report is written. `path` as a
    record in `folder` holds it (relative: shown as it is) or absolute (a record written before paths
    were relative): then relative to `recorded_in`, the absolute place of `folder` when it was
    written (a summary's old run_dir), or else to `folder` itself."""
    if path is None or path == "":
        return ""
    path = str(path)
    if not os.path.isabs(path):
        return Path(path).as_posix()
    anchor = str(recorded_in) if recorded_in is not None and os.path.isabs(str(recorded_in)) else folder
    return relative(path, anchor)
