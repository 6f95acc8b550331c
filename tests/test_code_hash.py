"""The code part of a stage's cache key is derived from the code: every project module the stage
body imports, directly or transitively, and the body's own source with the helpers it names."""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import types
from pathlib import Path

import pytest

from flows import caching
from flows.caching import PROJECT_PACKAGES, PROJECT_ROOT, clear_code_cache, code_closure, code_hash, stage_key
from flows.stages import STAGES, Stage, stages_code

# What the hand-kept lists named before the code part was derived: still all in.
OLD_LISTS = {
    "expert-demos": {"seil_core.demos", "envs.experts", "envs.libero_env", "envs.eaug"},
    "train-policy": {
        "seil_core.train",
        "seil_core.policy",
        "seil_core.policy_config",
        "seil_core.ema",
        "seil_core.normalize",
        "seil_core.dataset",
        "seil_core.language",
    },
    "record": {"seil_core.rollout", "seil_core.actors", "seil_core.policy", "envs.libero_env", "envs.eaug"},
    "train-selector": {"seil_core.selector"},
    "select": {"seil_core.selector", "seil_core.selection"},
    "merge-pool": {"seil_core.pool"},
    "evaluate": {"seil_core.evaluate", "seil_core.actors", "seil_core.policy", "envs.libero_env"},
}


@pytest.fixture
def tree(tmp_path):
    """A copy of the three packages to edit; the code caches forgotten before and after."""
    for pkg in PROJECT_PACKAGES:
        shutil.copytree(PROJECT_ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    clear_code_cache()
    yield tmp_path
    clear_code_cache()


def _hashes(root: Path) -> dict[str, str]:
    return {name: code_hash(s.body, root) for name, s in STAGES.items()}


def _keys(root: Path) -> dict[str, str]:
    return {name: stage_key(name, code, {"seed": 0}, {}) for name, code in _hashes(root).items()}


def _file(root: Path, module: str) -> Path:
    f = caching._module_file(module, root)
    assert f is not None, module
    return f


def test_modules_are_derived_not_listed():
    assert "modules" not in {f.name for f in dataclasses.fields(Stage)}
    mods = {name: set(s.modules) for name, s in STAGES.items()}
    assert {"envs.eaug", "envs.workers", "envs.suites", "seil_core.evaluate"} <= mods["evaluate"]
    # seil_core.demos is really imported: seil_core.rollout does `from seil_core.demos import episode_data`.
    assert {"envs.workers", "envs.suites", "seil_core.demos", "seil_core.store"} <= mods["record"]
    for name, old in OLD_LISTS.items():
        assert old <= mods[name], name
        assert all(m.partition(".")[0] in mods[name] for m in mods[name]), name  # parent packages
    assert "flows.stages" not in mods["evaluate"]  # only its body and helpers, below
    assert code_closure(STAGES["evaluate"].body).parts == (
        "eval_body",
        "_PROGRESS",
        "_checkpoint",
        "_progress",
        "_side_by_side_workers",
        "round_sr",
    )
    assert code_closure(STAGES["train-policy"].body).parts == (
        "train_body",
        "_PROGRESS",
        "_checkpoint",
        "_progress",
        "read_step",
        "round_sr",
    )
    assert "envs.eaug" not in mods["train-policy"]
    for name in ("train-policy", "train-selector", "select", "merge-pool"):  # of envs/ only the error base
        assert {m for m in mods[name] if m.partition(".")[0] == "envs"} == {"envs", "envs.errors"}, name


def test_default_root_reads_the_files_python_imports():
    for m in sorted({m for s in STAGES.values() for m in s.modules}):
        assert caching._module_file(m, PROJECT_ROOT) == Path(importlib.util.find_spec(m).origin), m


def test_hash_is_stable_and_cached():
    clear_code_cache()
    first = {name: s.code for name, s in STAGES.items()}
    assert first == {name: s.code for name, s in STAGES.items()} == _hashes(PROJECT_ROOT)
    assert len(set(first.values())) == len(first)
    assert stages_code() == stages_code()


@pytest.mark.slow
def test_comment_in_a_module_changes_exactly_the_stages_that_import_it(tree):
    """For every stage and every module of its set, a comment line added to that module changes the
    stage's code hash and key; for every stage whose set lacks the module, nothing changes."""
    sets = {name: set(code_closure(s.body, tree).modules) for name, s in STAGES.items()}
    assert sets == {name: set(s.modules) for name, s in STAGES.items()}  # the copy is the tree
    base, base_keys = _hashes(tree), _keys(tree)
    union = set().union(*sets.values())
    outside = {"flows.evolve", "flows.caching", "flows.sweep", "flows.cli", "flows.progress"}
    assert not outside & union  # modules no stage imports
    pairs_outside = 0
    for module in sorted(union | outside):
        f = _file(tree, module)
        original = f.read_bytes()
        f.write_bytes(original + b"\n# edited\n")
        clear_code_cache()
        try:
            now, keys = _hashes(tree), _keys(tree)
        finally:
            f.write_bytes(original)
            clear_code_cache()
        for name in STAGES:
            inside = module in sets[name]
            assert (now[name] != base[name]) == inside, (name, module)
            assert (keys[name] != base_keys[name]) == inside, (name, module)
            pairs_outside += not inside
    assert pairs_outside > 0
    assert _hashes(tree) == base  # restored


_FAKE = {
    "flows/__init__.py": "",
    "flows/fake.py": """
from __future__ import annotations
import json
from seil_core.config import RunConfig      # in annotations only: not run
from . import helper_mod                    # relative, a submodule
from seil_core import store as st           # `from pkg import submodule`, aliased


def body(cfg: RunConfig) -> RunConfig:
    from .sub import thing                  # relative, a name of a package
    return helper(st) + helper_mod.x + json.dumps(thing)


def helper(x):
    return _NAME


_NAME = "envs.eaug"                         # a string naming a module (import_module, lazy exports)


def unused():
    from envs import workers
""",
    "flows/helper_mod.py": "x = 1\n",
    "flows/sub/__init__.py": "thing = 2\n",
    "seil_core/__init__.py": "",
    "seil_core/config.py": "class RunConfig: ...\n",
    "seil_core/store.py": "from .artifacts import write\n",
    "seil_core/artifacts.py": "def write(): ...\n",
    "envs/__init__.py": "",
    "envs/eaug.py": "",
    "envs/workers.py": "",
}


def test_import_resolution(tmp_path):
    for rel, text in _FAKE.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    body = types.SimpleNamespace(__module__="flows.fake", __qualname__="body")
    clear_code_cache()
    closure = code_closure(body, tmp_path)
    assert closure.module == "flows.fake"
    assert closure.parts == ("body", "_NAME", "helper")
    assert closure.modules == (
        "envs",
        "envs.eaug",
        "flows",
        "flows.helper_mod",
        "flows.sub",
        "seil_core",
        "seil_core.artifacts",
        "seil_core.store",
    )
    before = code_hash(body, tmp_path)
    for rel in ("seil_core/config.py", "envs/workers.py"):  # not run by the body: no change
        (tmp_path / rel).write_text(_FAKE[rel] + "# edited\n")
        clear_code_cache()
        assert code_hash(body, tmp_path) == before, rel
    (tmp_path / "seil_core/artifacts.py").write_text("# edited\n")
    clear_code_cache()
    assert code_hash(body, tmp_path) != before
    clear_code_cache()


def _stand_in(cfg, out):
    from seil_core.pool import merge

    return merge, stage_key


def test_a_body_outside_the_project_modules_is_hashed_too():
    """A stand-in body (a test's, a script's): its source, or its bytecode when it has no file, and
    the project modules it imports or whose objects it names."""
    closure = code_closure(_stand_in)
    assert {"seil_core.pool", "seil_core.store", "flows.caching", "seil_core.artifacts"} <= set(closure.modules)
    assert closure.parts == ("_stand_in",)
    ns: dict = {}
    exec("def stuck(cfg, out):\n    from envs.eaug import EAug\n    return EAug\n", ns)
    assert {"envs", "envs.eaug"} <= set(code_closure(ns["stuck"]).modules)
    again: dict = {}
    exec("def stuck(cfg, out):\n    from envs.eaug import EAug\n    return EAug, 1\n", again)
    assert len({code_hash(_stand_in), code_hash(ns["stuck"]), code_hash(again["stuck"])}) == 3


_STUCK = "def stuck(cfg, out):\n    from envs.eaug import EAug\n    return EAug, 0.5, (1, 'a')\n"


@pytest.mark.slow
def test_hashes_are_the_same_in_another_process():
    ns: dict = {}
    exec(_STUCK, ns)
    here = {**{name: s.code for name, s in STAGES.items()}, "stuck": code_hash(ns["stuck"])}
    code = (
        "import json\nfrom flows.stages import STAGES\nfrom flows.caching import code_hash\nns = {}\n"
        f"exec({_STUCK!r}, ns)\n"
        "print(json.dumps({**{n: s.code for n, s in STAGES.items()}, 'stuck': code_hash(ns['stuck'])}))"
    )
    p = subprocess.run([sys.executable, "-c", code], cwd=PROJECT_ROOT, text=True, capture_output=True, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    assert json.loads(p.stdout.strip().splitlines()[-1]) == here


def _insert_comment(f: Path, function: str) -> None:
    """A comment line as the first line of `function`'s body."""
    lines = f.read_text().splitlines(keepends=True)
    node = next(n for n in ast.parse("".join(lines)).body if getattr(n, "name", None) == function)
    first = node.body[0]
    lines.insert(first.lineno - 1, " " * first.col_offset + "# edited\n")
    f.write_text("".join(lines))


@pytest.mark.parametrize(
    "function, changed",
    [
        ("eval_body", {"evaluate"}),
        ("demos_body", {"expert-demos"}),
        ("_checkpoint", {"record", "evaluate", "train-policy", "evaluate-robustness"}),  # a helper four bodies call
        ("round_sr", {"evaluate", "train-policy", "select", "evaluate-robustness"}),
        ("say", set()),  # flows/stages.py code no body runs
        ("stage_task", set()),
    ],
)
def test_body_and_helper_edits_change_the_stages_that_run_them(tree, function, changed):
    base = _hashes(tree)
    _insert_comment(tree / "flows" / "stages.py", function)
    clear_code_cache()
    now = _hashes(tree)
    assert {name for name in STAGES if now[name] != base[name]} == changed


def _body_imports(stage: Stage) -> list[str]:
    """The import statements of the stage body and of the helpers it names (flows/stages.py), as
    source: what the body imports when it runs."""
    closure = code_closure(stage.body)
    tree = ast.parse(Path(sys.modules[closure.module].__file__).read_text())
    defs = {n.name: n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
    return [
        ast.unparse(n)
        for part in closure.parts
        if part in defs
        for n in ast.walk(defs[part])
        if isinstance(n, (ast.Import, ast.ImportFrom))
    ]


def _third_party(modules) -> list[str]:
    """The top-level packages outside the project that `modules` import at their top level."""
    found = set()
    for m in modules:
        for n in ast.parse(_file(PROJECT_ROOT, m).read_bytes()).body:
            if isinstance(n, ast.Import):
                found.update(a.name.partition(".")[0] for a in n.names)
            elif isinstance(n, ast.ImportFrom) and not n.level and n.module:
                found.add(n.module.partition(".")[0])
    return sorted(found - set(PROJECT_PACKAGES) - {"__future__"})


# One fresh interpreter: the third-party packages the project imports are loaded first (they
# import no project module, and a child need not load torch again), then for each stage a forked
# child runs the body's import statements, then imports every module of the derived set.
_PROBE = """
import importlib, json, os, sys
def project():
    return sorted(m for m in sys.modules if m.partition(".")[0] in PACKAGES)
for name in THIRD_PARTY:
    try:
        importlib.import_module(name)
    except Exception:
        pass
results = {"before": project()}
for stage, (imports, modules) in PLAN.items():
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            for stmt in imports:
                exec(stmt, {})
            body = project()
            for m in modules:
                importlib.import_module(m)
            out = {"body": body, "all": project()}
        except BaseException as e:
            out = {"error": repr(e)}
        with os.fdopen(w, "w") as f:
            f.write(json.dumps(out))
        os._exit(0)
    os.close(w)
    with os.fdopen(r) as f:
        results[stage] = json.loads(f.read())
    os.waitpid(pid, 0)
print(json.dumps(results))
"""


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "fork"), reason="the probe forks")
def test_runtime_imports_are_within_the_derived_set():
    """In a fresh interpreter (flows.stages not imported): run the body's own import statements, then
    import every module of the derived set; every project module Python then holds is in the set.
    The static set also follows imports inside functions, which importing does not run, so it may
    be larger; and flows.stages' own top-level imports are not part of a stage's code (the body
    uses none of them but in annotations), so they are not imported here."""
    plan = {name: (_body_imports(s), list(s.modules)) for name, s in STAGES.items()}
    assert all(imports for imports, _ in plan.values())  # every body imports lazily
    union = sorted({m for _, modules in plan.values() for m in modules})
    code = f"PACKAGES = {set(PROJECT_PACKAGES)!r}\nTHIRD_PARTY = {_third_party(union)!r}\nPLAN = {plan!r}\n" + _PROBE
    p = subprocess.run([sys.executable, "-c", code], cwd=PROJECT_ROOT, text=True, capture_output=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    seen = json.loads(p.stdout.strip().splitlines()[-1])
    assert seen.pop("before") == []
    for name, got in seen.items():
        assert "error" not in got, (name, got)
        derived = set(STAGES[name].modules)
        assert set(got["body"]) <= derived, (name, set(got["body"]) - derived)
        assert set(got["all"]) == derived, (name, derived ^ set(got["all"]))
