"""`seil import-libero`: official LIBERO HDF5 files (written here in that layout) into the store."""

import json

import h5py
import numpy as np
import pytest

from envs.suites import list_tasks
from seil_core.libero_import import LiberoImportError, import_libero, spread_indices
from seil_core.store import TrajectoryStore


def write_libero_file(path, instruction, n_demos=5, T=12, bddl="", convention="opengl"):
    """A small file in LIBERO's dataset layout; demo i's actions are filled with i."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = json.dumps({"language_instruction": instruction})
        data.attrs["bddl_file_name"] = bddl
        data.attrs["macros_image_convention"] = convention
        for i in range(n_demos):
            g = data.create_group(f"demo_{i}")
            obs = g.create_group("obs")
            img = np.zeros((T, 16, 16, 3), np.uint8)
            img[:, 0] = 200  # top row bright in the stored (upside-down) image
            obs["agentview_rgb"] = img
            obs["eye_in_hand_rgb"] = img
            obs["joint_states"] = np.full((T, 7), i, np.float64)
            obs["gripper_states"] = np.zeros((T, 2))
            obs["ee_states"] = np.zeros((T, 6))
            g["actions"] = np.full((T, 7), i / 10, np.float64)
            g["states"] = np.zeros((T, 10))
            g["rewards"] = np.zeros(T)
            g["dones"] = np.zeros(T)


def test_spread_indices():
    assert spread_indices(50, 1) == [0]
    assert spread_indices(50, 2) == [0, 49]
    assert spread_indices(50, 4) == [0, 16, 33, 49]
    assert spread_indices(3, 8) == [0, 1, 2]
    with pytest.raises(ValueError):
        spread_indices(50, 0)


def test_import_rgb(tmp_path):
    tasks = list_tasks("libero_object")
    files = []
    for spec in tasks[:2]:
        p = tmp_path / f"{spec.name}_demo.hdf5"
        write_libero_file(p, spec.instruction)
        files.append(p)
    store = import_libero(files, tmp_path / "pool", shots=2)
    assert len(store) == 4
    metas = store.metas()
    assert [m.task_index for m in metas] == [0, 0, 1, 1]
    assert all(m.source == "expert" and m.success for m in metas)
    ep = store.episode(1)  # task 0, the last demo of the file (demo_4)
    assert np.allclose(ep.data["action"], 0.4)
    assert ep.data["agentview_rgb"].shape == (12, 16, 16, 3)
    # opengl convention: rows flipped, so the bright row is now the bottom one
    assert ep.data["agentview_rgb"][0, -1].min() == 200 and ep.data["agentview_rgb"][0, 0].max() == 0
    assert ep.first_frame.shape == (128, 128, 3)
    assert store.fingerprint is not None


def test_identifies_task_by_file_name(tmp_path):
    spec = list_tasks("libero_object")[3]
    p = tmp_path / f"{spec.name}_demo.hdf5"
    write_libero_file(p, instruction="")
    store = import_libero([p], tmp_path / "pool", shots=1)
    assert store.meta(0).task_name == spec.name


def test_bad_input(tmp_path):
    with pytest.raises(LiberoImportError, match="no such file"):
        import_libero([tmp_path / "missing.hdf5"], tmp_path / "o", shots=1)
    p = tmp_path / "unknown_task_demo.hdf5"
    write_libero_file(p, "juggle three oranges")
    with pytest.raises(LiberoImportError, match="juggle three oranges"):
        import_libero([p], tmp_path / "o", shots=1)
    assert not (tmp_path / "o").exists()
    not_h5 = tmp_path / "x.hdf5"
    not_h5.write_text("hello")
    with pytest.raises(LiberoImportError, match="not an HDF5"):
        import_libero([not_h5], tmp_path / "o", shots=1)
    # two suites in one store are refused
    a = tmp_path / "a.hdf5"
    b = tmp_path / "b.hdf5"
    write_libero_file(a, list_tasks("libero_object")[0].instruction)
    write_libero_file(b, list_tasks("libero_spatial")[0].instruction)
    with pytest.raises(LiberoImportError, match="several suites"):
        import_libero([a, b], tmp_path / "o", shots=1)
    # an existing output is not overwritten by default
    good = tmp_path / "pool"
    import_libero([a], good, shots=1)
    fp = TrajectoryStore.open(good).fingerprint
    with pytest.raises(LiberoImportError, match="already exists"):
        import_libero([a], good, shots=2)
    assert TrajectoryStore.open(good).fingerprint == fp
