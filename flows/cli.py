"""The `seil` command line: every command, one module-level function each, on top of the layers
(`envs/` the simulator, `seil_core/` the method, `flows/` the Prefect flows).

Heavy imports (torch, simulator, prefect) happen inside the commands, so `seil --help` is fast.

Errors: an expected failure (a `SeilError`, pydantic's ValidationError, and what a command names
for its lower layers) ends the command through `fail`: ONE line `error: <message>` on stderr, exit
code 2 for bad input and 1 for a failure (`exit_code`). Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import warnings
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

import typer

from seil_core.errors import SeilError

app = typer.Typer(
    name="seil",
    help="Self-Evolved Imitation Learning: few-shot policies that improve themselves in simulation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
selector_app = typer.Typer(
    help="The trajectory selector: train it on expert demos, score rollouts.", no_args_is_help=True
)
pool_app = typer.Typer(help="The pool the policy trains on: expert demos + selected rollouts.", no_args_is_help=True)
app.add_typer(selector_app, name="selector")
app.add_typer(pool_app, name="pool")


def prefect_env(root: str | Path = "artifacts") -> None:
    """Prefect settings every SEIL process uses, set before prefect is imported: a PREFECT_HOME
    under the artifact root (prefect creates it on import), no telemetry, a start-up timeout that
    survives a loaded 2-core machine.

    Logging: Prefect's own loggers and the console stay at WARNING (the terminal shows the stages'
    lines, flows.progress), while the flow- and task-run loggers pass INFO to the API handler, so a
    run's Logs tab in the UI holds those lines (and Prefect's run-state messages) without the
    terminal printing each twice (prefect/logging/logging.yml; PREFECT_LOGGING_<path>_<key>)."""
    os.environ.setdefault("PREFECT_HOME", str(Path(root).resolve() / ".prefect"))
    Path(os.environ["PREFECT_HOME"]).mkdir(parents=True, exist_ok=True)  # its SQLite DB lives there
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("DO_NOT_TRACK", "1")  # the client's telemetry (and its first-run notice on a TTY)
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "600")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    os.environ.setdefault("PREFECT_LOGGING_HANDLERS_CONSOLE_LEVEL", "WARNING")
    os.environ.setdefault("PREFECT_LOGGING_LOGGERS_PREFECT_FLOW_RUNS_LEVEL", "INFO")
    os.environ.setdefault("PREFECT_LOGGING_LOGGERS_PREFECT_TASK_RUNS_LEVEL", "INFO")


def exit_on_sigterm() -> None:
    """Turn SIGTERM (`kill`, a scheduler's stop) into a normal exit, as Ctrl-C already is: the flow
    unwinds, Prefect marks the run crashed and stops its temporary server, instead of the process
    vanishing and leaving that server (a uvicorn child) running. Finished stages stay done either way.
    (Inside a flow Prefect's own SIGTERM handler takes over and raises its TerminationSignal; the
    flows then interrupt the stages running in their threads: flows.stages.interrupt_stages_on_exit.)"""
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))


def _die_with_parent() -> None:
    """In the server's child process before it execs (Linux): SIGTERM it when the command that
    started it dies, even by SIGKILL (prctl PR_SET_PDEATHSIG; the starting thread is the main one)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # 1: PR_SET_PDEATHSIG


def warm_stage_codes() -> None:
    """Hash every stage's code now (flows.stages.stage_codes parses the project's sources once per
    process), before Prefect's server and its log and event threads start: CPython 3.11's
    `ast.parse` can fail with "SystemError: AST constructor recursion depth mismatch" when another
    thread builds AST objects at the same time (seen in CI at the first stage of a run)."""
    from flows.stages import stage_codes

    stage_codes()


@contextmanager
def temporary_api() -> Iterator[str | None]:
    """Prefect's temporary API server for one command, started by the command itself, outside its
    process group, and stopped after the command's last logs and events are sent.

    Prefect starts that server on first use as a child in the caller's process group, so a signal
    to the whole group (a terminal's Ctrl-C, `kill -- -PGID`) stopped the server at once while the
    run was still reporting to it: its log and event workers then retried the dead server for
    minutes before the command could exit. Here the server is its own process group (the group's
    signal reaches the command only, which unwinds as usual), it dies with the command (a SIGKILL
    included), and on the way out the workers are drained while it still answers, then it is
    stopped. A configured PREFECT_API_URL (a server you run, the UI's) is used as it is: None.
    The stage codes are hashed first (warm_stage_codes: before any Prefect thread starts)."""
    warm_stage_codes()
    from prefect.settings import PREFECT_API_URL, temporary_settings

    if PREFECT_API_URL.value():
        yield None
        return
    import subprocess
    from unittest import mock

    from prefect.server.api.server import SubprocessASGIServer

    popen = subprocess.Popen

    def own_group(*args, **kwargs):
        return popen(*args, process_group=0, preexec_fn=_die_with_parent, **kwargs)

    server = SubprocessASGIServer(port=SubprocessASGIServer().find_available_port())
    with mock.patch("prefect.server.api.server.subprocess.Popen", own_group):
        server.start()
    os.environ["PREFECT_API_URL"] = server.api_url  # for the processes the command starts
    try:
        with temporary_settings(updates={PREFECT_API_URL: server.api_url}):
            try:
                yield server.api_url
            finally:
                from prefect.events.worker import EventsWorker
                from prefect.logging.handlers import APILogWorker

                for worker in (APILogWorker, EventsWorker):
                    worker.drain_all(timeout=30)  # returns as soon as they are sent
    finally:
        os.environ.pop("PREFECT_API_URL", None)
        server.stop()


# ---------------------------------------------------------------------------------------- errors
BAD_INPUT, FAILED = 2, 1


def exit_code(err: BaseException | str) -> int:
    """The exit-code rule: 2 for bad input (an option or value, a missing or wrong-kind file, an
    invalid config), 1 for a failure (a damaged store, a run that failed, a simulator error).
    A `SeilError` says which it is (`exit_code`: 2, or 1 for StoreDamage, DemoError, EAugError);
    of the other errors a command lets through, RuntimeError is a failure and the rest (ValueError,
    pydantic's ValidationError, FileExistsError, a message) bad input."""
    if isinstance(err, SeilError):
        return err.exit_code
    return FAILED if isinstance(err, RuntimeError) else BAD_INPUT


def fail(err: BaseException | str, code: int | None = None, details: Iterable[str] = ()) -> NoReturn:
    """End the command: ONE line `error: <message>` on stderr (the message's whitespace joined, so
    a multi-line one, pydantic's included, stays one line), then `details` indented (a list the
    line announces), and exit with `code`, by default the exit-code rule's (`exit_code`)."""
    typer.echo(f"error: {' '.join(str(err).split())}", err=True)
    for line in details:
        typer.echo(f"  {line}", err=True)
    raise typer.Exit(exit_code(err) if code is None else code)


@contextmanager
def reported(*also: type[BaseException]) -> Iterator[None]:
    """`with reported(): ...`: an expected failure in the block ends the command through `fail`:
    a SeilError, pydantic's ValidationError, or one of `also` (what a command's lower layers raise
    for bad input or a failed run: ValueError, FileExistsError, RuntimeError)."""
    import pydantic

    try:
        yield
    except (typer.Exit, typer.Abort):  # click's own exits are RuntimeErrors: not failures to report
        raise
    except (SeilError, pydantic.ValidationError, *also) as err:
        fail(err)


# ---------------------------------------------------------------------------------------- options
POLICY_HELP = (
    "Policy checkpoint written by `seil train`, or 'expert': the scripted expert as a "
    "reference actor (checks the pipeline; not a learned policy)."
)
EAUG_HELP = "E_aug magnitude in metres: max |dx|, |dy| of each object's initial offset (0: off)."
TASKS_HELP = "Comma-separated task indices or names (default: every task of the suite the policy knows)."
SUITE_HELP = "LIBERO suite: libero_spatial, libero_object, libero_goal, libero_10."
SIM_HELP = (
    "Physics stepping: 'fast' (one MuJoCo pass per substep, envs/fast_sim.py) or 'exact' (robosuite's "
    "step, three passes); they agree to the solver's tolerance, not bit for bit. Recorded in the output."
)


ENV_BATCH_HELP = (
    "Episodes each worker steps side by side, the policy choosing all their actions in one forward pass "
    "(their envs share one compiled scene); 1: one episode at a time. Results depend on it at float precision "
    "only; it is recorded in the output. A LIBERO-PRO variant's episodes step one at a time."
)


def sim_option() -> typer.models.OptionInfo:
    return typer.Option("fast", "--sim", help=SIM_HELP)


def env_batch_option() -> typer.models.OptionInfo:
    from seil_core.rollout import ENV_BATCH

    return typer.Option(ENV_BATCH, "--env-batch", min=1, max=64, help=ENV_BATCH_HELP)


def parse_tasks(value: str | None) -> list | None:
    """`--tasks` as given: comma-separated task indices or names; None or empty: all tasks."""
    if not value:
        return None
    return [int(t) if t.strip().isdigit() else t.strip() for t in value.split(",") if t.strip()]


def deprecated_alias(flag: str, **bounds) -> typer.models.OptionInfo:
    """A hidden option `flag` that stands for --eaug-magnitude (its old name on this command)."""
    return typer.Option(None, flag, hidden=True, help="Deprecated: use --eaug-magnitude.", **bounds)


def eaug_magnitude_of(value: float, old: float | None, flag: str) -> float:
    """--eaug-magnitude, or its deprecated alias `flag` (with a one-line notice on stderr) if given;
    both given with different values is bad input."""
    if old is None:
        return value
    typer.echo(f"warning: {flag} is deprecated; use --eaug-magnitude (the same E_aug magnitude in metres)", err=True)
    if value not in (0.0, old):
        fail(
            f"{flag} {old} and --eaug-magnitude {value}: two E_aug magnitudes given; pass only --eaug-magnitude",
            BAD_INPUT,
        )
    return old


def _eaug(magnitude: float):
    from envs.eaug import EAug

    return EAug(magnitude=magnitude) if magnitude > 0 else None


def _inspect(path: str, as_json: bool) -> None:
    from rich.console import Console
    from rich.table import Table

    from seil_core.store import TrajectoryStore

    s = TrajectoryStore.open(path).summary()
    if as_json:
        typer.echo(json.dumps(s, indent=2))
        return
    console = Console()
    console.print(f"[bold]{s['path']}[/bold] (format v{s['format_version']})", soft_wrap=True)
    console.print(
        f"{s['episodes']} episodes, {s['steps']} steps, {s['successes']} successes, {s['scored']} scored, "
        f"{s['bytes_on_disk'] / 1e6:.2f} MB on disk",
        soft_wrap=True,
    )
    console.print(
        f"fingerprint: {s['fingerprint'] or '(not finished: no checksum manifest, cannot be verified)'}", soft_wrap=True
    )
    if s["manifest_files"]:
        console.print(
            f"checksum manifest: {s['manifest_files']} files; their list and sizes checked on open, "
            "their bytes as they are read (--verify: all of them now)",
            soft_wrap=True,
        )
    for title, rows in (("task", s["per_task"]), ("source", s["per_source"]), ("round", s["per_round"])):
        table = Table(title=f"per {title}", title_justify="left")
        for col in (title, *(["name"] if title == "task" else []), "episodes", "steps", "successes"):
            table.add_column(col, justify="left" if col in ("name", "source") else "right")
        for key, row in rows.items():
            table.add_row(
                key,
                *([row["name"]] if title == "task" else []),
                *(str(row[c]) for c in ("episodes", "steps", "successes")),
            )
        console.print(table)
    table = Table(title="keys", title_justify="left")
    for col in ("key", "per-step shape", "dtype", "steps per chunk"):
        table.add_column(col)
    for key, k in s["keys"].items():
        table.add_row(key, str(tuple(k["shape"])), k["dtype"], str(k["chunk_steps"]))
    if s["first_frame_shape"]:
        table.add_row("meta/first_frame", str(tuple(s["first_frame_shape"])), "uint8", "")
    console.print(table)


def _verify(path: str) -> None:
    """`seil inspect --verify`: every file hashed against the manifest; exit 1 on damage."""
    import time

    from seil_core.store import StoreError, TrajectoryStore

    t0 = time.perf_counter()
    store = TrajectoryStore.open(path)
    try:
        problems = store.damage()
    except StoreError as err:
        fail(err, FAILED)
    if problems:
        fail(
            f"{path}: damaged store, {len(problems)} file(s) differ from its checksum manifest:",
            FAILED,
            details=problems,
        )
    files = store.summary()["manifest_files"]
    typer.echo(f"verified: all {files} files match the checksum manifest ({time.perf_counter() - t0:.1f} s)")


# ---------------------------------------------------------- selector, selection, pool (seil_core)
@selector_app.command("train")
def selector_train(
    demos: str = typer.Option(..., "--demos", help="Expert demos store (task labels from its metadata)."),
    out: str = typer.Option(..., "--out", help="Selector folder to write (replaced if it exists)."),
    variant: str = typer.Option("image", help="image (first frame + actions) or sequence (actions only)."),
    epochs: int = typer.Option(80, help="Training epochs (paper: 80)."),
    val: str | None = typer.Option(None, "--val", help="Store of other expert demos to report accuracy on."),
    holdout: int = typer.Option(0, help="Without --val: demos per task held out of training for validation."),
    image_size: int = typer.Option(128, help="First frames are resized to this size (px)."),
    pretrained: str | None = typer.Option(None, help="Local torchvision resnet18 state_dict for the image encoder."),
    seed: int = typer.Option(0, help="Seed for initialisation and batch order."),
) -> None:
    """Train the trajectory selector on expert demos (cross-entropy on their task labels)."""
    from seil_core.selector import SelectorConfig, describe, train_selector

    with reported():
        config = SelectorConfig(
            variant=variant,
            epochs=epochs,
            holdout_per_task=holdout,
            image_size=image_size,
            pretrained_path=pretrained,
            seed=seed,
        )
        d = describe(train_selector(demos, out, config, val_path=val, progress=lambda msg: typer.echo(msg, err=True)))
    val_text = (
        f", val accuracy {100 * d['val_accuracy']:.1f}% on {d['val_episodes']} demos ({d['val_source']})"
        if d["val_accuracy"] is not None
        else ", no validation data"
    )
    typer.echo(
        f"{out}: {variant} selector over {len(d['task_names'])} tasks, {d['demos']['episodes']} demos, "
        f"{d['train_seconds']:.0f} s; train accuracy {100 * d['train_accuracy']:.1f}%{val_text}"
    )


@selector_app.command("score")
def selector_score(
    selector: str = typer.Option(..., "--selector", help="Selector folder (from `seil selector train`)."),
    rollouts: str = typer.Option(..., "--rollouts", help="Recorded rollouts store."),
    out: str = typer.Option(..., "--out", help="Scored copy of the rollouts (replaced if it exists)."),
) -> None:
    """Set each rollout's confidence: the selector's probability of the rollout's own task."""
    from seil_core.selector import score

    with reported():
        store = score(selector, rollouts, out)
    conf = [m.confidence for m in store.metas()]
    mean = f", mean confidence {sum(conf) / len(conf):.3f}" if conf else ""
    typer.echo(f"{out}: scored {len(conf)} episodes{mean}")


@app.command("select")
def select_cmd(
    scored: str = typer.Option(..., "--scored", help="Scored rollouts store (from `seil selector score`)."),
    out: str = typer.Option(..., "--out", help="Store of the selected episodes (replaced if it exists)."),
    k: int = typer.Option(15, "--k", help="Episodes selected per task (paper: 15); fewer successes: all."),
    scheme: str = typer.Option("ascending", help="uniform, descending, ascending (paper) or mixed."),
    seed: int = typer.Option(0, help="Seed for the uniform scheme."),
) -> None:
    """Select up to k recorded successes per task by confidence."""
    from seil_core.selection import select
    from seil_core.store import TrajectoryStore

    with reported():
        store = select(scored, out, k=k, scheme=scheme, seed=seed)
        src = TrajectoryStore.open(scored)
    picked = [m.task_index for m in store.metas()]
    for t in sorted({m.task_index: m.task_name for m in src.metas()}.items()):
        typer.echo(f"task {t[0]} {t[1]}: {picked.count(t[0])} of {len(src.select(task=t[0], success=True))} successes")
    typer.echo(f"{out}: {len(store)} episodes selected ({scheme}, k={k})")


@pool_app.command("merge")
def pool_merge(
    pool: str = typer.Option(..., "--pool", help="Current pool (round 0: the expert demos)."),
    add: str = typer.Option(..., "--add", help="Selected episodes to add (from `seil select`)."),
    out: str = typer.Option(..., "--out", help="Next pool (replaced if it exists)."),
) -> None:
    """Next pool = pool + the added episodes not already in it."""
    from seil_core.pool import merge
    from seil_core.store import TrajectoryStore

    with reported():
        n_pool, n_add = len(TrajectoryStore.open(pool)), len(TrajectoryStore.open(add))
        store = merge(pool, add, out)
    new = len(store) - n_pool
    typer.echo(f"{out}: {n_pool} + {new} new ({n_add - new} already in the pool) = {len(store)} episodes")


# ------------------------------------------------------------------ policy training (seil_core)
@app.command("train")
def train_cmd(
    pool: str = typer.Option(..., "--pool", help="Trajectory store to train on (its successful episodes)."),
    out: str = typer.Option(..., "--out", help="Folder for checkpoint-latest.pt and checkpoint-<step>.pt."),
    preset: str = typer.Option("cpu", "--preset", help="Policy config preset: cpu or paper (BAKU)."),
    steps: int | None = typer.Option(None, "--steps", help="Optimizer steps (default: the preset's)."),
    seed: int = typer.Option(0, "--seed", help="Seed for initialisation, batches and dropout."),
    resume: bool = typer.Option(True, "--resume/--no-resume", help="Continue from OUT/checkpoint-latest.pt."),
    init_from: str | None = typer.Option(
        None, "--init-from", help="Fine-tune this checkpoint (its weights and normalisation) instead of from scratch."
    ),
) -> None:
    """Train the BAKU policy and its EMA copy on a pool; prints the final checkpoint."""
    from seil_core.train import train

    with reported():
        ckpt = train(pool, out, preset=preset, steps=steps, seed=seed, resume=resume, init_from=init_from)
    typer.echo(str(ckpt))


# ----------------------------------------------------------------------- stores (seil_core.store)
@app.command("inspect")
def inspect(
    path: str = typer.Argument(..., help="Trajectory store: a local path or an fsspec URL."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    verify: bool = typer.Option(
        False,
        "--verify",
        help="Also read every byte of the store and check it "
        "against its checksum manifest; exit 1 on damage (or if it is not finished).",
    ),
) -> None:
    """Summarise a trajectory store: counts, keys, size; with --verify, check all of it.

    Episodes, steps and successes per task, source and round; keys and shapes; bytes on disk;
    the fingerprint once the store is finished. Opening a finished store already checks its
    files' list and sizes against the manifest written when it was finished (a missing or
    truncated chunk is an error, exit 2); --verify also hashes every byte, so an altered chunk
    is found too, and lists every damaged chunk with the episodes it holds (exit 1).
    """
    with reported():
        _inspect(path, as_json)
    if verify:
        _verify(path)


@app.command("import-replay")
def import_replay(
    src: str = typer.Argument(..., help="Zarr store in diffusion_policy ReplayBuffer layout (path or URL)."),
    out: str = typer.Option(..., "--out", help="Trajectory store to write (replaced if it exists)."),
    task_name: str = typer.Option("", help="Task name recorded on every episode."),
    instruction: str = typer.Option("", help="Language instruction recorded on every episode."),
    task_index: int = typer.Option(0, help="Task index recorded on every episode."),
    source: str = typer.Option("expert", help="expert, base or ema."),
    action_key: str = typer.Option("action", help="The data/ key holding actions."),
    first_frame_key: str | None = typer.Option(
        None, help="Image key for first frames (default: first uint8 image key)."
    ),
) -> None:
    """Import a diffusion_policy ReplayBuffer as a store.

    Reads a Zarr (v2 or v3) group with data/<key> arrays and meta/episode_ends.
    """
    from seil_core.store import import_replay_buffer

    with reported():
        store = import_replay_buffer(
            src,
            out,
            task_index=task_index,
            task_name=task_name,
            instruction=instruction,
            source=source,
            action_key=action_key,
            first_frame_key=first_frame_key,
        )
    typer.echo(f"{out}: {len(store)} episodes, {store.n_steps} steps, fingerprint {store.fingerprint}")


def _report_export(result, seconds: float, verb: str) -> None:
    """The result line, then every note: what the format could not hold, or what was inferred."""
    typer.echo(f"{verb} {result.episodes} episodes ({result.steps} steps) to {result.path} in {seconds:.1f} s")
    if result.notes:
        typer.echo("note: what this format does not hold as the store does:" if verb == "exported" else "note:")
        for line in result.notes:
            typer.echo(f"  - {line}")


@app.command("export")
def export_cmd(
    store: str = typer.Argument(..., help="A finished trajectory store (a pool, demos, rollouts)."),
    fmt: str = typer.Option(
        ...,
        "--format",
        help="lerobot (LeRobotDataset v3.0 folder), robomimic (HDF5 file) or replay (diffusion_policy "
        "ReplayBuffer, Zarr v2).",
    ),
    out: str = typer.Option(..., "--out", help="Where to write it (replaced if it exists)."),
    states: bool = typer.Option(
        False,
        "--states",
        help="robomimic only: re-simulate each episode from its recorded start and actions for demo/states "
        "(the flattened MuJoCo state per step, to re-render); every step is checked against the recorded "
        "observation. Needs the simulator, ~1 s per episode.",
    ),
) -> None:
    """Export a store for other libraries' loaders: LeRobot, robomimic, diffusion_policy.

    Every episode keeps its provenance (source, round, model, E_aug offsets, selector confidence,
    seed) in the format's per-episode metadata. What the format cannot hold is listed after the
    result line (docs/store.md, "Export and import").
    """
    import time

    from seil_core.export import export_store

    if states and fmt != "robomimic":
        fail(
            f"--states is for --format robomimic (LeRobot and ReplayBuffer have no MuJoCo state), not {fmt!r}",
            BAD_INPUT,
        )
    options = {"states": True, "progress": lambda d, n: typer.echo(f"re-simulated {d}/{n} episodes", err=True)}
    t0 = time.perf_counter()
    with reported(ValueError):
        result = export_store(store, fmt, out, **(options if states else {}))
    _report_export(result, time.perf_counter() - t0, "exported")


@app.command("import-lerobot")
def import_lerobot_cmd(
    src: Path = typer.Argument(..., help="A LeRobotDataset v3.0 folder (meta/info.json, data/, videos/)."),
    out: str = typer.Option(..., "--out", help="Trajectory store to write (replaced if it exists)."),
) -> None:
    """Import a LeRobotDataset v3.0 folder (e.g. LIBERO data in LeRobot form) as a store.

    LeRobot's LIBERO features map to the store's keys (observation.state into ee_states and
    gripper_states, observation.images.image / image2 into agentview_rgb / eye_in_hand_rgb);
    a dataset exported by `seil export` gets its episodes' metadata back.
    """
    import time

    from seil_core.export import import_lerobot

    t0 = time.perf_counter()
    with reported(ValueError):
        result = import_lerobot(src, out)
    _report_export(result, time.perf_counter() - t0, "imported")


# ---------------------------------------------------------- rollouts and evaluation (seil_core)
@app.command("rollout")
def rollout(
    policy: str = typer.Option(..., help=POLICY_HELP),
    ema: bool = typer.Option(False, "--ema", help="Roll out the checkpoint's EMA weights (M_aug)."),
    suite: str = typer.Option(..., help=SUITE_HELP),
    tasks: str | None = typer.Option(None, help=TASKS_HELP),
    episodes: int = typer.Option(25, min=1, help="Episodes per task (paper: 25 per model per round)."),
    eaug_magnitude: float = typer.Option(0.0, "--eaug-magnitude", min=0.0, max=0.2, help=EAUG_HELP),
    perturb: float | None = deprecated_alias("--perturb", min=0.0, max=0.2),
    workers: int = typer.Option(2, min=1, help="Simulator worker processes."),
    round_: int = typer.Option(0, "--round", min=0, help="Evolution round recorded on every episode."),
    seed: int = typer.Option(0, min=0, help="Seed of the start placements and the E_aug offsets."),
    starts: str = typer.Option(
        "sampled",
        help="Where episodes start: 'sampled', fresh placements of the task's BDDL regions (never an official "
        "initial state, which evaluation uses), or 'official', official initial states 0, 1, ...",
    ),
    horizon: int | None = typer.Option(None, min=1, help="Policy steps per episode (default: the suite's, 600)."),
    out: str = typer.Option(..., help="Trajectory store to write (every episode, success or not)."),
    overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
    sim: str = sim_option(),
    env_batch: int = env_batch_option(),
) -> None:
    """Recorded rollouts: every episode of the policy, success or not, into a store."""
    from seil_core.rollout import progress_bar, record_rollouts

    eaug_magnitude = eaug_magnitude_of(eaug_magnitude, perturb, "--perturb")
    with reported(ValueError, FileExistsError, RuntimeError):
        with progress_bar(f"rollout {'EMA' if ema else policy if policy == 'expert' else 'base'}") as bar:
            store = record_rollouts(
                policy,
                suite,
                ema=ema,
                tasks=parse_tasks(tasks),
                episodes=episodes,
                eaug=_eaug(eaug_magnitude),
                round=round_,
                workers=workers,
                seed=seed,
                starts=starts,
                out=out,
                horizon=horizon,
                overwrite=overwrite,
                progress=bar,
                sim=sim,
                env_batch=env_batch,
            )
    wins = sum(m.success for m in store.metas())
    typer.echo(
        f"{out}: {len(store)} episodes ({wins} successes), {store.n_steps} steps, fingerprint {store.fingerprint}"
    )


def _variant_help() -> str:
    from envs.variants import KINDS

    kinds = "; ".join(f"{ {'with': 'with_*'}.get(k, k) }: {text}" for k, text in KINDS.items())
    return (
        "A LIBERO-PRO perturbed suite instead of the official one: the variant's BDDL files, its own official "
        f"initial states, LIBERO's success check (`seil variants --suite S` lists a suite's). {kinds}. A variant "
        "the policy cannot be scored on (a new task, a paraphrase the policy never reads, an object the state "
        "observation has no slot for) is refused with the reason."
    )


@app.command("variants")
def variants_cmd(
    suite: str = typer.Option(..., help=SUITE_HELP),
    obs: str = typer.Option("state", help="The policy's observations: 'state' or 'rgb' (what it can be scored on)."),
) -> None:
    """The suite's LIBERO-PRO variants: what each changes (from the package's BDDL files) and whether a
    policy of this project observing OBS can be scored on it, or why not."""
    from envs.variants import describe, skip_reason, variant_names

    with reported(ValueError):
        for name in variant_names(suite):
            why = skip_reason(suite, name, obs)
            typer.echo(f"{name}: {describe(suite, name)}")
            typer.echo(f"    {obs} policy: {'scored' if why is None else 'skipped: ' + why}")


@app.command("eval")
def eval_(
    policy: str = typer.Option(..., help=POLICY_HELP),
    ema: bool = typer.Option(False, "--ema", help="Evaluate the checkpoint's EMA weights (M_aug)."),
    suite: str = typer.Option(..., help=SUITE_HELP),
    variant: str | None = typer.Option(None, help=_variant_help()),
    tasks: str | None = typer.Option(None, help=TASKS_HELP),
    episodes: int = typer.Option(
        50, min=1, help="Episodes per task; episode j starts from official initial state j (LIBERO: 50)."
    ),
    eaug_magnitude: float = typer.Option(
        0.0, "--eaug-magnitude", min=0.0, max=0.2, help=EAUG_HELP + " Robustness view, not LIBERO's protocol."
    ),
    perturb: float | None = deprecated_alias("--perturb", min=0.0, max=0.2),
    videos: int = typer.Option(0, min=0, help="MP4s of the agentview camera of the first N episodes per task."),
    video_dir: str | None = typer.Option(None, help="Folder for videos (default: beside --out, or ./eval-videos)."),
    workers: int = typer.Option(2, min=1, help="Simulator worker processes."),
    seed: int = typer.Option(0, min=0, help="Seed of the E_aug offsets."),
    horizon: int | None = typer.Option(None, min=1, help="Override the suite's horizon (600): quick checks only."),
    out: str | None = typer.Option(None, help="Write the results as JSON here."),
    overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
    sim: str = sim_option(),
    env_batch: int = env_batch_option(),
) -> None:
    """Success rate per task and mean, by LIBERO's protocol (official initial states; with --variant, a
    LIBERO-PRO perturbed suite's)."""
    from rich.console import Console
    from rich.table import Table

    from seil_core.evaluate import evaluate, write_results
    from seil_core.rollout import progress_bar

    eaug_magnitude = eaug_magnitude_of(eaug_magnitude, perturb, "--perturb")
    if variant is not None and eaug_magnitude > 0:
        fail(
            f"--variant {variant} evaluates on LIBERO-PRO's own initial states; --eaug-magnitude is not combined "
            "with it (drop one)",
            BAD_INPUT,
        )
    if out and Path(out).exists() and not overwrite:
        fail(FileExistsError(f"{out}: already exists (pass --overwrite to replace it)"))
    if videos and video_dir is None:
        video_dir = str(Path(out).with_suffix("")) + "-videos" if out else "eval-videos"
    common = dict(
        ema=ema,
        tasks=parse_tasks(tasks),
        episodes=episodes,
        workers=workers,
        videos=videos,
        video_dir=video_dir,
        seed=seed,
        horizon=horizon,
        sim=sim,
    )
    with reported(ValueError, RuntimeError):
        with progress_bar(f"eval {'EMA' if ema else policy if policy == 'expert' else 'base'}") as bar:
            if variant is None:
                results = evaluate(
                    policy, suite, eaug=_eaug(eaug_magnitude), progress=bar, env_batch=env_batch, **common
                )
            else:
                from seil_core.robustness import evaluate_variant

                results = evaluate_variant(policy, suite, variant, progress=bar, **common)
    where = suite if variant is None else f"{suite}_{variant}"
    table = Table(
        title=f"{results['policy']} on {where} ({results['initial_states']} initial states)", title_justify="left"
    )
    for col in ("task", "name", "success", "SR %", "failures"):
        table.add_column(col, justify="left" if col in ("name", "failures") else "right")
    for t in results["tasks"]:
        table.add_row(
            str(t["task_index"]),
            t["task_name"],
            f"{t['successes']}/{t['episodes']}",
            f"{100 * t['success_rate']:.1f}",
            ", ".join(f"{k} {n}" for k, n in t["failures"].items()),
        )
    table.add_row("", "mean", "", f"{100 * results['mean_success_rate']:.1f}", "")
    Console().print(table)
    for index, why in (results.get("tasks_skipped") or {}).items():
        typer.echo(f"task {index} not scored: {why}")
    if out:
        write_results(results, out)
        typer.echo(f"wrote {out}")
    if results["videos"]:
        typer.echo(f"{len(results['videos'])} videos in {video_dir}")


# ------------------------------------------------------------ expert demos, LIBERO's own demos
@app.command("demos")
def demos(
    suite: str = typer.Option(..., help=SUITE_HELP),
    shots: int = typer.Option(..., min=1, help="Successful expert demos per task (N in the paper: 1, 2, 4, 8)."),
    out: Path = typer.Option(..., help="Output trajectory store (a folder)."),
    tasks: str | None = typer.Option(None, help="Comma-separated task indices or names (default: all ten)."),
    obs: str = typer.Option(
        "state", help="Observation mode: 'state' (proprio + object poses) or 'rgb' (cameras + proprio)."
    ),
    image_size: int = typer.Option(128, help="Camera resolution in rgb mode (pixels)."),
    eaug_magnitude: float = typer.Option(
        0.0,
        "--eaug-magnitude",
        help="E_aug magnitude in metres on top of the demos' start states (0: none).",
    ),
    eaug: float | None = deprecated_alias("--eaug"),
    seed: int = typer.Option(0, help="Seed of the start placements (it chooses the demo set) and the E_aug offsets."),
    starts: str = typer.Option(
        "sampled",
        help="Where demos start: 'sampled', fresh placements of the task's BDDL regions chosen by --seed (never "
        "an official initial state, which evaluation uses), or 'official', official initial states 0, 1, ... "
        "(then an evaluation on the official states includes the demos' own scenes).",
    ),
    workers: int = typer.Option(2, min=1, help="Simulator worker processes."),
    overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
    sim: str = sim_option(),
) -> None:
    """Scripted-expert demos: N successes per task, each from its own start state (fresh placements by
    default; see --starts)."""
    from rich.console import Console

    from seil_core.demos import generate_demos

    eaug_magnitude = eaug_magnitude_of(eaug_magnitude, eaug, "--eaug")
    console = Console(stderr=True)
    with reported(ValueError, FileExistsError):
        store = generate_demos(
            suite,
            shots,
            out,
            tasks=parse_tasks(tasks),
            obs=obs,
            image_size=image_size,
            eaug=_eaug(eaug_magnitude),
            seed=seed,
            workers=workers,
            starts=starts,
            overwrite=overwrite,
            progress=lambda msg: console.print(f"[dim]{msg}[/dim]"),
            sim=sim,
        )
    console.print(f"wrote {len(store)} expert demos ({store.n_steps} steps) to {out}")


@app.command("import-libero")
def import_libero_cmd(
    files: list[Path] = typer.Argument(..., help="Official LIBERO HDF5 demo files (one per task)."),
    shots: int = typer.Option(..., min=1, help="Demos per task, spread evenly over each file."),
    out: Path = typer.Option(..., help="Output trajectory store."),
    obs: str = typer.Option(
        "rgb",
        help="'rgb': copy the recorded cameras + proprio; 'state': replay the recorded sim states to compute "
        "state observations.",
    ),
    overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
) -> None:
    """Convert official LIBERO HDF5 demos into a trajectory store (source: expert)."""
    from seil_core.libero_import import import_libero

    with reported(ValueError):
        store = import_libero(
            files, out, shots=shots, obs=obs, overwrite=overwrite, progress=lambda msg: typer.echo(msg, err=True)
        )
    typer.echo(f"imported {len(store)} demos ({store.n_steps} steps) into {out}")


# ------------------------------------------------------------------------- runs (flows, Prefect)
@app.command("evolve")
def evolve_cmd(
    config: Path = typer.Option(..., help="Run config YAML (see configs/)."),
    name: str | None = typer.Option(
        None, help="Run name: artifacts go to ROOT/runs/NAME (default: the config's file name)."
    ),
    root: str = typer.Option("artifacts", help="Artifact root folder (local or a shared mount)."),
    dask_address: str | None = typer.Option(
        None, help="Run the rounds' stages on a Dask cluster (tcp://HOST:PORT; see deploy/README.md)."
    ),
    dask_local: int = typer.Option(0, help="Run the rounds' stages on a local Dask cluster of N worker processes."),
) -> None:
    """Run a SEIL evolution locally; re-running the same command resumes it.

    Uses Prefect's temporary local API (no server needed). Finished stages come back cached; a
    stage whose artifact was deleted or overwritten re-runs, and so does everything after it."""
    from seil_core.config import RunConfig

    with reported():
        cfg = RunConfig.from_yaml(config)
    from flows.evolve import run_root

    with reported():
        run_root(root)
    prefect_env(root)
    exit_on_sigterm()
    from flows.evolve import evolve

    with reported(), temporary_api():
        summary = evolve(cfg, name=name or config.stem, root=root, dask_address=dask_address, dask_local=dask_local)
    typer.echo("")
    for r in summary["rounds"]:
        cached = [s for s, v in r["stages"].items() if v["cached"]]
        typer.echo(
            f"round {r['round']}: SR base {100 * r['success_rate']['base']:.1f}%  "
            f"EMA {100 * r['success_rate']['ema']:.1f}%" + (f"  (cached: {', '.join(cached)})" if cached else "")
        )
    typer.echo(
        f"run folder: {summary['run_dir']}  wall {summary['wall_seconds']:.0f} s  "
        f"Prefect share {100 * summary['prefect_share']:.1f}%"
    )


@app.command("sweep")
def sweep_cmd(
    config: Path = typer.Option(..., help="Sweep config YAML (see configs/sweeps/)."),
    root: str = typer.Option("artifacts", help="Artifact root folder."),
    seeds: list[int] | None = typer.Option(
        None, "--seed", help="Run only this seed (repeatable); default: all of the sweep's."
    ),
    suites: list[str] | None = typer.Option(
        None, "--suite", help="Run only this suite (repeatable); default: all of the sweep's."
    ),
    shots: list[int] | None = typer.Option(
        None, "--shots", help="Run only this number of demos per task (repeatable); default: all of the sweep's."
    ),
    rows: list[str] | None = typer.Option(
        None, "--row", help="Run only this ablation row (repeatable, a name under the sweep's rows:); default: all."
    ),
    done_in: Path | None = typer.Option(
        None,
        help="Also count as finished a run whose records are in DIR/runs/<run>/ (for example results/, the "
        "committed copies), finished with the same config by the current stage code: a fresh clone then "
        "reruns only what is not committed.",
    ),
    dry_run: bool = typer.Option(False, help="List the runs and whether each is finished, run nothing."),
) -> None:
    """Run a sweep: the product of suites x shots x ablation rows x seeds, each an evolve run with its
    own folder (seed-major order). Re-running skips finished runs and resumes the rest; stages that
    runs share (the same config, inputs and code) are computed once and copied."""
    from flows.evolve import run_root
    from flows.sweep import collected_in, finished, load_sweep, not_selected

    with reported():
        run_root(root)
        _, runs = load_sweep(config)
    for what, asked, valid in (
        ("--seed", seeds, sorted({r.seed for r in runs})),
        ("--suite", suites, list(dict.fromkeys(r.suite for r in runs))),
        ("--shots", shots, sorted({r.shots for r in runs})),
        ("--row", rows, list(dict.fromkeys(r.row for r in runs))),
    ):
        bad = [a for a in asked or [] if a not in valid]
        if bad:
            fail(
                f"{what} {', '.join(map(str, bad))}: not in {config} (its values: {', '.join(map(str, valid))})",
                BAD_INPUT,
            )
    if dry_run:
        from seil_core.artifacts import ArtifactRoot

        artifacts = ArtifactRoot(root)
        for r in runs:
            done = finished(Path(artifacts.run_dir(r.run)), r.config) or collected_in(done_in, r)
            skipped = not_selected(r, seeds, suites, shots, rows)
            state = (
                "finished"
                if done
                else f"not run ({' and '.join(skipped)} not selected)"
                if skipped
                else "to run"
                if done is False
                else "to rerun"
            )
            typer.echo(
                f"{state:<8}  {r.run}"
                + (
                    "  (finished by other stage code; only changed stages recompute)"
                    if done is None and not skipped
                    else ""
                )
            )
        return
    prefect_env(root)
    exit_on_sigterm()
    from flows.sweep import sweep

    with reported(), temporary_api():
        record = sweep(
            str(config),
            root=root,
            seeds=seeds,
            suites=suites,
            shots=shots,
            done_in=str(done_in) if done_in is not None else None,
            rows=rows,
        )
    typer.echo("")
    for entry in record["runs"]:
        typer.echo(f"{entry['status']:<10.10}  {entry['run']}")
    typer.echo(
        f"sweep record: {Path(root) / 'sweeps' / record['name'] / 'sweep.json'}  "
        f"(tables: seil report {Path(root) / 'sweeps' / record['name']})"
    )


@app.command("serve")
def serve_cmd(
    port: int = typer.Option(4200, help="Port of the Prefect server (UI at http://127.0.0.1:PORT)."),
    config: Path = typer.Option(Path("configs/demo.yaml"), help="Default parameters of the evolve deployment."),
    cron: str | None = typer.Option(None, help="Schedule the evolve deployment, e.g. '0 2 * * *' (nightly)."),
    root: str = typer.Option("artifacts", help="Artifact root (PREFECT_HOME lives under it)."),
) -> None:
    """Start a Prefect server on 127.0.0.1 and serve the evolve, eval and demos deployments."""
    from seil_core.config import RunConfig

    with reported():
        default = RunConfig.from_yaml(config)
    prefect_env(root)
    os.environ["PREFECT_API_URL"] = f"http://127.0.0.1:{port}/api"
    from flows.serve import deployments, start_server

    log = Path(os.environ["PREFECT_HOME"]) / "server.log"
    proc = start_server(port, log)
    typer.echo(f"Prefect UI: http://127.0.0.1:{port}  (server log: {log})")
    try:
        from prefect import serve

        serve(*deployments(default, cron=cron, root=root))
    finally:
        proc.terminate()
        proc.wait(30)


@app.command("report")
def report_cmd(
    folder: Path = typer.Argument(
        ...,
        help="A run folder (ROOT/runs/NAME, with summary.json) or a sweep folder (ROOT/sweeps/NAME, with sweep.json).",
    ),
    out: Path | None = typer.Option(
        None,
        help="Folder for report.md, the CSVs and the plots (default: FOLDER itself; a run's own report.md is "
        "replaced by this fuller one).",
    ),
) -> None:
    """Tables of finished runs: Table I (baseline vs SEIL per suite and shot), the ablation rows round
    by round, the paper's orderings checked, per-round success rates, time per stage; the same as CSV,
    and SR-per-round plots.

    Every success rate comes with its 95% Wilson interval and episode count (pooled over seeds, each
    seed's rate beside it). Each ordering is checked on per-episode outcomes paired by (initial
    state, E_aug offsets), per seed: the mean difference with its 95% interval (a bootstrap over
    seeds, then episodes, widened to Student's t over the seeds' differences where that is wider),
    each seed's pair and the minimum detectable difference. Verdict: agrees only when the interval
    lies above 0, disagrees when below 0, inconclusive otherwise.

    Reads only the JSON files, so it works on runs copied from elsewhere; a sweep's unfinished or
    failed runs are listed as missing. Prints the markdown."""
    from flows.report import report

    with reported():
        md = report(folder, out)
    typer.echo(md)


def main() -> None:
    # A deprecation the user can act on (a config's flat field names) is one line on stderr, as
    # every other notice of this CLI; other warnings keep Python's format.
    default_show = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, FutureWarning):
            typer.echo(f"warning: {message}", err=True)
        else:
            default_show(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    app()


if __name__ == "__main__":
    main()
