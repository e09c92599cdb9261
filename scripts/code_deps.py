"""Each stage's code deps in dvc.yaml: exactly the cdpc files the stage may run.

A stage depends on its notebook and on the import closure, inside `cdpc/`, of that notebook and
of the stage runner its command starts (`python -m cdpc.stage`),
no more and no less: a module missing from the deps would leave `dvc status` clean while the
results go stale; a module too many would rerun the stage after an edit it never runs.

The closure follows `import` and `from ... import` statements anywhere in a file (lazy imports
inside functions included), the package `__init__` files that importing a submodule runs, and
string constants that name a cdpc module ("cdpc.envs.robosuite_pairs", or a gymnasium entry
point "cdpc.envs.mujoco_envs:Class"): the family modules and env classes are imported by name.
A directory whose every file is in the closure is written as the directory (exact because cdpc/
holds Python files only: tests/test_code_deps.py checks it).

    python scripts/code_deps.py            # report the stages whose deps differ
    python scripts/code_deps.py --write    # rewrite those deps in dvc.yaml (comments kept)

After `--write` with the code unchanged, `dvc commit -f` records the new deps without a rerun.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "cdpc"
MODULE_NAME = re.compile(rf"^{PACKAGE}(\.\w+)+(:\w+)?$")  # "cdpc.x.y" or an entry point "cdpc.x.y:Class"


def module_file(name: str, root: Path = ROOT) -> Path | None:
    """The file of module `name` (cdpc.x.y) under `root`, or None if it is no module."""
    base = root.joinpath(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    """The cdpc modules `path` imports or names in a string constant."""
    package = ".".join(path.relative_to(root).parts[:-1])  # the package a relative import starts from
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
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and MODULE_NAME.match(node.value):
            found.add(node.value.partition(":")[0])  # importlib.import_module / gym entry_point
    return {name for name in found if name.split(".")[0] == PACKAGE and module_file(name, root)}


def import_closure(modules: set[str], root: Path = ROOT) -> set[Path]:
    """Every cdpc file that importing `modules` may execute, packages' __init__ files included."""
    todo, seen = list(modules), set()
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for depth in range(1, len(parts) + 1):  # importing a.b.c runs a/__init__ and a/b/__init__
            prefix = ".".join(parts[:depth])
            if prefix not in seen and module_file(prefix, root):
                seen.add(prefix)
                todo.extend(imported_modules(module_file(prefix, root), root))
    return {module_file(name, root) for name in seen}


def stage_code(body: dict, root: Path = ROOT) -> set[Path]:
    """The cdpc files a stage may run: the `python -m` module's closure and its notebook's."""
    notebooks = [d for d in body.get("deps", []) if d.startswith("notebooks/")]
    if len(notebooks) > 1:
        raise ValueError(f"one notebook among a stage's deps, got {notebooks}")
    runner = body["cmd"].split()[2]  # python -m MODULE ...
    modules = {runner} | set().union(*(imported_modules(root / n, root) for n in notebooks))
    return import_closure(modules, root)


def package_files(path: Path) -> set[Path]:
    """The Python files a code dep covers: the file, or every .py file under the directory."""
    return set(path.rglob("*.py")) if path.is_dir() else {path}


def compact(files: set[Path], root: Path = ROOT) -> list[str]:
    """`files` as dvc.yaml deps: a directory whose every file is among them stands for them."""
    files = set(files)
    deps = []
    for directory in sorted({p.parent for p in files if p.parent != root / PACKAGE}, key=lambda p: len(p.parts)):
        if directory.exists() and package_files(directory) <= files:
            deps.append(directory)
            files -= package_files(directory)
    deps += sorted(files)
    return sorted(str(p.relative_to(root)) for p in deps)


def stages(root: Path = ROOT) -> dict[str, dict]:
    """dvc.yaml's stages, each as its definition (the `do` body of foreach stages)."""
    return {name: spec.get("do", spec) for name, spec in yaml.safe_load((root / "dvc.yaml").read_text())["stages"].items()}


def declared_code_deps(body: dict) -> list[str]:
    return [d for d in body.get("deps", []) if d == PACKAGE or d.startswith(f"{PACKAGE}/")]


def expected_code_deps(body: dict, root: Path = ROOT) -> list[str]:
    return compact(stage_code(body, root), root)


def rewrite(text: str, wanted: dict[str, list[str]]) -> str:
    """dvc.yaml's text with each named stage's cdpc deps replaced by `wanted[stage]` (other lines kept)."""
    lines, out, stage, done = text.splitlines(keepends=True), [], None, set()
    for line in lines:
        if re.match(r"^\S", line):  # a top-level key (stages:, plots:): no stage's lines until the next
            stage = None
        top = re.match(r"^  ([^\s#:][^:]*):", line)
        if top:
            stage = top.group(1)
        if stage in wanted and re.match(r"^\s+(deps|<<): \*\w+", line):
            done.add(stage)  # a YAML alias (of the deps, or merged body): the anchor's stage writes the shared list
        dep = re.match(rf"^(\s+)- {PACKAGE}(/\S*)?(\s|$)", line)
        if dep and stage in wanted:
            if stage not in done:  # the first code dep line of the block: write them all here
                out += [f"{dep.group(1)}- {d}\n" for d in wanted[stage]]
                done.add(stage)
            continue
        out.append(line)
    missing = set(wanted) - done
    if missing:
        raise ValueError(f"dvc.yaml: no cdpc dep line to replace in stages {sorted(missing)}")
    new_stages = {name: spec.get("do", spec) for name, spec in yaml.safe_load("".join(out))["stages"].items()}
    old_stages = {name: spec.get("do", spec) for name, spec in yaml.safe_load(text)["stages"].items()}
    for name, body in new_stages.items():  # nothing but the wanted lists may have changed
        expected = wanted.get(name, declared_code_deps(old_stages[name]))
        if declared_code_deps(body) != expected:
            raise ValueError(f"dvc.yaml: rewriting would leave stage {name}'s code deps at "
                             f"{declared_code_deps(body)}, not {expected}; edit it by hand")
    return "".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="rewrite the stages whose code deps differ")
    args = parser.parse_args(argv)
    bodies = stages()
    expected = {name: expected_code_deps(body) for name, body in bodies.items()}
    wrong = {name: deps for name, deps in expected.items() if declared_code_deps(bodies[name]) != deps}
    if not wrong:
        print("every stage's code deps are its import closure")
        return 0
    for name, deps in wrong.items():
        print(f"{name}: {len(deps)} code deps expected")
    if args.write:
        path = ROOT / "dvc.yaml"
        path.write_text(rewrite(path.read_text(), wrong))
        print("dvc.yaml rewritten; with the code unchanged, `dvc commit -f` records the new deps")
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(main())
