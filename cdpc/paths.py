"""Where things live, relative to the project root (the folder holding dvc.yaml)."""

from __future__ import annotations

import os
from pathlib import Path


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
