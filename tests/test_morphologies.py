"""Fig. 4's stage: it renders each pair's two envs, of both families, into one figure."""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pytest

from cdpc import stage

NOTEBOOK = "notebooks/morphologies.py"


def test_the_figure_shows_both_envs_of_each_pair(project_copy):
    project = project_copy(profile="smoke")
    notebook = project / NOTEBOOK
    text = notebook.read_text()
    assert 'pairs = "all"' in text and "frame_size = 240" in text, "the parameters cell changed: update this test"
    # one pair of each family (the whole table takes about a minute)
    notebook.write_text(text.replace('pairs = "all"', 'pairs = ["reacher-3joints", "panda-iiwa-lift"]')
                        .replace("frame_size = 240", "frame_size = 64"))
    executed = stage.run("morphologies", root=project)
    image = matplotlib.image.imread(project / "figures" / "morphologies" / "fig4_morphologies.png")
    assert image.shape[0] > 200 and image.shape[1] > 400
    assert (project / "figures" / "morphologies" / "fig4_morphologies.pdf").stat().st_size > 10_000
    # the four envs rendered at the size asked, and the figure not one colour
    output = executed.read_text()
    for env in ("Reacher-obsreward-v0", "Reacher-3joints-v0", "Panda-Lift-v0", "IIWA-Lift-v0"):
        assert f"{env} (64, 64, 3)" in output, env
    assert float(np.std(image[..., :3])) > 0.05


def test_an_unknown_pair_is_named_before_anything_renders(project_copy):
    project = project_copy(profile="smoke")
    notebook = project / NOTEBOOK
    notebook.write_text(notebook.read_text().replace('pairs = "all"', 'pairs = ["reacher-9joints"]'))
    with pytest.raises(stage.StageError, match="reacher-9joints"):
        stage.run("morphologies", root=project)
