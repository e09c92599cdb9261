"""Opening and saving a notebook in JupyterLab gives back its bytes (notebooks/jupytext.toml).

JupyterLab reads and writes notebooks/*.py through jupytext's contents manager, with the
jupytext settings it finds next to the notebooks; these run that contents manager on a copy
of notebooks/, the way `make lab` serves it (the folder is the server's root).
"""

from __future__ import annotations

import shutil

import pytest

from conftest import ROOT

NOTEBOOKS = sorted(p.name for p in (ROOT / "notebooks").glob("*.py"))


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A copy of notebooks/ (the jupytext config with it) and jupytext's contents manager on it."""
    from jupytext import TextFileContentsManager

    root = tmp_path_factory.mktemp("served") / "notebooks"
    shutil.copytree(ROOT / "notebooks", root, ignore=shutil.ignore_patterns("__pycache__", ".ipynb_checkpoints"))
    return root, TextFileContentsManager(root_dir=str(root))


def as_jupyterlab_leaves_it(notebook) -> None:
    """What JupyterLab 4 writes into a notebook that is opened, run and looked at, but not edited."""
    notebook.metadata["language_info"] = {"name": "python", "version": "3.11.7", "file_extension": ".py"}
    notebook.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}, "version_major": 2}}
    for cell in notebook.cells:
        # the property inspector's form, collapsed input/outputs, execution timings
        cell.metadata.update(editable=True, deletable=True, slideshow={"slide_type": ""},
                             jupyter={"source_hidden": False, "outputs_hidden": False}, collapsed=False,
                             scrolled=True, trusted=True, execution={"iopub.status.idle": "2026-01-01T00:00:00Z"})
        cell.metadata.setdefault("tags", [])  # the inspector's tag field on an untagged cell
        if cell.cell_type == "markdown":
            cell.metadata["jp-MarkdownHeadingCollapsed"] = True
        if cell.cell_type == "raw":
            cell.metadata["raw_mimetype"] = ""


@pytest.mark.parametrize("name", NOTEBOOKS)
@pytest.mark.parametrize("touched", [False, True], ids=["as-read", "as-jupyterlab-leaves-it"])
def test_saving_an_unedited_notebook_writes_its_bytes(served, name, touched):
    root, manager = served
    path = root / name
    original = path.read_bytes()
    try:
        notebook = manager.get(name)["content"]
        if touched:
            as_jupyterlab_leaves_it(notebook)
        manager.save({"type": "notebook", "content": notebook}, name)
        assert path.read_bytes() == original
    finally:
        path.write_bytes(original)


def test_tags_are_what_a_cell_keeps(served):
    """The filter keeps tags (papermill's parameters cell), written in the cell's marker line."""
    root, manager = served
    name = NOTEBOOKS[0]
    original = (root / name).read_bytes()
    try:
        notebook = manager.get(name)["content"]
        assert any(cell.metadata.get("tags") == ["parameters"] for cell in notebook.cells)
        code = next(cell for cell in notebook.cells if cell.cell_type == "code" and not cell.metadata.get("tags"))
        code.metadata.update(tags=["scratch"], editable=False)
        manager.save({"type": "notebook", "content": notebook}, name)
        text = (root / name).read_text()
        assert '# %% tags=["scratch"]\n' in text and "editable" not in text
    finally:
        (root / name).write_bytes(original)
