"""Commands over SEIL's own artifacts (stores, checkpoints); registered on the `seil` app."""
from __future__ import annotations

import json
from typing import Optional

import typer


def _fail(err: Exception) -> None:
    typer.echo(f"error: {err}", err=True)
    raise typer.Exit(2)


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
    console.print(f"{s['episodes']} episodes, {s['steps']} steps, {s['successes']} successes, {s['scored']} scored, "
                  f"{s['bytes_on_disk'] / 1e6:.2f} MB on disk", soft_wrap=True)
    console.print(f"fingerprint: {s['fingerprint'] or '(not finished: no checksum manifest, cannot be verified)'}",
                  soft_wrap=True)
    if s["manifest_files"]:
        console.print(f"checksum manifest: {s['manifest_files']} files; their list and sizes checked on open, "
                      "their bytes as they are read (--verify: all of them now)", soft_wrap=True)
    for title, rows in (("task", s["per_task"]), ("source", s["per_source"]), ("round", s["per_round"])):
        table = Table(title=f"per {title}", title_justify="left")
        for col in (title, *(["name"] if title == "task" else []), "episodes", "steps", "successes"):
            table.add_column(col, justify="left" if col in ("name", "source") else "right")
        for key, row in rows.items():
            table.add_row(key, *([row["name"]] if title == "task" else []),
                          *(str(row[c]) for c in ("episodes", "steps", "successes")))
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
        typer.echo(f"error: {' '.join(str(err).split())}", err=True)
        raise typer.Exit(1)
    if problems:
        typer.echo(f"error: {path}: damaged store, {len(problems)} file(s) differ from its checksum manifest:", err=True)
        for p in problems:
            typer.echo(f"  {p}", err=True)
        raise typer.Exit(1)
    files = store.summary()["manifest_files"]
    typer.echo(f"verified: all {files} files match the checksum manifest ({time.perf_counter() - t0:.1f} s)")


def register(app: typer.Typer) -> None:
    """Add this layer's commands to `app`."""

    # ---- selector, selection, pool (seil_core/selector.py, selection.py, pool.py)
    selector_app = typer.Typer(help="The trajectory selector: train it on expert demos, score rollouts.",
                               no_args_is_help=True)
    pool_app = typer.Typer(help="The pool the policy trains on: expert demos + selected rollouts.",
                           no_args_is_help=True)
    app.add_typer(selector_app, name="selector")
    app.add_typer(pool_app, name="pool")

    def _one_line(err: Exception) -> None:
        typer.echo(f"error: {' '.join(str(err).split())}", err=True)
        raise typer.Exit(2)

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
        import pydantic

        from seil_core.selector import SelectorConfig, SelectorError, describe, train_selector
        from seil_core.store import StoreError

        try:
            config = SelectorConfig(variant=variant, epochs=epochs, holdout_per_task=holdout, image_size=image_size,
                                    pretrained_path=pretrained, seed=seed)
            d = describe(train_selector(demos, out, config, val_path=val,
                                        progress=lambda msg: typer.echo(msg, err=True)))
        except (pydantic.ValidationError, SelectorError, StoreError) as err:
            _one_line(err)
        val_text = (f", val accuracy {100 * d['val_accuracy']:.1f}% on {d['val_episodes']} demos ({d['val_source']})"
                    if d["val_accuracy"] is not None else ", no validation data")
        typer.echo(f"{out}: {variant} selector over {len(d['task_names'])} tasks, {d['demos']['episodes']} demos, "
                   f"{d['train_seconds']:.0f} s; train accuracy {100 * d['train_accuracy']:.1f}%{val_text}")

    @selector_app.command("score")
    def selector_score(
        selector: str = typer.Option(..., "--selector", help="Selector folder (from `seil selector train`)."),
        rollouts: str = typer.Option(..., "--rollouts", help="Recorded rollouts store."),
        out: str = typer.Option(..., "--out", help="Scored copy of the rollouts (replaced if it exists)."),
    ) -> None:
        """Set each rollout's confidence: the selector's probability of the rollout's own task."""
        from seil_core.selector import SelectorError, score
        from seil_core.store import StoreError

        try:
            store = score(selector, rollouts, out)
        except (SelectorError, StoreError) as err:
            _one_line(err)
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
        from seil_core.selection import SelectionError, select
        from seil_core.store import StoreError, TrajectoryStore

        try:
            store = select(scored, out, k=k, scheme=scheme, seed=seed)
            src = TrajectoryStore.open(scored)
        except (SelectionError, StoreError) as err:
            _one_line(err)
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
        from seil_core.store import StoreError, TrajectoryStore

        try:
            n_pool, n_add = len(TrajectoryStore.open(pool)), len(TrajectoryStore.open(add))
            store = merge(pool, add, out)
        except StoreError as err:
            _one_line(err)
        new = len(store) - n_pool
        typer.echo(f"{out}: {n_pool} + {new} new ({n_add - new} already in the pool) = {len(store)} episodes")

    # ---- policy training (seil_core/train.py)
    @app.command("train")
    def train_cmd(
        pool: str = typer.Option(..., "--pool", help="Trajectory store to train on (its successful episodes)."),
        out: str = typer.Option(..., "--out", help="Folder for checkpoint-latest.pt and checkpoint-<step>.pt."),
        preset: str = typer.Option("cpu", "--preset", help="Policy config preset: cpu or paper (BAKU)."),
        steps: Optional[int] = typer.Option(None, "--steps", help="Optimizer steps (default: the preset's)."),
        seed: int = typer.Option(0, "--seed", help="Seed for initialisation, batches and dropout."),
        resume: bool = typer.Option(True, "--resume/--no-resume", help="Continue from OUT/checkpoint-latest.pt."),
    ) -> None:
        """Train the BAKU policy and its EMA copy on a pool; prints the final checkpoint."""
        from seil_core.policy import PolicyError
        from seil_core.train import train

        try:
            ckpt = train(pool, out, preset=preset, steps=steps, seed=seed, resume=resume)
        except PolicyError as err:
            typer.echo(f"error: {' '.join(str(err).split())}", err=True)
            raise typer.Exit(2)
        typer.echo(str(ckpt))

    @app.command("inspect")
    def inspect(
        path: str = typer.Argument(..., help="Trajectory store: a local path or an fsspec URL."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
        verify: bool = typer.Option(False, "--verify", help="Also read every byte of the store and check it "
                                    "against its checksum manifest; exit 1 on damage (or if it is not finished)."),
    ) -> None:
        """Summarise a trajectory store: counts, keys, size; with --verify, check all of it.

        Episodes, steps and successes per task, source and round; keys and shapes; bytes on disk;
        the fingerprint once the store is finished. Opening a finished store already checks its
        files' list and sizes against the manifest written when it was finished (a missing or
        truncated chunk is an error, exit 2); --verify also hashes every byte, so an altered chunk
        is found too, and lists every damaged chunk with the episodes it holds (exit 1).
        """
        from seil_core.store import StoreDamage, StoreError

        try:
            _inspect(path, as_json)
        except StoreDamage as err:
            typer.echo(f"error: {' '.join(str(err).split())}", err=True)
            raise typer.Exit(1)
        except StoreError as err:
            _fail(err)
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
        first_frame_key: Optional[str] = typer.Option(None, help="Image key for first frames (default: first uint8 image key)."),
    ) -> None:
        """Import a diffusion_policy ReplayBuffer as a store.

        Reads a Zarr (v2 or v3) group with data/<key> arrays and meta/episode_ends.
        """
        from seil_core.store import StoreError, import_replay_buffer

        try:
            store = import_replay_buffer(src, out, task_index=task_index, task_name=task_name,
                                         instruction=instruction, source=source, action_key=action_key,
                                         first_frame_key=first_frame_key)
        except StoreError as err:
            _fail(err)
        typer.echo(f"{out}: {len(store)} episodes, {store.n_steps} steps, fingerprint {store.fingerprint}")

    policy_help = ("Policy checkpoint written by `seil train`, or 'expert': the scripted expert as a "
                   "reference actor (checks the pipeline; not a learned policy).")
    perturb_help = "E_aug magnitude in metres: max |dx|, |dy| of each object's initial offset (0: off)."
    tasks_help = "Comma-separated task indices or names (default: every task of the suite the policy knows)."

    @app.command("rollout")
    def rollout(
        policy: str = typer.Option(..., help=policy_help),
        ema: bool = typer.Option(False, "--ema", help="Roll out the checkpoint's EMA weights (M_aug)."),
        suite: str = typer.Option(..., help="LIBERO suite: libero_spatial, libero_object, libero_goal, libero_10."),
        tasks: Optional[str] = typer.Option(None, help=tasks_help),
        episodes: int = typer.Option(25, min=1, help="Episodes per task (paper: 25 per model per round)."),
        perturb: float = typer.Option(0.0, min=0.0, max=0.2, help=perturb_help),
        workers: int = typer.Option(2, min=1, help="Simulator worker processes."),
        round_: int = typer.Option(0, "--round", min=0, help="Evolution round recorded on every episode."),
        seed: int = typer.Option(0, min=0, help="Seed of the E_aug offsets."),
        horizon: Optional[int] = typer.Option(None, min=1, help="Policy steps per episode (default: the suite's, 600)."),
        out: str = typer.Option(..., help="Trajectory store to write (every episode, success or not)."),
        overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
    ) -> None:
        """Recorded rollouts: every episode of the policy, success or not, into a store."""
        from envs.cli import parse_tasks
        from envs.eaug import EAug
        from seil_core.rollout import progress_bar, record_rollouts

        try:
            with progress_bar(f"rollout {'EMA' if ema else policy if policy == 'expert' else 'base'}") as bar:
                store = record_rollouts(policy, suite, ema=ema, tasks=parse_tasks(tasks), episodes=episodes,
                                        eaug=EAug(magnitude=perturb) if perturb > 0 else None, round=round_,
                                        workers=workers, seed=seed, out=out, horizon=horizon,
                                        overwrite=overwrite, progress=bar)
        except (ValueError, FileExistsError, RuntimeError) as err:
            _fail(type(err)(" ".join(str(err).split())))
        wins = sum(m.success for m in store.metas())
        typer.echo(f"{out}: {len(store)} episodes ({wins} successes), {store.n_steps} steps, "
                   f"fingerprint {store.fingerprint}")

    @app.command("eval")
    def eval_(
        policy: str = typer.Option(..., help=policy_help),
        ema: bool = typer.Option(False, "--ema", help="Evaluate the checkpoint's EMA weights (M_aug)."),
        suite: str = typer.Option(..., help="LIBERO suite: libero_spatial, libero_object, libero_goal, libero_10."),
        tasks: Optional[str] = typer.Option(None, help=tasks_help),
        episodes: int = typer.Option(50, min=1, help="Episodes per task; episode j starts from official initial state j (LIBERO: 50)."),
        perturb: float = typer.Option(0.0, min=0.0, max=0.2, help=perturb_help + " Robustness view, not LIBERO's protocol."),
        videos: int = typer.Option(0, min=0, help="MP4s of the agentview camera of the first N episodes per task."),
        video_dir: Optional[str] = typer.Option(None, help="Folder for videos (default: beside --out, or ./eval-videos)."),
        workers: int = typer.Option(2, min=1, help="Simulator worker processes."),
        seed: int = typer.Option(0, min=0, help="Seed of the E_aug offsets."),
        horizon: Optional[int] = typer.Option(None, min=1, help="Override the suite's horizon (600): quick checks only."),
        out: Optional[str] = typer.Option(None, help="Write the results as JSON here."),
        overwrite: bool = typer.Option(False, help="Replace OUT if it exists."),
    ) -> None:
        """Success rate per task and mean, by LIBERO's protocol (official initial states)."""
        from pathlib import Path

        from rich.console import Console
        from rich.table import Table

        from envs.cli import parse_tasks
        from envs.eaug import EAug
        from seil_core.evaluate import evaluate, write_results
        from seil_core.rollout import progress_bar

        if out and Path(out).exists() and not overwrite:
            _fail(FileExistsError(f"{out}: already exists (pass --overwrite to replace it)"))
        if videos and video_dir is None:
            video_dir = str(Path(out).with_suffix("")) + "-videos" if out else "eval-videos"
        try:
            with progress_bar(f"eval {'EMA' if ema else policy if policy == 'expert' else 'base'}") as bar:
                results = evaluate(policy, suite, ema=ema, tasks=parse_tasks(tasks), episodes=episodes,
                                   eaug=EAug(magnitude=perturb) if perturb > 0 else None, workers=workers,
                                   videos=videos, video_dir=video_dir, seed=seed, horizon=horizon,
                                   progress=bar)
        except (ValueError, RuntimeError) as err:
            _fail(type(err)(" ".join(str(err).split())))
        table = Table(title=f"{results['policy']} on {suite} ({results['initial_states']} initial states)",
                      title_justify="left")
        for col in ("task", "name", "success", "SR %", "failures"):
            table.add_column(col, justify="left" if col in ("name", "failures") else "right")
        for t in results["tasks"]:
            table.add_row(str(t["task_index"]), t["task_name"], f"{t['successes']}/{t['episodes']}",
                          f"{100 * t['success_rate']:.1f}", ", ".join(f"{k} {n}" for k, n in t["failures"].items()))
        table.add_row("", "mean", "", f"{100 * results['mean_success_rate']:.1f}", "")
        Console().print(table)
        if out:
            write_results(results, out)
            typer.echo(f"wrote {out}")
        if results["videos"]:
            typer.echo(f"{len(results['videos'])} videos in {video_dir}")
