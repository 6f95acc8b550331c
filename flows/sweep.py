"""The paper's tables as sweeps: a parent flow over evolve runs, the product of suites x shots x
ablation rows x seeds, each an evolve subflow with its own run folder.

A sweep config (`configs/sweeps/*.yaml`) starts every run from one run config (`base`), applies the
sweep-wide overrides (`run`), then the row's overrides. A row is a mapping of RunConfig fields or the
path of a config file whose own fields (not those it `extends`) are the overrides: the ablation
files in configs/ablation/ are rows. Runs go in seed-major order, so a sweep stopped early has whole
seeds. A run whose summary says it finished with the same config and the same stage code is never
started again; any other run re-enters `evolve`, which resumes it from its cached stages (after a
code change, only the stages whose modules changed recompute). Runs of one root share identical
stages (the rows' common round 0, the schemes' common rollouts) through the stage index.

    artifacts/sweeps/<sweep>/sweep.json    the runs (suite, shots, row, seed, run folder, status)
    artifacts/runs/<sweep>-<suite>-<N>shot-<row>-seed<S>/   each run, as `seil evolve` makes it
"""

from __future__ import annotations

import itertools
import json
import shutil
import time
from pathlib import Path
from typing import Any

import pydantic
from prefect import flow, get_run_logger

from flows.report.runs import STALE
from flows.stages import say, stage_codes, stages_code
from seil_core.artifacts import RecordPath, resolve, write_json
from seil_core.config import (
    ConfigError,
    RunConfig,
    Suite,
    format_validation_error,
    load_yaml,
    merge,
    nested,
    read_mapping,
)


class SweepConfig(pydantic.BaseModel):
    """Which evolve runs make up a table: the product of `suites` x `shots` x `rows` x `seeds`."""

    model_config = pydantic.ConfigDict(extra="forbid")

    base: str = pydantic.Field(..., description="Run config every run starts from (path, relative to the sweep file).")
    run: dict[str, Any] = pydantic.Field(
        {}, description="RunConfig fields (sections nested: `rollout: {per_model: 10}`) set for every run."
    )
    suites: list[Suite] | None = pydantic.Field(None, description="Suites; null: the base config's.")
    shots: list[int] | None = pydantic.Field(None, description="Expert demos per task; null: the base config's.")
    seeds: list[int] = pydantic.Field([0], min_length=1, description="Seeds (each run's `seed`).")
    rows: dict[str, str | dict[str, Any]] = pydantic.Field(
        {"seil": {}},
        min_length=1,
        description="Ablation rows, in table order: name -> RunConfig overrides, or a config file whose own "
        "fields are.",
    )

    @pydantic.field_validator("rows")
    @classmethod
    def _row_names(cls, v):
        bad = [n for n in v if not n or not all(c.isalnum() or c in "_.-" for c in n)]
        if bad:
            raise ValueError(f"row names must be letters, digits, '_', '.', '-', got {bad}")
        return v


class SweepRun(pydantic.BaseModel):
    """One cell of a sweep: its coordinates, run name and full config."""

    run: str
    suite: str
    shots: int
    row: str
    seed: int
    config: RunConfig


def load_sweep(path: str | Path) -> tuple[SweepConfig, list[SweepRun]]:
    """The sweep at `path` and its runs, every run config validated (an error names the file, the
    row and the field)."""
    path = Path(path)
    raw = read_mapping(path)
    try:
        sweep = SweepConfig.model_validate(raw)
    except pydantic.ValidationError as e:
        raise ConfigError(f"{path}: {format_validation_error(e)}") from e
    base_path = path.parent / sweep.base
    base = load_yaml(base_path)
    try:
        base_cfg = RunConfig.model_validate(merge(base, nested(f"{path}: run", sweep.run)))
    except pydantic.ValidationError as e:
        raise ConfigError(f"{path}: base {base_path} with `run`: {format_validation_error(e)}") from e
    rows = {name: _row_overrides(path, name, row) for name, row in sweep.rows.items()}
    runs = []
    for seed, suite, shots, (row, overrides) in itertools.product(
        sweep.seeds, sweep.suites or [base_cfg.suite], sweep.shots or [base_cfg.demos.shots], rows.items()
    ):
        fields = merge(base, sweep.run, overrides, {"suite": suite, "demos": {"shots": shots}, "seed": seed})
        try:
            cfg = RunConfig.model_validate(fields)
        except pydantic.ValidationError as e:
            raise ConfigError(
                f"{path}: row {row!r} ({suite}, {shots} shots, seed {seed}): {format_validation_error(e)}"
            ) from e
        runs.append(
            SweepRun(
                run=f"{sweep_name(path)}-{suite}-{shots}shot-{row}-seed{seed}",
                suite=suite,
                shots=shots,
                row=row,
                seed=seed,
                config=cfg,
            )
        )
    return sweep, runs


def _row_overrides(sweep_path: Path, name: str, row: str | dict) -> dict:
    if isinstance(row, dict):
        return nested(f"{sweep_path}: row {name!r}", row)
    f = sweep_path.parent / row
    if not f.is_file():
        raise ConfigError(f"{sweep_path}: row {name!r}: no such config file {f}")
    raw = read_mapping(f)
    raw.pop("extends", None)
    return nested(str(f), raw)


def sweep_name(path: str | Path) -> str:
    return Path(path).stem


def not_selected(
    r: SweepRun,
    seeds: list[int] | None,
    suites: list[str] | None,
    shots: list[int] | None = None,
    rows: list[str] | None = None,
) -> list[str]:
    """Which of the run's coordinates ("seed", "suite", "shots", "row") the `--seed` / `--suite` /
    `--shots` / `--row` choice leaves out (None: all of the sweep's); empty when the run is selected."""
    return [
        what
        for what, keep in (
            ("seed", seeds is None or r.seed in seeds),
            ("suite", suites is None or r.suite in suites),
            ("shots", shots is None or r.shots in shots),
            ("row", rows is None or r.row in rows),
        )
        if not keep
    ]


def same_config(recorded: Any, cfg: RunConfig) -> bool:
    """True when a run's recorded config is `cfg`. A field added to RunConfig after the run was made
    takes its default (a new field's default keeps the behaviour it had before the field existed)."""
    if not isinstance(recorded, dict):
        return False
    try:
        return RunConfig.model_validate(recorded) == cfg
    except pydantic.ValidationError:
        return False


def finished(run_dir: Path, cfg: RunConfig) -> bool | None:
    """True when the run folder holds a summary of a finished run with exactly this config, made by
    the stages' current code; None when it was made by other code (re-running it recomputes only
    the stages whose code changed); False otherwise.

    "Current code": every stage the summary records (`stage_codes`) has the same code now and still
    exists. A stage added since is not the run's (its config did not ask for it: a new section's
    default keeps the old behaviour, `same_config`). A summary from before per-stage codes is
    compared on the one hash of all stages (`stages_code`)."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    if not same_config(summary.get("config"), cfg):
        return False
    recorded = summary.get("stage_codes")
    if isinstance(recorded, dict) and recorded:
        now = stage_codes()
        return True if all(now.get(n) == c for n, c in recorded.items()) else None
    return True if summary.get("code") == stages_code() else None


def _sweep_run_name() -> str:
    """A sweep's flow run is named after the sweep (its config file's name), as `seil sweep` does."""
    from prefect.runtime import flow_run

    return f"sweep-{sweep_name(flow_run.parameters['config_path'])}"


@flow(name="seil-sweep", flow_run_name=_sweep_run_name, log_prints=True)
def sweep(
    config_path: str,
    root: str = "artifacts",
    seeds: list[int] | None = None,
    suites: list[str] | None = None,
    shots: list[int] | None = None,
    done_in: str | None = None,
    rows: list[str] | None = None,
) -> dict[str, Any]:
    """Every run of the sweep at `config_path`, one after another (each stage already uses the
    machine's workers). `seeds`, `suites`, `shots`, `rows`: only these of the sweep's (the rest are
    listed as not run). `done_in`: a folder of collected records (results/, see `collect`); a run finished there
    with the same config by the current stage code is not rerun, though its folder under `root` is
    gone (a fresh clone)."""
    from flows.evolve import evolve, run_root

    logger = get_run_logger()
    cfg, runs = load_sweep(config_path)
    name = sweep_name(config_path)
    artifacts = run_root(root)
    folder = Path(artifacts.path("sweeps", name))
    folder.mkdir(parents=True, exist_ok=True)
    record = {  # its paths (RecordPath) are written relative to the sweep folder: ../../runs/<run>
        "name": name,
        "config_path": RecordPath(config_path),
        "config": cfg.model_dump(),
        "rows": list(cfg.rows),
        "started": time.time(),
        "runs": [],
    }
    for r in runs:
        record["runs"].append(
            {
                "run": r.run,
                "run_dir": RecordPath(artifacts.run_dir(r.run)),
                "suite": r.suite,
                "shots": r.shots,
                "row": r.row,
                "seed": r.seed,
                "status": "pending",
            }
        )
    write_json(folder / "sweep.json", record)
    for i, (r, entry) in enumerate(zip(runs, record["runs"]), 1):
        done = finished(Path(entry["run_dir"]), r.config)
        if done:
            entry["status"] = "finished"
            say(f"[{i}/{len(runs)}] {r.run}: finished before, not rerun")
            write_json(folder / "sweep.json", record)
            continue
        if collected_in(done_in, r):
            entry["status"] = "finished"
            say(f"[{i}/{len(runs)}] {r.run}: finished in {done_in}, not rerun")
            write_json(folder / "sweep.json", record)
            continue
        skipped = not_selected(r, seeds, suites, shots, rows)
        if skipped:
            entry["status"] = f"not run ({' and '.join(skipped)} not selected)" + (
                " (finished by other code)" if done is None else ""
            )
            write_json(folder / "sweep.json", record)
            continue
        entry["status"] = "running"
        write_json(folder / "sweep.json", record)
        say(
            f"[{i}/{len(runs)}] {r.run}: {r.suite}, {r.shots} shot(s), row {r.row}, seed {r.seed}"
            + (
                " (finished before by other stage code: resuming, only changed stages recompute)"
                if done is None
                else ""
            )
        )
        t0 = time.time()
        try:
            summary = evolve.with_options(flow_run_name=f"evolve-{r.run}")(r.config, name=r.run, root=root)
        except Exception as e:  # one broken run must not lose the sweep: it is reported, the rest go on
            logger.error(f"{r.run} failed: {type(e).__name__}: {e}")
            entry["status"] = f"failed: {type(e).__name__}: {e}"
        except BaseException:  # Ctrl-C or SIGTERM: the record must not say "running" after the process is gone
            entry["status"] = "stopped (interrupted; re-running the sweep resumes it)"
            write_json(folder / "sweep.json", record)
            raise
        else:
            last = summary["rounds"][-1]
            entry["status"] = "finished"
            say(
                f"[{i}/{len(runs)}] {r.run}: round 0 SR {summary['rounds'][0]['success_rate']['base']:.1%} -> "
                f"round {last['round']} {last['success_rate']['base']:.1%} ({time.time() - t0:.0f} s)"
            )
        write_json(folder / "sweep.json", record)
    record["wall_seconds"] = time.time() - record["started"]
    write_json(folder / "sweep.json", record)
    return record


def collected_in(done_in: str | Path | None, r: SweepRun) -> bool:
    """True when `done_in` (a folder of collected records, results/: see `collect`) holds run `r`
    finished with its config by the current stage code (`seil sweep --done-in`)."""
    return done_in is not None and bool(finished(Path(done_in) / "runs" / r.run, r.config))


def committed(
    config_path: str | Path,
    results: str | Path = "results",
    seeds: list[int] | None = None,
    suites: list[str] | None = None,
    shots: list[int] | None = None,
    rows: list[str] | None = None,
) -> bool:
    """True when every run of the sweep that `seeds` / `suites` / `shots` / `rows` select is in
    `results`/runs/, finished with its config by the current stage code (so re-making it would
    reproduce it)."""
    runs = [r for r in load_sweep(config_path)[1] if not not_selected(r, seeds, suites, shots, rows)]
    return all(finished(Path(results) / "runs" / r.run, r.config) for r in runs)


# what `seil report` reads of a run, and its manifest of initial states (seil_core/manifest.py:
# which state every demo, rollout and evaluation episode started from)
RECORDS = ("summary.json", "config.yaml", "round-*/eval-*.json", "round-*/robustness-*.json", "init_states.json")


def collect(name: str, root: str | Path = "artifacts", results: str | Path = "results") -> dict[str, Any]:
    """The records of sweep `name` (its sweep.json under `root`) copied into `results`: every run
    finished by the current stage code as `results`/runs/<run>/ (summary, config, evaluation JSONs),
    and the sweep's record, pointing at those copies, as `results`/sweeps/<name>/sweep.json.

    `root` is a cache: a committed run whose folder under it is gone (a fresh clone) or unfinished
    is kept as it is, when it was finished with the same config by the current code. A committed run
    made by other code is kept only while no invocation has selected it (status STALE; `committed`
    counts it as not done, so results/run.sh re-makes it when its step comes); once selected, it is
    replaced by the re-made run or removed, as is one of another config.
    The copy's paths (config_path, run_dir) are relative to its own folder, as sweep.json's are."""
    folder = Path(root) / "sweeps" / name
    sweep = json.loads((folder / "sweep.json").read_text())
    config_path = recorded_path(sweep["config_path"], folder)
    configs = {r.run: r.config for r in load_sweep(config_path)[1]}
    sweep["config_path"] = RecordPath(config_path)
    out = Path(results) / "sweeps" / name
    out.mkdir(parents=True, exist_ok=True)
    for entry in sweep["runs"]:
        src = recorded_path(entry["run_dir"], folder, Path(root) / "runs" / entry["run"])
        dst = Path(results) / "runs" / entry["run"]
        entry["run_dir"] = RecordPath(dst)
        cfg = configs[entry["run"]]
        if finished(src, cfg):
            shutil.rmtree(dst, ignore_errors=True)
            for f in sorted({f for pattern in RECORDS for f in src.glob(pattern)}):
                (dst / f.relative_to(src)).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(f, dst / f.relative_to(src))
            entry["status"] = "finished"
        elif finished(dst, cfg):
            entry["status"] = "finished"
        elif entry["status"].startswith("not run") and finished(dst, cfg) is None:
            # not this invocation's: its committed records stay until the step that selects it
            # re-makes them (committed() counts it as not done; its summary names the code that made it)
            entry["status"] = STALE
        else:
            shutil.rmtree(dst, ignore_errors=True)
            if entry["status"] == "finished":
                entry["status"] = "not finished by the current stage code"
    write_json(out / "sweep.json", sweep)
    return sweep


def recorded_path(recorded: str, folder: Path, default: Path | None = None) -> Path:
    """A path that the sweep.json in `folder` records: relative to `folder`, or, in sweep.json files
    written before that rule, absolute or (`collect`'s copies) relative to the working directory.
    The first of those readings that exists, else `default` (where the layout puts it), else the
    reading by the current rule."""
    found = Path(resolve(recorded, folder))
    for candidate in (found, Path(recorded), default):
        if candidate is not None and candidate.exists():
            return candidate
    return default if default is not None else found
