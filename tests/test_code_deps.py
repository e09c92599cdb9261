"""Every stage's code deps are exactly the cdpc files it may run (scripts/code_deps.py).

A module missing from a stage's deps is a reproducibility hole: editing it (the source reward
that scores every plan, say) would leave `dvc status` clean while the results go stale. A module
too many reruns the stage after an edit it never runs.
"""

from __future__ import annotations

import sys

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
import code_deps  # noqa: E402


@pytest.mark.parametrize("name", sorted(code_deps.stages()))
def test_stage_code_deps_are_its_import_closure(name):
    body = code_deps.stages()[name]
    assert code_deps.declared_code_deps(body) == code_deps.expected_code_deps(body), (
        f"dvc.yaml: stage {name}'s code deps are not its import closure; run python scripts/code_deps.py --write")


def closure_of(name: str) -> set[str]:
    return {str(p.relative_to(ROOT)) for p in code_deps.stage_code(code_deps.stages()[name])}


def test_the_closure_follows_lazy_package_and_named_imports():
    closure = closure_of("cat_tr")
    # cat_tr.py imports experts inside a function; cdpc.envs runs its package __init__ first.
    assert {"cdpc/baselines/cat_tr.py", "cdpc/experts.py", "cdpc/envs/__init__.py", "cdpc/__init__.py"} <= closure
    # families imports each family module by name; the pairs register their env classes by entry point.
    assert {"cdpc/envs/robosuite_pairs.py", "cdpc/envs/robosuite_envs.py", "cdpc/envs/mujoco_envs.py"} <= closure
    # every stage runs the stage runner, whatever its notebook imports
    assert "cdpc/stage.py" in closure_of("gridworld")


def test_a_stage_leaves_out_what_it_never_runs():
    assert "cdpc/baselines/cat_tr.py" not in closure_of("evaluate")
    assert "cdpc/mpc.py" not in closure_of("expert_source")


def test_the_check_catches_a_missing_module():
    """The deps before this test existed: evaluate missed the source reward that scores every plan."""
    old = ["cdpc/protocol.py", "cdpc/decoder_training.py", "cdpc/evaluate.py", "cdpc/mpc.py", "cdpc/imagination.py",
           "cdpc/models", "cdpc/experts.py"]
    body = dict(code_deps.stages()["evaluate"], deps=["notebooks/evaluate.py", *old])
    assert code_deps.declared_code_deps(body) != code_deps.expected_code_deps(body)
    assert "cdpc/envs" in code_deps.expected_code_deps(body)


def test_a_directory_stands_for_its_files_only_when_all_are_in(tmp_path):
    for name in ("a/__init__.py", "a/x.py", "a/y.py", "b/__init__.py", "b/z.py"):
        (tmp_path / "cdpc" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "cdpc" / name).write_text("")
    files = {tmp_path / "cdpc" / n for n in ("a/__init__.py", "a/x.py", "a/y.py", "b/z.py")}
    assert code_deps.compact(files, tmp_path) == ["cdpc/a", "cdpc/b/z.py"]


def test_write_replaces_only_the_code_deps():
    text = ("stages:\n  one:\n    deps: &shared\n      - notebooks/one.py\n      - cdpc   # all\n      - data/x\n"
            "  two:\n    deps: *shared\n  my-three:\n    deps:\n      - cdpc/c.py\nplots:\n  - cdpc/x.csv: {}\n")
    out = code_deps.rewrite(text, {"one": ["cdpc/a.py", "cdpc/b"], "two": ["cdpc/a.py", "cdpc/b"]})
    assert out == ("stages:\n  one:\n    deps: &shared\n      - notebooks/one.py\n      - cdpc/a.py\n      - cdpc/b\n"
                   "      - data/x\n  two:\n    deps: *shared\n  my-three:\n    deps:\n      - cdpc/c.py\n"
                   "plots:\n  - cdpc/x.csv: {}\n")
    with pytest.raises(ValueError, match="no cdpc dep line to replace in stages \\['four'\\]"):
        code_deps.rewrite(text, {"four": ["cdpc/a.py"]})


def test_a_relative_import_in_a_package_init_is_followed(tmp_path):
    for name, text in {"__init__.py": "", "pkg/__init__.py": "from .sub import x\n", "pkg/sub.py": "x = 1\n"}.items():
        (tmp_path / "cdpc" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "cdpc" / name).write_text(text)
    closure = code_deps.import_closure({"cdpc.pkg"}, tmp_path)
    assert tmp_path / "cdpc" / "pkg" / "sub.py" in closure


def test_the_library_holds_python_files_only():
    """A directory dep hashes every file in it; the closure sees .py files only."""
    others = [p for p in (ROOT / "cdpc").rglob("*") if p.is_file() and p.suffix != ".py" and "__pycache__" not in p.parts]
    assert others == []
