"""Records and reports hold paths relative to the folder of the file that holds them, never a
machine's absolute path (seil_core/artifacts.py): stage manifests, the stage index, summary.json,
sweep.json and the evaluation JSONs. A root or a run / sweep folder moved or copied elsewhere keeps
its cache and its reports; records written with absolute paths are still read."""

from __future__ import annotations

import json
import os
import pickle
import shutil
from pathlib import Path

import pytest
from conftest import TINY_RUN
from typer.testing import CliRunner

from flows.caching import (
    Artifact,
    copy_artifact,
    find_reusable,
    make_artifact,
    manifest_path,
    record_output,
    valid_output,
    write_manifest,
)
from flows.report import report
from seil_core.artifacts import RecordPath, relative, resolve, write_json

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results"
ARCHIVE = RESULTS / "archive" / "old-protocol"  # the sweeps these tests copy: records of the old protocol


def _texts(root: Path) -> str:
    """Every JSON file under `root`, concatenated."""
    return "\n".join(p.read_text() for p in sorted(root.rglob("*.json")))


def test_record_paths_are_written_relative_to_the_file_and_kept_as_given_in_memory(tmp_path):
    ckpt = tmp_path / "runs" / "a" / "round-000" / "policy" / "checkpoint-2.pt"
    label = RecordPath(ckpt, " (EMA)")
    assert label == f"{ckpt} (EMA)" and label.path == str(ckpt)  # what code and messages see
    assert (
        pickle.loads(pickle.dumps(label)).relative_to_folder(tmp_path)
        == "runs/a/round-000/policy/checkpoint-2.pt (EMA)"
    )
    data = {
        "policy": label,
        "videos": [RecordPath(tmp_path / "runs" / "a" / "v.mp4")],
        "other": RecordPath(tmp_path / "runs" / "b"),
        "url": RecordPath("s3://bucket/seil/runs/a"),
        "plain": str(ckpt),  # a str that is no RecordPath is written as it is
    }
    f = write_json(tmp_path / "runs" / "a" / "round-000" / "eval-ema.json", data)
    assert json.loads(f.read_text()) == {
        "policy": "policy/checkpoint-2.pt (EMA)",
        "videos": ["../v.mp4"],
        "other": "../../b",
        "url": "s3://bucket/seil/runs/a",
        "plain": str(ckpt),
    }
    assert relative(tmp_path / "x", tmp_path) == "x"
    assert resolve("../../b", tmp_path / "runs" / "a" / "r") == str(tmp_path / "runs" / "b")
    assert resolve("/elsewhere/b", tmp_path) == "/elsewhere/b"  # absolute (an older record): as it is


def _policy(root: Path, run: str, weights: bytes = b"w") -> Artifact:
    out = root / "runs" / run / "round-000" / "policy"
    out.mkdir(parents=True)
    (out / "checkpoint-2.pt").write_bytes(weights)
    return make_artifact("checkpoint", out, started=1.0, seconds=2.0, checkpoint=str(out / "checkpoint-2.pt"), steps=2)


def test_manifest_and_index_survive_moving_the_root(tmp_path):
    root = tmp_path / "one" / "artifacts"
    a = _policy(root, "a")
    write_manifest(a, "k")
    index = root / "stage-index"
    record_output(index, "k", a.path)
    text = _texts(root)
    assert str(tmp_path) not in text, text
    manifest = json.loads(manifest_path(a.path).read_text())["artifact"]
    assert (manifest["path"], manifest["info"]) == ("policy", {"checkpoint": "policy/checkpoint-2.pt", "steps": 2})
    assert json.loads((index / "k.json").read_text()) == ["../runs/a/round-000/policy"]

    moved = tmp_path / "two" / "elsewhere"
    moved.parent.mkdir()
    shutil.move(root, moved)
    out = moved / "runs" / "a" / "round-000" / "policy"
    found = valid_output(out, "k")
    assert found is not None and found.path == str(out) and found.fingerprint == a.fingerprint
    assert found.info == {"checkpoint": str(out / "checkpoint-2.pt"), "steps": 2}
    assert valid_output(out, "other-key") is None

    # another run of the moved root with the same key copies it; its records point at its own copy
    b_out = moved / "runs" / "b" / "round-000" / "policy"
    src = find_reusable(moved / "stage-index", "k", b_out)
    assert src is not None and src.path == str(out)
    b = copy_artifact(src, b_out, started=3.0, seconds=0.1)
    write_manifest(b, "k")
    record_output(moved / "stage-index", "k", b_out)
    again = valid_output(b_out, "k")
    assert (
        again is not None
        and again.reused_from == str(out)
        and again.info["checkpoint"] == str(b_out / "checkpoint-2.pt")
    )
    recorded = json.loads(manifest_path(b_out).read_text())["artifact"]
    assert (
        recorded["reused_from"] == "../../a/round-000/policy"
        and recorded["info"]["checkpoint"] == "policy/checkpoint-2.pt"
    )
    assert json.loads((moved / "stage-index" / "k.json").read_text()) == [
        "../runs/a/round-000/policy",
        "../runs/b/round-000/policy",
    ]
    assert find_reusable(moved / "stage-index", "k", b_out).path == str(out)  # never the output itself
    assert str(tmp_path) not in _texts(moved)


def test_manifests_and_indexes_with_absolute_paths_are_still_read(tmp_path):
    """Written before paths were relative: absolute, as they are."""
    root = tmp_path / "artifacts"
    a = _policy(root, "a")
    manifest_path(a.path).write_text(json.dumps({"key": "k", "artifact": a.model_dump()}))
    index = root / "stage-index"
    index.mkdir()
    (index / "k.json").write_text(json.dumps([a.path]))
    assert valid_output(a.path, "k") == a
    assert find_reusable(index, "k", root / "runs" / "b" / "round-000" / "policy") == a
    record_output(index, "k", root / "runs" / "b" / "round-000" / "policy")  # an old index grows in the new form
    assert json.loads((index / "k.json").read_text()) == ["../runs/a/round-000/policy", "../runs/b/round-000/policy"]


def test_evaluation_records_its_policy_beside_it(tmp_path):
    from seil_core.actors import ActorSpec
    from seil_core.evaluate import _policy_label, write_results

    ckpt = tmp_path / "runs" / "a" / "round-001" / "policy" / "checkpoint-2.pt"
    label = _policy_label(ActorSpec(str(ckpt), ema=True))
    assert label == f"{ckpt} (EMA)"  # the label shown on the console, as before
    assert _policy_label(ActorSpec("expert")) == "expert"
    f = write_results({"policy": label, "videos": []}, tmp_path / "runs" / "a" / "round-001" / "eval-ema.json")
    assert json.loads(f.read_text())["policy"] == "policy/checkpoint-2.pt (EMA)"


def test_summary_stage_records_are_relative_to_the_run_folder(tmp_path):
    from flows.evolve import _stage_record

    run = tmp_path / "artifacts" / "runs" / "b"
    a = _policy(tmp_path / "artifacts", "a")
    b = copy_artifact(a, run / "round-000" / "policy", started=3.0, seconds=0.1)
    summary = {"run_dir": RecordPath(run), "rounds": [{"stages": {"train-policy": _stage_record(b, cached=False)}}]}
    written = json.loads(write_json(run / "summary.json", summary).read_text())
    assert written["run_dir"] == "."
    assert written["rounds"][0]["stages"]["train-policy"] == {
        "cached": False,
        "reused_from": "../a/round-000/policy",
        "seconds": 0.1,
        "started": 3.0,
        "info": {"checkpoint": "round-000/policy/checkpoint-2.pt", "steps": 2},
        "path": "round-000/policy",
        "fingerprint": a.fingerprint,  # a copy is the same content
    }


def _copy_sweep(dst_root: Path, sweep: str = "cpu-components") -> Path:
    """The committed sweep's records as an artifact root holds them: ROOT/sweeps/S and ROOT/runs/*."""
    src = ARCHIVE / "sweeps" / sweep
    shutil.copytree(src, dst_root / "sweeps" / sweep)
    for entry in json.loads((src / "sweep.json").read_text())["runs"]:
        run = ARCHIVE / "runs" / entry["run"]
        if run.is_dir():
            shutil.copytree(run, dst_root / "runs" / entry["run"])
    return dst_root / "sweeps" / sweep


def _report_files(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(folder.glob("*")) if p.suffix in (".md", ".csv")}


@pytest.mark.parametrize("sweep", ["cpu-components", "cpu-long"])  # cpu-long has missing runs
def test_report_of_a_copied_then_moved_sweep_is_the_committed_one(tmp_path, sweep):
    committed = _report_files(ARCHIVE / "sweeps" / sweep)
    folder = _copy_sweep(tmp_path / "machine-a" / "artifacts", sweep)
    report(folder, tmp_path / "out-a")
    assert _report_files(tmp_path / "out-a") == committed
    moved = tmp_path / "machine-b" / "somewhere" / "else"
    moved.parent.mkdir(parents=True)
    shutil.move(tmp_path / "machine-a" / "artifacts", moved)
    report(moved / "sweeps" / sweep)  # written into the moved sweep folder itself
    assert _report_files(moved / "sweeps" / sweep) == committed
    assert str(tmp_path) not in "".join(committed.values())


def _as_absolute(root: Path, machine: str) -> None:
    """The copied records as an older version wrote them on another machine: absolute paths there."""
    for f in (root / "sweeps").glob("*/sweep.json"):
        d = json.loads(f.read_text())
        for e in d["runs"]:
            e["run_dir"] = f"{machine}/runs/{e['run']}"
        f.write_text(json.dumps(d, indent=1) + "\n")
    for f in (root / "runs").glob("*/summary.json"):
        d = json.loads(f.read_text())
        run_dir = f"{machine}/runs/{f.parent.name}"
        d["run_dir"] = run_dir
        for s in [*d["run_stages"].values(), *(s for r in d["rounds"] for s in r["stages"].values())]:
            for k in ("path", "reused_from"):
                if s.get(k):
                    s[k] = os.path.normpath(os.path.join(run_dir, s[k]))
        f.write_text(json.dumps(d, indent=1) + "\n")


def test_report_reads_records_with_another_machines_absolute_paths(tmp_path):
    committed = _report_files(ARCHIVE / "sweeps" / "cpu-components")
    root = tmp_path / "artifacts"
    folder = _copy_sweep(root)
    _as_absolute(root, "/old-machine/home/someone/artifacts")
    assert "/old-machine/" in (folder / "sweep.json").read_text()
    report(folder, tmp_path / "out")
    assert _report_files(tmp_path / "out") == committed  # reused-from paths shown relative to the run folder


def test_a_run_folder_copied_alone_is_reported_via_the_cli(tmp_path):
    name = "cpu-components-libero_object-1shot-seil-seed0"
    run = tmp_path / "copied" / name
    shutil.copytree(ARCHIVE / "runs" / name, run)
    moved = tmp_path / "moved-here"
    shutil.move(run, moved)
    from flows.cli import app

    result = CliRunner().invoke(app, ["report", str(moved), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    stages = (tmp_path / "out" / "stages.csv").read_text()
    assert "../cpu-components-libero_object-1shot-evolve-maug-eaug-seed0/round-000/policy" in stages
    assert str(tmp_path) not in stages + (tmp_path / "out" / "report.md").read_text()


def test_committed_records_hold_no_absolute_paths():
    """results/: the records (JSON) and the reports made of them (markdown, CSV)."""
    bad = []
    for f in sorted(RESULTS.rglob("*")):
        if f.suffix in (".json", ".csv", ".md"):
            text = f.read_text()
            bad += [str(f.relative_to(REPO)) for marker in ('"/', ",/", "`/") if marker in text]
    assert not bad, sorted(set(bad))


def test_sweep_record_paths_are_relative_to_the_sweep_folder(tmp_path, monkeypatch):
    """sweep.json as the sweep flow writes it (its body run here, every run failing at once)."""
    import logging

    import flows.evolve
    import flows.sweep

    def failing(*args, **kwargs):
        raise RuntimeError("stub")

    monkeypatch.setattr(flows.evolve, "evolve", type("Stub", (), {"with_options": lambda self, **kw: failing})())
    monkeypatch.setattr(flows.sweep, "get_run_logger", lambda: logging.getLogger("test"))
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "tiny.yaml").write_text(TINY_RUN)
    (tmp_path / "configs" / "mini.yaml").write_text("base: tiny.yaml\nrows:\n  a: {}\n  b: {selection: {k: 1}}\n")
    returned = flows.sweep.sweep.fn(str(tmp_path / "configs" / "mini.yaml"), root=str(tmp_path / "art"))
    folder = tmp_path / "art" / "sweeps" / "mini"
    text = (folder / "sweep.json").read_text()
    record = json.loads(text)
    assert str(tmp_path) not in text, text
    assert record["config_path"] == "../../../configs/mini.yaml"
    assert [r["run_dir"] for r in record["runs"]] == [f"../../runs/{r['run']}" for r in record["runs"]]
    assert all(r["status"] == "failed: RuntimeError: stub" for r in record["runs"])
    assert (folder / record["config_path"]).resolve() == (tmp_path / "configs" / "mini.yaml").resolve()
    # in memory the record keeps the paths as given (absolute run folders)
    assert [r["run_dir"] for r in returned["runs"]] == [
        str(tmp_path / "art" / "runs" / r["run"]) for r in record["runs"]
    ]
