"""Stage caching: a cached artifact is only served when it is exactly what its key promises."""

import json

import numpy as np

from flows.caching import Artifact, make_artifact, stage_key, valid_output, write_manifest
from flows.evolve import saturated
from seil_core.store import Episode, EpisodeMeta, TrajectoryStore


def _store(path, n=2, value=0.0):
    s = TrajectoryStore.create(path, overwrite=True)
    for _ in range(n):
        s.append(
            Episode(
                data={"action": np.full((5, 7), value, np.float32)},
                meta=EpisodeMeta(task_index=0, task_name="t", instruction="t", source="expert", success=True),
            )
        )
    s.finalize()
    return s


def test_key_depends_on_config_inputs_and_stage():
    a = Artifact(kind="store", path="/x", fingerprint="sha256:1")
    b = Artifact(kind="store", path="/x", fingerprint="sha256:2")
    mods = ("flows.caching",)
    k = stage_key("select", mods, {"k": 15}, {"pool": a})
    assert k == stage_key("select", mods, {"k": 15}, {"pool": a})
    assert k != stage_key("select", mods, {"k": 10}, {"pool": a})
    assert k != stage_key("select", mods, {"k": 15}, {"pool": b})
    assert k != stage_key("merge-pool", mods, {"k": 15}, {"pool": a})
    assert k != stage_key("select", ("flows.evolve",), {"k": 15}, {"pool": a})


def test_valid_output_rejects_deleted_overwritten_and_foreign(tmp_path):
    out = tmp_path / "pool.zarr"
    _store(out)
    art = make_artifact("store", out, started=0.0, seconds=1.0)
    write_manifest(art, "key-1")
    assert valid_output(out, "key-1") == art
    assert valid_output(out, "key-2") is None  # another config / input made it
    _store(out, n=3)  # overwritten by another run
    assert valid_output(out, "key-1") is None
    import shutil

    shutil.rmtree(out)  # deleted
    assert valid_output(out, "key-1") is None


def test_valid_output_for_files_and_folders(tmp_path):
    out = tmp_path / "eval.json"
    out.write_text(json.dumps({"sr": 0.5}))
    art = make_artifact("json", out, started=0.0, seconds=0.1)
    write_manifest(art, "k")
    assert valid_output(out, "k") is not None
    out.write_text(json.dumps({"sr": 0.6}))
    assert valid_output(out, "k") is None
    d = tmp_path / "policy"
    d.mkdir()
    (d / "checkpoint-latest.pt").write_bytes(b"abc")
    write_manifest(make_artifact("checkpoint", d, started=0.0, seconds=0.1), "k")
    assert valid_output(d, "k") is not None
    (d / "checkpoint-latest.pt").write_bytes(b"abd")
    assert valid_output(d, "k") is None


def test_saturation():
    assert not saturated([0.4], 2)
    assert not saturated([0.4, 0.5, 0.6], 2)
    assert not saturated([0.4, 0.6, 0.5], 2)  # round 1 improved, only one flat round since
    assert saturated([0.4, 0.6, 0.5, 0.6], 2)  # two rounds without beating 0.6
    assert saturated([0.4, 0.4], 1)
