"""The teaching notebook in JupyterLab, in a real browser: it runs, its figures and widget work, and
nothing is written to the notebook that the user did not save, nor to the project's results.

`make lab` serves a copy of the project (tests/browser.py), Debian's Chromium shows it (playwright,
headless): notebooks/gridworld.py opens as a notebook through jupytext, Run > Run All Cells runs
it, and the explorer answers a change of decoder.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import time

import jupytext
import pytest

import browser
from conftest import ROOT

DECODERS = ("truth", "transpose", "preference-consistent", "random")  # the explorer's Dropdown "decoder"


def results(project) -> dict[str, str]:
    """The project's tracked results (metrics/, figures/): every file's SHA-256."""
    return {str(p.relative_to(project)): hashlib.sha256(p.read_bytes()).hexdigest()
            for folder in ("metrics", "figures") for p in sorted((project / folder).rglob("*")) if p.is_file()}


@pytest.fixture
def chromium_installed():
    """Debian's chromium: installed by the project's set-up as root, else the test skips."""
    if not browser.CHROMIUM.exists():
        if os.geteuid() != 0:
            pytest.skip(f"no {browser.CHROMIUM}: `sudo apt-get install chromium` (or run "
                        "scripts/install_system_deps.sh as root) to run the browser test")
        subprocess.run(["bash", str(ROOT / "scripts" / "install_system_deps.sh")], check=True)
        if not browser.CHROMIUM.exists():  # apt-get could not reach its servers (the script warned)
            pytest.skip(f"no {browser.CHROMIUM}, and apt-get could not install it")


def test_the_gridworld_notebook_runs_in_jupyterlab(chromium_installed, tmp_path):
    assert browser.settings_problem() is None, browser.settings_problem()
    project = browser.copy_project(tmp_path / "project")
    notebook = project / "notebooks" / "gridworld.py"
    # a class runs the defaults (about a minute of CPU); here a shorter learning section will do:
    # the same cells, figures and widget, a quarter of the suite's time
    lesson = notebook.read_text()
    assert "n_inits = 50\n" in lesson and "steps = 2000\n" in lesson, "the parameters cell changed: update this test"
    notebook.write_text(lesson.replace("n_inits = 50\n", "n_inits = 4\n").replace("steps = 2000\n", "steps = 200\n"))
    source, written = notebook.read_bytes(), notebook.stat().st_mtime_ns
    tracked = results(project)
    code_cells = sum(cell.cell_type == "code" for cell in jupytext.read(notebook).cells)

    with browser.lab_server(project, tmp_path) as lab, browser.chromium(tmp_path) as context:
        page = browser.open_notebook(context, lab, "gridworld.py")  # the default viewer: Jupytext Notebook
        browser.wait_for_prompts(page, code_cells)
        assert len(browser.prompts(page)) == code_cells
        browser.run_all_cells(page, timeout=600)

        # (a) every figure is an image the browser decoded
        images = browser.output_images(page)
        assert images, "no image in the outputs"
        assert all(image["complete"] and image["width"] > 0 and image["height"] > 0 for image in images), images

        # (b) the explorer answers: another decoder, another 'source return: R, DCC loss: L'
        select, cell = browser.dropdown(page, "decoder")
        options = select.locator("option").all_text_contents()
        assert set(DECODERS) <= set(options), options
        first = browser.output_lines(cell, browser.SUMMARY_LINE)
        assert first, "no line 'source return: R, DCC loss: L' in the explorer's outputs"
        shown = {select.input_value(): first[0]}
        for option in [o for o in DECODERS if o not in shown]:  # the first that changes the line will do
            select.select_option(label=option)
            deadline = time.monotonic() + 30
            while not (lines := browser.output_lines(cell, browser.SUMMARY_LINE)) or lines[0] == first[0]:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.2)
            shown[option] = lines[0] if lines else None
            if shown[option] not in (None, first[0]):
                break
        assert any(line not in (None, first[0]) for line in shown.values()), f"the explorer did not answer: {shown}"

        # (c) nothing saved unasked (autosave off); an explicit save of the unedited notebook, with
        # the property inspector's form shown on a few cells, writes back the same bytes
        assert notebook.stat().st_mtime_ns == written and notebook.read_bytes() == source
        browser.open_property_inspector(page)
        for index in range(4):
            browser.select_cell(page, index)
        browser.save(page, notebook)
        assert notebook.read_bytes() == source

    assert results(project) == tracked  # the project's results untouched: the notebook wrote to scratch/
    assert (project / "scratch" / "metrics" / "gridworld.json").is_file()
