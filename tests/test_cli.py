"""The `seil` command line (flows/cli.py): every command answers --help; expected failures end in ONE
line `error: <message>` with exit code 2 (bad input) or 1 (a failure); the E_aug magnitude is
--eaug-magnitude everywhere, the old flags still work with a deprecation notice. No simulator runs
here: the functions the commands call are replaced."""

from __future__ import annotations

import pydantic
import pytest
import typer
from typer.testing import CliRunner

from flows import cli
from flows.cli import app

COMMANDS = [
    ["selector", "train"],
    ["selector", "score"],
    ["select"],
    ["pool", "merge"],
    ["train"],
    ["inspect"],
    ["import-replay"],
    ["import-lerobot"],
    ["export"],
    ["rollout"],
    ["eval"],
    ["variants"],
    ["demos"],
    ["import-libero"],
    ["evolve"],
    ["sweep"],
    ["serve"],
    ["report"],
]


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_command_has_help(command):
    res = CliRunner().invoke(app, [*command, "--help"])
    assert res.exit_code == 0, res.output
    assert "--perturb" not in res.output and ("--eaug " not in res.output)  # hidden aliases


def test_eaug_magnitude_is_one_flag():
    for command in ("rollout", "eval", "demos"):
        assert "--eaug-magnitude" in CliRunner().invoke(app, [command, "--help"], terminal_width=200).output


def _raises(err):
    def run(*args, **kwargs):
        raise err

    return run


def _error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("error: ")]


def _validation_error() -> pydantic.ValidationError:
    class M(pydantic.BaseModel):
        x: int

    try:
        M(x="nope")
    except pydantic.ValidationError as e:
        return e


def _errors():
    from envs.eaug import EAugError
    from flows.report import ReportError
    from seil_core.config import ConfigError
    from seil_core.demos import DemoError
    from seil_core.errors import PolicyError
    from seil_core.libero_import import LiberoImportError
    from seil_core.selection import SelectionError
    from seil_core.selector import SelectorError
    from seil_core.store import StoreDamage, StoreError

    return [
        (StoreError("s.zarr: no such store"), 2),
        (StoreDamage("s.zarr: chunk 0\n altered"), 1),
        (SelectorError("bad"), 2),
        (SelectionError("bad"), 2),
        (ConfigError("bad"), 2),
        (PolicyError("bad"), 2),
        (LiberoImportError("bad"), 2),
        (ReportError("bad"), 2),
        (DemoError("not enough"), 1),
        (EAugError("no placement"), 1),
        (_validation_error(), 2),
    ]


def test_every_project_error_is_a_seil_error():
    from envs.errors import SeilError
    from seil_core import actors, errors, policy

    assert errors.SeilError is SeilError and actors.PolicyError is policy.PolicyError is errors.PolicyError
    assert issubclass(errors.PolicyError, ValueError)
    for err, code in _errors():
        assert isinstance(err, SeilError) or isinstance(err, pydantic.ValidationError)
        assert cli.exit_code(err) == code, err
    assert cli.exit_code(RuntimeError("every episode lost")) == 1 and cli.exit_code(ValueError("x")) == 2
    assert cli.exit_code(FileExistsError("x")) == 2 and cli.exit_code("a message") == 2


@pytest.mark.parametrize("err, code", _errors(), ids=lambda x: type(x).__name__ if isinstance(x, Exception) else "")
def test_an_expected_failure_is_one_line_and_its_code(monkeypatch, tmp_path, err, code):
    import seil_core.pool
    import seil_core.store

    monkeypatch.setattr(seil_core.pool, "merge", _raises(err))
    monkeypatch.setattr(seil_core.store.TrajectoryStore, "open", classmethod(lambda cls, p: []))  # to reach merge()
    monkeypatch.setattr(cli, "_inspect", _raises(err))
    for args in (["inspect", "x.zarr"], ["pool", "merge", "--pool", "a", "--add", "b", "--out", "c"]):
        res = CliRunner().invoke(app, args)
        assert res.exit_code == code, res.output
        assert len(res.output.strip().splitlines()) == 1 and _error_lines(res.output) == [
            f"error: {' '.join(str(err).split())}"
        ], res.output


def test_a_bug_is_not_an_expected_failure(monkeypatch):
    monkeypatch.setattr(cli, "_inspect", _raises(KeyError("bug")))
    res = CliRunner().invoke(app, ["inspect", "x.zarr"])
    assert res.exit_code == 1 and isinstance(res.exception, KeyError)


def test_fail_and_reported():
    with pytest.raises(typer.Exit) as e:
        cli.fail("two\n  lines", details=["a", "b"])
    assert e.value.exit_code == 2
    with pytest.raises(typer.Exit) as e:
        with cli.reported(RuntimeError):
            raise typer.Exit(0)  # click's exits are RuntimeErrors: passed through untouched
    assert e.value.exit_code == 0
    with pytest.raises(ValueError):
        with cli.reported():  # a ValueError only where a command names it
            raise ValueError("x")


@pytest.fixture
def calls(monkeypatch):
    """rollout, eval and demos with the functions they call recorded instead of run."""
    from contextlib import nullcontext

    import seil_core.demos
    import seil_core.evaluate
    import seil_core.rollout

    seen = {}
    store = type("S", (), {"metas": lambda self: [], "n_steps": 0, "fingerprint": "fp", "__len__": lambda self: 0})()

    def record(name, value):
        def run(*args, **kwargs):
            seen[name] = kwargs["eaug"]
            return value

        return run

    results = {"policy": "expert", "initial_states": "official", "tasks": [], "mean_success_rate": 0.0, "videos": []}
    monkeypatch.setattr(seil_core.rollout, "record_rollouts", record("rollout", store))
    monkeypatch.setattr(seil_core.rollout, "progress_bar", lambda label: nullcontext(None))
    monkeypatch.setattr(seil_core.evaluate, "evaluate", record("eval", results))
    monkeypatch.setattr(seil_core.demos, "generate_demos", record("demos", store))
    return seen


BASE = {
    "rollout": ["rollout", "--policy", "expert", "--suite", "libero_object", "--out", "r.zarr"],
    "eval": ["eval", "--policy", "expert", "--suite", "libero_object"],
    "demos": ["demos", "--suite", "libero_object", "--shots", "1", "--out", "d.zarr"],
}
OLD = {"rollout": "--perturb", "eval": "--perturb", "demos": "--eaug"}


@pytest.mark.parametrize("command", list(BASE))
def test_eaug_magnitude_and_its_deprecated_alias(calls, command):
    runner = CliRunner()
    res = runner.invoke(app, [*BASE[command], "--eaug-magnitude", "0.02"])
    assert res.exit_code == 0, res.output
    assert calls[command].magnitude == 0.02 and "deprecated" not in res.output
    res = runner.invoke(app, BASE[command])
    assert res.exit_code == 0 and calls[command] is None, res.output
    res = runner.invoke(app, [*BASE[command], OLD[command], "0.01"])
    assert res.exit_code == 0, res.output
    assert calls[command].magnitude == 0.01
    assert f"warning: {OLD[command]} is deprecated; use --eaug-magnitude" in res.output
    res = runner.invoke(app, [*BASE[command], OLD[command], "0.01", "--eaug-magnitude", "0.02"])
    assert res.exit_code == 2 and _error_lines(res.output) == [
        f"error: {OLD[command]} 0.01 and --eaug-magnitude 0.02: two E_aug magnitudes given; pass only --eaug-magnitude"
    ], res.output


@pytest.mark.parametrize("command", ["evolve", "sweep"])
def test_object_store_roots_are_refused_for_runs(tmp_path, command):
    """Runs need a folder: `seil evolve`, and the evolve and sweep flows a deployment calls, refuse
    an object-store root with one line saying why (exit 2), before anything runs."""
    from flows.evolve import RootError, run_root

    cfg = tmp_path / "c.yaml"
    cfg.write_text("tasks: [0, 1]\n")
    res = CliRunner().invoke(app, [command, "--config", str(cfg), "--root", "memory://seil"])
    assert res.exit_code == 2, res.output
    assert "error: root memory://seil: runs need a folder" in res.output
    with pytest.raises(RootError, match="not yet for runs"):
        run_root("s3://bucket/seil")
    assert run_root("file://" + str(tmp_path)).url == str(tmp_path)
