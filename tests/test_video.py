"""App. E (cdpc.video): the episode's frames side by side as a small GIF, and its stage."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from cdpc import video


def test_the_gif_shows_both_sequences_side_by_side(tmp_path):
    left = [np.full((40, 30, 3), 10 * t, dtype=np.uint8) for t in range(4)]
    right = [np.full((40, 30, 3), 200, dtype=np.uint8) for _ in range(4)]
    path = video.write_gif(left, right, tmp_path / "out" / "episode.gif", ("target", "source"))
    with Image.open(path) as gif:
        assert gif.n_frames == 4 and gif.size == (60, 40 + 22)  # both frames, under one banner
        gif.seek(3)
        pixels = np.asarray(gif.convert("RGB"))
    assert abs(int(pixels[-1, 5, 0]) - 30) <= 8 and abs(int(pixels[-1, 45, 0]) - 200) <= 8
    with pytest.raises(ValueError, match="equally long, non-empty"):
        video.write_gif(left, right[:2], tmp_path / "bad.gif", ("a", "b"))


def test_the_stage_records_the_evaluations_own_episode(smoke_pipeline):
    """The smoke pipeline ran episode_video: its notebook checks the return against evaluate's."""
    from cdpc import config

    project = smoke_pipeline.root
    steps = config.load(project / "params.yaml").data.max_episode_steps or 50
    with Image.open(project / "figures" / "video" / "reacher-3joints.gif") as gif:
        assert gif.n_frames == steps + 1  # the reset state and every step
    notebook = (project / "data" / "notebooks" / "episode_video" / "reacher-3joints.ipynb").read_text()
    assert "the evaluate stage's episode 0" in notebook
    assert (project / "figures" / "video" / "reacher-3joints_strip.png").stat().st_size > 1000
