"""The layers import one way: `envs/` (the simulator) imports nothing from `seil_core/` or `flows/`;
`seil_core/` (the method) builds on `envs/` and imports nothing from `flows/` or prefect; `flows/`
(Prefect, the `seil` command line) sits on top. Checked on every module's source, imports inside
functions and under TYPE_CHECKING included (the code imports lazily)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# layer -> the top-level packages its modules must not import
FORBIDDEN = {
    "envs": {"seil_core", "flows", "prefect", "prefect_dask"},
    "seil_core": {"flows", "prefect", "prefect_dask"},
}


def imported(source: str, module: str, is_package: bool) -> set[str]:
    """The absolute names of every module `source` (of `module`) imports, anywhere in the file."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolved against the importing module's package
                pkg = (module if is_package else module.rpartition(".")[0]).split(".")
                pkg = pkg[: len(pkg) - (node.level - 1)]
                found.add(".".join([*pkg, *([node.module] if node.module else [])]))
            else:
                found.add(node.module)
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            found.add(str(node.args[0].value))  # importlib.import_module("flows.x")
    return found


def violations(root: Path = ROOT) -> list[str]:
    out = []
    for layer, forbidden in FORBIDDEN.items():
        for f in sorted((root / layer).rglob("*.py")):
            parts = f.relative_to(root).with_suffix("").parts
            is_package = parts[-1] == "__init__"
            module = ".".join(parts[:-1] if is_package else parts)
            for name in sorted(imported(f.read_text(), module, is_package)):
                if name.partition(".")[0] in forbidden:
                    out.append(
                        f"{f.relative_to(root)}: imports {name} ({layer}/ must not import "
                        f"{', '.join(sorted(forbidden))})"
                    )
    return out


def test_layers_import_one_way():
    assert violations() == []


def test_every_module_is_checked():
    """The layers hold modules (a renamed folder must not make the test pass vacuously)."""
    assert len(list((ROOT / "envs").rglob("*.py"))) > 5 and len(list((ROOT / "seil_core").rglob("*.py"))) > 10


@pytest.mark.parametrize(
    "layer, source, bad",
    [
        ("envs", "from seil_core.store import TrajectoryStore\n", "seil_core.store"),
        ("envs", "def f():\n    from seil_core.store import Episode\n", "seil_core.store"),  # inside a function
        ("envs", "import flows.cli\n", "flows.cli"),
        ("seil_core", "def f():\n    from flows.cli import _fail\n", "flows.cli"),
        ("seil_core", "from prefect import flow\n", "prefect"),
        ("seil_core", "import importlib\nimportlib.import_module('flows.stages')\n", "flows.stages"),
    ],
)
def test_a_wrong_way_import_is_found(tmp_path, layer, source, bad):
    """The old layout's imports (envs/demos.py writing stores through seil_core.store, envs/cli.py
    importing seil_core.cli) and their kin are reported."""
    for pkg in FORBIDDEN:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / layer / "sub").mkdir()
    (tmp_path / layer / "sub" / "__init__.py").write_text("")
    (tmp_path / layer / "sub" / "mod.py").write_text(source)
    found = violations(tmp_path)
    assert len(found) == 1 and f"imports {bad} " in found[0], found
