"""Every stage depends on all the code its notebook runs: the import closure inside cdpc/.

A module missing from a stage's deps is a reproducibility hole: editing it (the source reward
that scores every plan, say) would leave `dvc status` clean while the results go stale.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

from conftest import ROOT


def module_file(name: str) -> Path | None:
    """The file of module `name` (cdpc.x.y) under the project root, or None if it is no module."""
    base = ROOT.joinpath(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def imported_modules(path: Path) -> set[str]:
    """The cdpc modules `path` imports, anywhere in it (lazy imports in functions included)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    if path.name != "__init__.py":
        package = package.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from .x import y
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}  # `from cdpc import config`
    return {name for name in found if name.split(".")[0] == "cdpc" and module_file(name)}


def import_closure(notebook: Path) -> set[Path]:
    """Every cdpc file that running `notebook` may execute, packages' __init__ files included."""
    todo, seen = list(imported_modules(notebook)), set()
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for depth in range(1, len(parts) + 1):  # importing a.b.c runs a/__init__ and a/b/__init__
            prefix = ".".join(parts[:depth])
            if prefix not in seen and module_file(prefix):
                seen.add(prefix)
                todo.extend(imported_modules(module_file(prefix)))
    return {module_file(name) for name in seen}


def stage_code_deps() -> dict[str, tuple[Path, list[str]]]:
    """Each stage of dvc.yaml: (the code it runs: its notebook, or the module of `python -m`; its deps)."""
    stages = {}
    for name, spec in yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"].items():
        body = spec.get("do", spec)
        deps = body.get("deps", [])
        notebooks = [d for d in deps if d.startswith("notebooks/")]
        assert len(notebooks) <= 1, f"{name}: one notebook among its deps, got {notebooks}"
        module = body["cmd"].split()[2]  # python -m MODULE ...
        stages[name] = (ROOT / notebooks[0] if notebooks else module_file(module), deps)
    return stages


def missing_code(notebook: Path, deps: list[str]) -> list[str]:
    covered = [ROOT / d for d in deps]
    return sorted(str(f.relative_to(ROOT)) for f in import_closure(notebook)
                  if not any(f == d or d in f.parents for d in covered))


@pytest.mark.parametrize("name", sorted(stage_code_deps()))
def test_stage_deps_cover_its_notebooks_imports(name):
    notebook, deps = stage_code_deps()[name]
    assert missing_code(notebook, deps) == [], f"dvc.yaml: stage {name} misses code deps"


def test_the_closure_follows_lazy_and_package_imports():
    closure = {str(p.relative_to(ROOT)) for p in import_closure(ROOT / "notebooks" / "cat_tr.py")}
    # cat_tr.py imports experts inside a function; cdpc.envs runs its package __init__ first.
    assert {"cdpc/baselines/cat_tr.py", "cdpc/experts.py", "cdpc/envs/__init__.py", "cdpc/__init__.py"} <= closure


def test_the_check_catches_a_missing_module():
    """The deps before this test existed: evaluate missed the source reward that scores every plan."""
    notebook, _ = stage_code_deps()["evaluate"]
    old = ["notebooks/evaluate.py", "cdpc/protocol.py", "cdpc/decoder_training.py", "cdpc/evaluate.py", "cdpc/mpc.py",
           "cdpc/imagination.py", "cdpc/models", "cdpc/experts.py"]
    assert "cdpc/envs/source_rewards.py" in missing_code(notebook, old)
