"""Run one pipeline stage: validate params, then execute its notebook with papermill.

    python -m cdpc.stage gridworld

This is the `cmd` of every notebook stage in dvc.yaml. It validates the whole of
params.yaml before anything runs (a typo fails in a second, nothing is overwritten),
converts the jupytext source (notebooks/<stage>.py) to a notebook, injects the stage's
params section into its `parameters` cell, and runs it with `papermill -k cdpc`. The
executed notebook lands in data/notebooks/<stage>.ipynb only if every cell ran.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import yaml

from cdpc import config
from cdpc.paths import project_root

KERNEL = "cdpc"
EXECUTED_DIR = Path("data") / "notebooks"


@dataclass(frozen=True)
class Stage:
    notebook: str  # jupytext percent script, relative to the root
    section: str  # the params.yaml section injected into its parameters cell


STAGES: dict[str, Stage] = {
    "gridworld": Stage(notebook="notebooks/gridworld.py", section="gridworld"),
}


class StageError(RuntimeError):
    pass


def _check_kernel() -> None:
    from jupyter_client.kernelspec import KernelSpecManager

    if KERNEL not in KernelSpecManager().find_kernel_specs():
        raise StageError(
            f"the Jupyter kernel {KERNEL!r} is not registered; run `make setup` "
            f"(it runs `python -m ipykernel install --sys-prefix --name {KERNEL}`)"
        )


def run(name: str, root: Path | None = None, profile: str | None = None) -> Path:
    """Execute stage `name` in project `root`; return the executed notebook's path."""
    if name not in STAGES:
        raise StageError(f"unknown stage {name!r}; known stages: {', '.join(STAGES)}")
    stage = STAGES[name]
    root = Path(root) if root is not None else project_root()
    params = config.load(root / "params.yaml", profile=profile)  # raises before any compute
    _check_kernel()

    import jupytext

    executed = root / EXECUTED_DIR / f"{name}.ipynb"
    executed.parent.mkdir(parents=True, exist_ok=True)  # papermill does not create folders
    with tempfile.TemporaryDirectory(prefix=f"cdpc-{name}-") as tmp:
        source = Path(tmp) / f"{name}.input.ipynb"
        jupytext.write(jupytext.read(root / stage.notebook), source, fmt="ipynb")
        parameters = Path(tmp) / "parameters.yaml"
        parameters.write_text(yaml.safe_dump(config.section_dict(params, stage.section)))
        partial = executed.with_name(f".{name}.partial.ipynb")
        papermill = [sys.executable, "-m", "papermill"]  # the one in this environment
        command = [*papermill, "-k", KERNEL, "--cwd", str(root), "-f", str(parameters), str(source), str(partial)]
        print("$ papermill", " ".join(command[3:]), flush=True)
        result = subprocess.run(command, cwd=root)
        if result.returncode != 0:
            raise StageError(
                f"stage {name!r} failed in notebook {stage.notebook}; the partly executed "
                f"notebook is {partial.relative_to(root)} (the error is in its last cell)"
            )
        os.replace(partial, executed)
    return executed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cdpc.stage", description="Run one notebook stage.")
    parser.add_argument("stage", help=f"one of: {', '.join(STAGES)}")
    parser.add_argument("--profile", default=None, help="apply profiles/<name>.yaml on top of params.yaml")
    args = parser.parse_args(argv)
    try:
        run(args.stage, profile=args.profile)
    except (config.ParamsError, StageError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
