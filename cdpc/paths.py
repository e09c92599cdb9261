"""Where things live, relative to the project root (the folder holding dvc.yaml).

A notebook reads the project's files and writes its results under `output_root()`: the
project root itself when a pipeline stage runs it (`python -m cdpc.stage`, so `dvc repro`),
and `scratch/` of the project otherwise, so that exploring in JupyterLab never touches a
tracked result. scratch/ mirrors the project's layout (scratch/metrics/gridworld.json, ...),
is ignored by git and DVC, and may be deleted at any time.
"""

from __future__ import annotations

import os
from pathlib import Path

STAGE_ENV = "CDPC_STAGE"  # set by the stage runner for the notebook it executes: the stage's address
SCRATCH = "scratch"


def project_root(start: str | os.PathLike | None = None) -> Path:
    """The nearest folder at or above `start` (default: the working directory) with a dvc.yaml.

    Notebooks run from notebooks/ in JupyterLab and from the root under papermill; both
    resolve the same paths through this.
    """
    here = Path(start or os.getcwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "dvc.yaml").is_file():
            return folder
    raise FileNotFoundError(f"no dvc.yaml at or above {here}: run from inside the cdpc project")


def in_stage() -> bool:
    """True when a pipeline stage runs this process (its notebook's kernel)."""
    return bool(os.environ.get(STAGE_ENV))


def output_root(root: str | os.PathLike | None = None) -> Path:
    """Where a notebook writes: `root` (default: the project root) in a stage, else root/scratch."""
    root = project_root() if root is None else Path(root)
    return root if in_stage() else root / SCRATCH
